"""Units that are checked: the dimensions of every element formula (with pint, in SI), the ports and
parameters that refuse (or convert) a symbol declared in another unit, and the fallback without pint.

The references are the textbook relations written with pint quantities in SI units (momentum of a
line, mass balance of a volume, the choked-nozzle flow ṁ = A Γ p/√(RT), …) and converted by pint to
the unit the element documents: if the element's numbers in its documented units disagree with pint,
its units are not what it says.
"""

import math
import sys

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym import elements as el
from lpre_sym.errors import MissingDependencyError, ModelError
from lpre_sym.model import units

pint = pytest.importorskip("pint")
UREG = pint.UnitRegistry()
Q = UREG.Quantity


def _in(value, unit):
    """``value`` in ``unit``, a unit string that may carry a scale (``"1e-3 m^2"``)."""
    return value * UREG.parse_expression(unit)


def _rhs(m, state, values):
    """dx/dt of `state` at `values` (by name; parameters at their values)."""
    s = m.system()
    F = s.function()
    pick = lambda names, default: np.array([values.get(n, default) for n in names])   # noqa: E731
    x, z, u, d = pick(s.x_names, 0.0), pick(s.z_names, 0.0), pick(s.u_names, 0.0), pick(s.d_names, 0.0)
    p = np.array([values.get(n, v) for n, v in zip(s.p_names, s.p0)])
    f = np.array(F(x, z, u, p, d)[0]).ravel()
    return float(f[s.x_names.index(state)])


# -- the element functions in their documented units, against pint in SI -----------------------------

def test_gas_flow_formulas_are_kg_per_s_with_the_area_in_1e_3_m2():
    A = 47.7                                   # in the documented unit of A_t
    p, RT, gam = 15.0, 1.25, el.nozzle_gamma(1.2)
    si = (_in(A, el.AREA_UNIT) * gam * Q(p, "MPa") / (Q(RT, "MJ/kg")) ** 0.5).to("kg/s").magnitude
    assert float(el.nozzle_flow(p, RT, A_t=A, gamma=gam)) == pytest.approx(si, rel=1e-12)
    psi = float(el.subsonic_flow_function(28.0 / 19.0, 1.33))
    si = (_in(7.4, el.AREA_UNIT) * psi * Q(28.0, "MPa") / (Q(0.19, "MJ/kg")) ** 0.5).to("kg/s").magnitude
    assert float(el.turbine_flow(28.0, 19.0, 0.19, A_T=7.4, kap=1.33)) == pytest.approx(si, rel=1e-12)
    # with the area in m^2 the formula would be 1000 times too small: the unit of A is not m^2
    in_m2 = (Q(A, "m^2") * gam * Q(p, "MPa") / (Q(RT, "MJ/kg")) ** 0.5).to("kg/s").magnitude
    assert in_m2 == pytest.approx(1e3 * float(el.nozzle_flow(p, RT, A_t=A, gamma=gam)))


def test_pump_and_orifice_formulas_in_their_units():
    G, dp, rho, eta, w = 300.0, 25.0, 1140.0, 0.75, 1800.0
    power = Q(G, "kg/s") * Q(dp, "MPa") / (Q(rho, "kg/m^3") * eta)
    assert el.pump_power(G, dp, rho=rho, eta=eta) == pytest.approx(power.to("MW").magnitude, rel=1e-12)
    assert el.pump_torque(w, G, dp, rho=rho, eta=eta) == pytest.approx(
        (power / Q(w, "rad/s")).to("N*m").magnitude, rel=1e-12)
    xi, Gl = 1e-4, -20.0
    assert el.quadratic_loss(Gl, xi) == pytest.approx(
        -(Q(xi, "MPa s^2/kg^2") * Q(Gl, "kg/s") ** 2).to("MPa").magnitude, rel=1e-12)
    k = el.orifice_coefficient(0.7, 0.3e-6, 800.0)
    k_si = 0.7 * Q(0.3e-6, "m^2") * (2 / Q(800.0, "kg/m^3")) ** 0.5
    assert float(k) == pytest.approx(k_si.to("m^3/s/Pa^0.5").magnitude, rel=1e-12)
    flow = (k_si * Q(1.8e6, "Pa") ** 0.5).to("m^3/s").magnitude
    assert el.orifice_flow(1.8e6, k=k, eps=1e-3) == pytest.approx(flow, rel=1e-9)
    work, RT_out = el.turbine_work(28.0, 19.0, 0.19, kap=1.33, eta_T=0.7)
    cp_dT = (1.33 / 0.33 * (Q(0.19, "MJ/kg") - Q(float(RT_out), "MJ/kg")))        # cp (T_in - T_out)
    assert float(work) == pytest.approx(cp_dT.to("MJ/kg").magnitude, rel=1e-12)


# -- the element classes: their ODEs in their units, against pint ---------------------------------

def test_liquid_elements_odes_in_their_units():
    m = ls.Model("liq")
    pin = m.input("pin", 0.5, unit="MPa")
    line = el.Line(m.component("l"), L=80.0, xi=2e-6, G0=100.0)
    vol = el.LiquidVolume(m.component("v"), C=1e-3, rho=1000.0, p0=0.4)
    line.connect(pin, vol.p)
    vol.connect(line.G, 90.0)
    vals = {"pin": 0.5, "l.G": 100.0, "v.p": 0.4}
    dp = Q(0.5 - 0.4, "MPa") - Q(2e-6, "MPa s^2/kg^2") * Q(100.0, "kg/s") ** 2
    assert _rhs(m, "l.G", vals) == pytest.approx((dp / Q(80.0, "1/m")).to("kg/s^2").magnitude, rel=1e-12)
    dpdt = (Q(100.0 - 90.0, "kg/s") / (Q(1000.0, "kg/m^3") * Q(1e-3, "m^3/MPa"))).to("MPa/s").magnitude
    assert _rhs(m, "v.p", vals) == pytest.approx(dpdt, rel=1e-12)
    pipe = el.DistributedLine(ls.Model("d").component("pipe"), length=10.0, area=0.01, a=1000.0)
    assert pipe.Z == pytest.approx((Q(1000.0, "m/s") / Q(0.01, "m^2")).to("MPa*s/kg").magnitude, rel=1e-12)
    assert pipe.T == pytest.approx((Q(10.0, "m") / Q(1000.0, "m/s")).to("s").magnitude)


def test_gas_and_rotor_odes_in_their_units():
    m = ls.Model("gas")
    gv = el.GasVolume(m.component("g"), kap=1.2, V=0.1, p0=1.0)
    gv.connect(10.0, 4.0, 1.1)
    rot = el.Rotor(m.component("r"), J=0.27, w0=1800.0)
    rot.connect(135.0)
    dpdt = (1.2 * Q(1.1, "MJ/kg") / Q(0.1, "m^3") * Q(6.0, "kg/s")).to("MPa/s").magnitude
    assert _rhs(m, "g.p", {}) == pytest.approx(dpdt, rel=1e-12)
    assert _rhs(m, "r.w", {}) == pytest.approx((Q(135.0, "N*m") / Q(0.27, "kg*m^2")).to("1/s^2").magnitude)


def test_hydromechanical_odes_in_their_units():
    m = ls.Model("hyd")
    sp = el.SpoolPiston(m, x0=1.0, x_unit="mm", x_scale=1e-3)
    cav = el.Cavity(m, "p1", p0=2.0)
    sp.connect(cav.p - 0.2, F=1e-4, C_spring=1.5e4, mass=0.02, b=3.0)
    cav.connect(2e-6, E=1.4e9, V0=1e-6, F=1e-4, x=sp.x, v=sp.v, x_scale=1e-3)
    vals = {"X": 1.0, "v": 0.01, "p1": 2.0}
    force = Q(1e-4, "m^2") * Q(1.8, "MPa") - Q(1.5e4, "N/m") * Q(1.0, "mm") - Q(3.0, "N*s/m") * Q(0.01, "m/s")
    assert _rhs(m, "v", vals) == pytest.approx((force / Q(0.02, "kg")).to("m/s^2").magnitude, rel=1e-12)
    assert _rhs(m, "X", vals) == pytest.approx(Q(0.01, "m/s").to("mm/s").magnitude, rel=1e-12)
    vol = Q(1e-6, "m^3") + Q(1e-4, "m^2") * Q(1.0, "mm")
    dpdt = Q(1.4e9, "Pa") / vol * (Q(2e-6, "m^3/s") - Q(1e-4, "m^2") * Q(0.01, "m/s"))
    assert _rhs(m, "p1", vals) == pytest.approx(dpdt.to("MPa/s").magnitude, rel=1e-12)


def test_the_bundled_engines_areas_give_their_nominal_flows_in_si():
    """The throat and turbine areas derived for the nominal point, read in 1e-3 m^2, give the nominal
    flows by the SI formulas: the unit the models now declare is the true one."""
    from lpre_sym.model import load_model

    m = load_model("lpre_engine")
    n = m.meta["nominal"]
    P = m.parameters
    assert m.info("A_t")["unit"] == m.info("A_T")["unit"] == el.AREA_UNIT
    G_noz = (_in(P["A_t"], m.info("A_t")["unit"]) * P["Gam_c"] * Q(n["p_c"], "MPa") / Q(n["RT_c"], "MJ/kg") ** 0.5)
    assert G_noz.to("kg/s").magnitude == pytest.approx(n["G_o"] + n["G_fg"] + n["G_fc"], rel=1e-12)
    psi = float(el.subsonic_flow_function(n["p_g"] / n["p_d"], n["kap_g"]))
    G_T = _in(P["A_T"], m.info("A_T")["unit"]) * psi * Q(n["p_g"], "MPa") / Q(n["RT_g"], "MJ/kg") ** 0.5
    assert G_T.to("kg/s").magnitude == pytest.approx(n["G_o"] + n["G_fg"], rel=1e-12)
    assert _in(P["A_t"], el.AREA_UNIT).to("m^2").magnitude == pytest.approx(0.0477, abs=1e-4)


@pytest.mark.parametrize("name", ["lpre_engine", "pressure_fed", "gte_turbofan", "selector"])
def test_every_declared_unit_of_the_bundled_models_is_one_pint_knows(name):
    from lpre_sym.model import load_model

    m = load_model(name)
    for n in list(m.parameters) + m.states + m.algebraics + m.inputs:
        unit = m.info(n)["unit"]
        if unit:
            assert units._quantity(unit) is not None, (n, unit)


# -- ports and parameters refuse (or convert) another unit ---------------------------------------------

def _feed(unit, value, **kw):
    m = ls.Model("feed")
    P1 = m.input("P1", value, unit=unit)
    line = el.Line(m.component("suc"), L=80.0, xi=1e-6, G0=100.0, **kw)
    vol = el.LiquidVolume(m.component("pin"), C=1e-3, rho=1000.0, p0=0.4)
    line.connect(P1, vol.p)
    vol.connect(line.G, 100.0)
    return m


def test_reported_a_pressure_in_pa_into_an_mpa_port_is_refused_naming_both_units_and_the_element():
    with pytest.raises(ModelError) as info:
        _feed("Pa", 5e5)
    msg = str(info.value)
    assert "Line 'suc'" in msg and "p_in" in msg and "MPa" in msg and "'P1' is declared in Pa" in msg
    assert "convert=True" in msg
    _feed("MPa", 0.5)                     # the same unit, in another spelling, is accepted
    _feed(" MPa ", 0.5)


def test_convert_true_multiplies_by_pints_factor():
    m = _feed("Pa", 5e5, convert=True)
    ref = _feed("MPa", 0.5)
    vals = {"suc.G": 100.0, "pin.p": 0.4}
    got = _rhs(m, "suc.G", dict(vals, P1=5e5))
    assert got == pytest.approx(_rhs(ref, "suc.G", dict(vals, P1=0.5)), rel=1e-12)
    assert got == pytest.approx(1e6 * (0.5 - 0.4 - 1e-6 * 100.0 ** 2) / 80.0, rel=1e-12)
    # kPa and bar too
    m = _feed("bar", 5.0, convert=True)
    assert _rhs(m, "suc.G", dict(vals, P1=5.0)) == pytest.approx(got, rel=1e-12)


def test_a_parameter_in_another_unit_is_refused_or_converted():
    m = ls.Model("g")
    V = m.parameter("V", 30.0, unit="L")
    with pytest.raises(ModelError, match=r"GasVolume 'a'.*parameter `V` is in m\^3, but 'V' is declared in L"):
        el.GasVolume(m.component("a"), kap=1.2, V=V, p0=1.0)
    gv = el.GasVolume(m.component("b"), kap=1.2, V=V, p0=1.0, convert=True)
    gv.connect(6.0, 0.0, 1.0)
    assert _rhs(m, "b.p", {}) == pytest.approx(1.2 * 1.0 / 0.030 * 6.0, rel=1e-12)


def test_another_dimension_is_refused_even_with_convert():
    m = ls.Model("d")
    G = m.input("G", 1.0, unit="m^3/s")           # a volume flow into a mass-flow port
    vol = el.LiquidVolume(m.component("v"), C=1e-3, rho=1000.0, p0=1.0, convert=True)
    with pytest.raises(ModelError, match=r"port G_in is in kg/s.*'G' is declared in m\^3/s \(the dimensions differ\)"):
        vol.connect(G, 0.0)


def test_declared_units_of_ports_across_the_elements():
    m = ls.Model("ports")
    T = m.input("T", 1.0, unit="kN m")
    RT = m.input("RT", 1e6, unit="J/kg")
    rot = el.Rotor(m.component("r"), J=1.0, w0=1.0)
    with pytest.raises(ModelError, match="Rotor 'r'.*port torque is in N m"):
        rot.connect(T)
    gv = el.GasVolume(m.component("g"), kap=1.2, V=1.0, p0=1.0)
    with pytest.raises(ModelError, match="GasVolume 'g'.*port RT is in MJ/kg"):
        gv.connect(0.0, 0.0, RT)
    x = m.state("x", 1.0, unit="m")
    cav = el.Cavity(m.component("c"), "p", p0=1.0)
    with pytest.raises(ModelError, match="'x' is declared in m, 1 m per unit, but x_scale = 0.001"):
        cav.connect(0.0, E=1e9, V0=1e-6, F=1e-4, x=x, v=0.0, x_scale=1e-3)
    with pytest.raises(ModelError, match="x_scale = 1"):
        el.SpoolPiston(m.component("s"), x0=0.0, x_unit="mm", x_scale=1.0)


# -- without pint ---------------------------------------------------------------------------------

@pytest.fixture
def without_pint(monkeypatch):
    """pint not importable (as when the extra is not installed)."""
    monkeypatch.setitem(sys.modules, "pint", None)
    units._registry.cache_clear()
    units._quantity.cache_clear()
    yield
    monkeypatch.undo()
    units._registry.cache_clear()
    units._quantity.cache_clear()


def test_without_pint_units_are_compared_as_normalised_text(without_pint):
    assert not units.have_pint()
    with pytest.raises(ModelError, match="'P1' is declared in Pa"):
        _feed("Pa", 5e5)                              # still caught
    _feed("MPa", 0.5)
    assert units.same_unit("m**3 / MPa", "m^3/MPa")
    assert not units.same_unit("kg m^2", "m^2 kg")   # the documented limit of the fallback
    with pytest.raises(MissingDependencyError, match="pint"):
        _feed("Pa", 5e5, convert=True)
    from lpre_sym.model import load_model

    load_model("lpre_engine")                        # the bundled models declare the elements' spellings


def test_a_unit_pint_does_not_know_is_compared_as_text():
    assert units.unit_factor("pilot-valve units", "pilot-valve units") == 1.0
    assert units.unit_factor("pilot-valve units", "1") is None
    with pytest.raises(ModelError, match="declare it in MPa"):
        units.check_unit("furlongs per fortnight squared", "MPa", "Line 'x': port p_in", convert=True)


def test_the_unit_factors_are_pints():
    assert units.unit_factor("Pa", "MPa") == pytest.approx(1e-6)
    assert units.unit_factor("kg m^2", "m^2*kg") == 1.0
    assert units.unit_factor("L", "m^3") == pytest.approx(1e-3)
    assert units.unit_factor("1e-3 m^2", "m^2") == pytest.approx(1e-3)
    assert units.unit_factor("kg/s", "MPa") is None
    assert math.isclose(units.unit_factor("rad/s", "1/s"), 1.0)
