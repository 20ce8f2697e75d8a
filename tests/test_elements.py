"""lpre_sym.elements: each element against a hand calculation, the bundled models against their
pre-library numbers, and the new model built only from the library."""

import json
import math
import sys
from pathlib import Path

import casadi as ca
import mpmath
import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym import elements as el

DATA = Path(__file__).resolve().parent / "data"


# ---------------------------------------------------------------------------
# elements one by one, against hand calculations at one point
# ---------------------------------------------------------------------------

def _rhs(m, state, values):
    """dx/dt of `state` with the other symbols at `values` (by name)."""
    s = m.system()
    F = s.function()
    x = np.array([values.get(n, 0.0) for n in s.x_names])
    z = np.array([values.get(n, 0.0) for n in s.z_names])
    u = np.array([values.get(n, 0.0) for n in s.u_names])
    p = np.array([values.get(n, v) for n, v in zip(s.p_names, s.p0)])
    d = np.array([values.get(n, 0.0) for n in s.d_names])
    f, g, y, e = F(x, z, u, p, d)
    return float(np.array(f).ravel()[s.x_names.index(state)]), np.array(g).ravel()


def test_line_and_liquid_volume():
    m = ls.Model("lv")
    pin = m.input("pin", 0.5)
    line = el.Line(m.component("l"), L=80.0, xi=2e-6, G0=100.0)
    vol = el.LiquidVolume(m.component("v"), C=1e-3, rho=1000.0, p0=0.4)
    line.connect(pin, vol.p)
    vol.connect(line.G, 90.0)
    # by hand: L dG/dt = 1e6 (0.5 - 0.4 - 2e-6 * 100^2) = 1e6 * 0.08 -> / 80 = 1000 (kg/s)/s
    assert _rhs(m, "l.G", {"pin": 0.5, "l.G": 100.0, "v.p": 0.4})[0] == pytest.approx(1000.0, rel=1e-12)
    # rho C dp/dt = 100 - 90 -> dp/dt = 10 / (1000 * 1e-3) = 10 MPa/s
    assert _rhs(m, "v.p", {"pin": 0.5, "l.G": 100.0, "v.p": 0.4})[0] == pytest.approx(10.0, rel=1e-12)
    s = m.system()
    assert s.units["l.G"] == "kg/s" and s.units["v.p"] == "MPa"


def test_pump_turbine_nozzle_functions_by_hand():
    # parabola through the nominal point, head ~ w^2
    assert el.pump_rise(900.0, 0.0, dp_n=20.0, G_n=100.0, w_n=1800.0, h0=1.2) == pytest.approx(20 * 1.2 / 4)
    assert el.pump_rise(1800.0, 100.0, dp_n=20.0, G_n=100.0, w_n=1800.0, h0=1.2) == pytest.approx(20.0)
    # torque * speed = power: 1e6 W per MW
    G, dp, rho, eta, w = 300.0, 25.0, 1140.0, 0.75, 1800.0
    assert el.pump_torque(w, G, dp, rho=rho, eta=eta) * w == pytest.approx(1e6 * el.pump_power(G, dp, rho=rho,
                                                                                                   eta=eta))
    assert el.pump_power(G, dp, rho=rho, eta=eta) == pytest.approx(300 * 25 / (1140 * 0.75))
    # choked throat: Γ(1.4) = 0.6847 (textbook), flow = A Γ p / sqrt(RT)
    assert el.nozzle_gamma(1.4) == pytest.approx(0.684731, abs=1e-6)
    assert float(el.nozzle_flow(15.0, 1.25, A_t=0.05, gamma=0.65)) == pytest.approx(0.05 * 0.65 * 15 / math.sqrt(1.25))
    # subsonic flow function: zero at pi = 1; at the critical ratio it equals Γ (the maximum)
    kap = 1.3
    pi_cr = ((kap + 1) / 2) ** (kap / (kap - 1))
    assert float(el.subsonic_flow_function(pi_cr, kap)) == pytest.approx(el.nozzle_gamma(kap), rel=1e-12)
    # turbine: isentropic work at eta = 1 is cp (T_in - T_out)
    L, RT_out = el.turbine_work(28.0, 19.0, 0.19, kap=1.33, eta_T=1.0)
    cp_RT = 1.33 / 0.33
    assert float(L) == pytest.approx(cp_RT * (0.19 - float(RT_out)), rel=1e-12)
    assert float(RT_out) == pytest.approx(0.19 * (19.0 / 28.0) ** (0.33 / 1.33), rel=1e-12)
    assert float(el.turbine_flow(28.0, 19.0, 0.19, A_T=0.01, kap=1.33)) == pytest.approx(
        0.01 * 28.0 / math.sqrt(0.19) * math.sqrt(2 * 1.33 / 0.33 * ((28 / 19) ** (-2 / 1.33)
                                                                   - (28 / 19) ** (-2.33 / 1.33))), rel=1e-12)


def test_gas_generator_equations_1_to_3():
    m = ls.Model("gg")
    Go = m.input("Go", 300.0)
    Gf = m.input("Gf", 6.0)
    gg = el.GasGenerator(m.component("gg"), p0=28.0, k0=50.0, RT0=0.19, GT0=306.0, kap=1.33, V=0.03,
                         RT_n=0.19, k_n=50.0, nu=1.94, tau_o=0.011, tau_f=0.0049)
    gg.connect(Go, Gf, 306.0 * gg.p / 28.0)
    assert [d.name for d in m.delays] == ["gg.tau_o", "gg.tau_f"]
    assert [round(d.tau, 4) for d in m.delays] == [0.011, 0.0049]
    op = ls.steady_state(m)
    # steady: k = Go/Gf = 50, RT = RT_n, G_T = Go + Gf -> p = 28
    assert float(op["gg.k"]) == pytest.approx(50.0) and float(op["gg.RT"]) == pytest.approx(0.19)
    assert float(op["gg.p"]) == pytest.approx(28.0)
    # off-design: k = 40 with delayed values -> RT = 0.19 (51/41)^1.94, dp/dt = kap RT / V (Go_d + Gf_d - GT)
    vals = {"gg.p": 28.0, "gg.k": 40.0, "gg.RT": 0.19 * (51 / 41) ** 1.94, "gg.GT": 300.0,
            "gg.tau_o": 240.0, "gg.tau_f": 6.0}
    dp, g = _rhs(m, "gg.p", vals)
    assert dp == pytest.approx(1.33 * vals["gg.RT"] / 0.03 * (246.0 - 300.0), rel=1e-12)
    assert g[0] == pytest.approx(40 * 6.0 - 240.0) and abs(g[1]) < 1e-12


def test_combustion_chamber_with_lags():
    m = ls.Model("cc")
    Go = m.input("Go", 260.0)
    Gf = m.input("Gf", 100.0)
    cc = el.CombustionChamber(m.component("cc"), kap=1.2, V=0.1, p0=10.0, RT_n=1.2, k_n=2.6, eps=0.27,
                              A_t=0.05, gamma=el.nozzle_gamma(1.2))
    cc.connect(el.Inflow(Go, 1.0, 0.002, "tau_o"), el.Inflow(Gf, 0.0, 0.003, "tau_f"))
    op = ls.steady_state(m)
    # steady: nozzle flow = 360 kg/s at RT = 1.2 (k = 2.6) -> p = 360 sqrt(1.2) / (A_t Γ)
    p_ss = 360.0 * math.sqrt(1.2) / (0.05 * el.nozzle_gamma(1.2))
    assert float(op["cc.p"]) == pytest.approx(p_ss, rel=1e-10)
    assert [d.name for d in m.delays] == ["cc.tau_o", "cc.tau_f"]


def test_distributed_line_against_the_transmission_line_closed_form():
    # reservoir (input p_in) -> lossless line -> closed volume: p_out/p_in = 1/(cosh sT + rho C Z s sinh sT)
    length, area, a, rho, C = 40.0, 0.005, 1200.0, 1000.0, 2e-6
    m = ls.Model("wh")
    p_in = m.input("p_in", 1.0, unit="MPa")
    line = el.DistributedLine(m.component("pipe"), length=length, area=area, a=a, xi=0.0, G0=0.0)
    vol = el.LiquidVolume(m.component("end"), C=C, rho=rho, p0=1.0)
    line.connect(p_in, vol.p)
    vol.connect(line.G_out, 0.0)
    m.output("p_end", vol.p)
    T, Z = length / a, 1e-6 * a / area
    f = np.array([1.0, 3.0, 5.0, 7.1, 9.0])
    W = ls.freqresp(m, "p_in", "p_end", f)
    s = 2j * np.pi * f
    ref = 1.0 / (np.cosh(s * T) + rho * C * Z * s * np.sinh(s * T))
    np.testing.assert_allclose(W, ref, rtol=1e-9)
    # the first resonance: a root of cosh(sT) + rho C Z s sinh(sT) near the quarter wave a/(4 l)
    root = mpmath.findroot(lambda x: mpmath.cosh(x * T) + rho * C * Z * x * mpmath.sinh(x * T),
                           2j * math.pi * a / (4 * length) * 0.9)
    f_res = float(mpmath.im(root)) / (2 * math.pi)
    assert abs(f_res - a / (4 * length)) < 0.3 * a / (4 * length)
    fr = np.linspace(0.8, 1.2, 81) * f_res
    gain = np.abs(ls.freqresp(m, "p_in", "p_end", fr))
    assert abs(fr[np.argmax(gain)] - f_res) <= fr[1] - fr[0]


def test_distributed_line_steady_loss():
    m = ls.Model("wl")
    p_in = m.input("p_in", 1.0)
    line = el.DistributedLine(m.component("pipe"), length=20.0, area=0.01, a=1000.0, xi=1e-5, G0=50.0)
    vol = el.LiquidVolume(m.component("end"), C=1e-4, rho=1000.0, p0=0.9)
    line.connect(p_in, vol.p)
    vol.connect(line.G_out, 100.0 * ca.sqrt(ca.fmax(vol.p, 1e-9)))
    op = ls.steady_state(m)
    G = float(op["pipe.G_in"])
    # steady: G_in = G_out, p_in - p_end = xi G^2, and G = 100 sqrt(p_end)
    assert float(op["pipe.G_out"]) == pytest.approx(G, rel=1e-10)
    assert 1.0 - float(op["end.p"]) == pytest.approx(1e-5 * G**2, rel=1e-9)
    assert G == pytest.approx(100 * math.sqrt(float(op["end.p"])), rel=1e-10)


def test_hydromechanical_elements_by_hand():
    k = el.orifice_coefficient(0.7, 0.3e-6, 800.0)
    assert k == pytest.approx(0.7 * 0.3e-6 * math.sqrt(2 / 800.0))
    Q = el.orifice_flow(1.8e6, k=k, eps=1e3)
    assert Q == pytest.approx(k * math.sqrt(1.8e6), rel=1e-6)          # smooth root: 1e-3 MPa regularisation
    assert el.orifice_flow(-1.8e6, k=k, eps=1e3) == pytest.approx(-Q)
    m = ls.Model("spool")
    sp = el.SpoolPiston(m, x0=1.0, x_scale=1e-3, stops=(0.0, 3.0))
    cav = el.Cavity(m, "p1", p0=2.0)
    sp.connect(cav.p - 0.2, F=1e-4, C_spring=1.5e4, mass=0.02)
    cav.connect(1e-6, E=1.4e9, V0=1e-6, F=1e-4, x=sp.x, v=sp.v, x_scale=1e-3)
    vals = {"X": 1.0, "v": 0.01, "p1": 2.0}
    # m dv/dt = F dp 1e6 - C x: 1e-4 * 1.8e6 - 1.5e4 * 1e-3 = 165 N -> 8250 m/s^2
    assert _rhs(m, "v", vals)[0] == pytest.approx(165.0 / 0.02)
    assert _rhs(m, "X", vals)[0] == pytest.approx(10.0)                 # mm/s
    # (V0 + F x)/E dp/dt = Q - F v: (1e-6 - 1e-6) -> 0
    assert _rhs(m, "p1", vals)[0] == pytest.approx(1.4e9 / (1e-6 + 1e-7) * (1e-6 - 1e-6) * 1e-6, abs=1e-9)
    assert m.limits["X"] == (0.0, 3.0)


# ---------------------------------------------------------------------------
# the bundled models, rewritten on the library, against their earlier numbers
# ---------------------------------------------------------------------------

sys.path.insert(0, str(DATA))
import model_baseline  # noqa: E402

BASELINE = json.loads((DATA / "model_baseline.json").read_text())


@pytest.mark.parametrize("case", model_baseline.CASES, ids=[model_baseline.case_key(c[0], c[1])
                                                             for c in model_baseline.CASES])
def test_bundled_models_unchanged(case):
    name, kwargs, u_name, u_step = case
    ref = BASELINE["cases"][model_baseline.case_key(name, kwargs)]
    got = model_baseline.numbers(name, kwargs, u_name, u_step)
    assert got["names"] == ref["names"] and got["lin_states"] == ref["lin_states"]
    for n in ref["names"]:
        assert got["steady"][n] == pytest.approx(ref["steady"][n], rel=1e-10, abs=1e-12), n
    for key in ("A", "B", "C", "D"):
        np.testing.assert_allclose(np.array(got[key]), np.array(ref[key]), rtol=1e-10, atol=1e-10 *
                                   max(1.0, np.max(np.abs(ref[key])) if np.size(ref[key]) else 1.0), err_msg=key)
    for n in ref["names"]:
        np.testing.assert_allclose(got["transient"][n], ref["transient"][n], rtol=1e-10, atol=1e-12, err_msg=n)
    if "exact_roots" in ref:
        a = np.array([complex(*r) for r in ref["exact_roots"]])
        b = np.array([complex(*r) for r in got["exact_roots"]])
        assert a.size == b.size
        for r in a:
            assert np.min(np.abs(b - r)) <= 1e-8 * abs(r)


# ---------------------------------------------------------------------------
# the model built only from the library
# ---------------------------------------------------------------------------

def test_pressure_fed_engine_steady_state_is_its_nominal_point():
    m = ls.load_model("pressure_fed")
    nom = m.meta["nominal"]
    op = ls.steady_state(m)
    for name, key in [("cc.p", "p_c"), ("ox.man.p", "p_mo"), ("fu.man.p", "p_mf"), ("ox.inj.G", "G_o"),
                      ("fu.inj.G", "G_f"), ("ox.line.G_in", "G_o"), ("ox.line.G_out", "G_o"),
                      ("fu.line.G", "G_f")]:
        assert float(op[name]) == pytest.approx(nom[key], rel=1e-10), name
    assert float(op["k_c"]) == pytest.approx(nom["G_o"] / nom["G_f"], rel=1e-10)
    assert [d.name for d in m.delays] == ["ox.line.fwd", "ox.line.bwd", "cc.tau_o", "cc.tau_f"]
    with pytest.raises(ls.ModelError, match="unknown parameter"):
        ls.load_model("pressure_fed", tau_oo=0.1)


def test_pressure_fed_engine_spectrum():
    m = ls.load_model("pressure_fed")
    roots = ls.exact_spectrum(m, f_max=300.0, re_min=-3000.0)
    assert roots.size >= 4 and np.all(roots.real < 0)
    # the feed line's difference operator (the neutral part): the reflection factor 1 - 2 xi G / Z, by hand
    p = m.parameters
    nom = m.meta["nominal"]
    Z = 1e-6 * 1100.0 / 2.0e-3
    rho = abs(1 - 2 * p["xi_ol"] * nom["G_o"] / Z)
    assert 0.85 < rho < 1.0
    # the whole half-plane, certified: a neutral certificate (the line's delayed algebraic loop)
    cert = ls.stability(m)
    assert cert.stable and cert.kind == "neutral" and cert.count == 0
    assert f"{rho:.4f}" in str(cert)          # the certificate's ρ of the difference operator is the hand value
    # pade:4 of every delay reproduces the least damped exact mode to 1 % in frequency
    weakest = min(ls.modes(roots, 300.0, oscillatory=True), key=lambda mo: mo.decrement)
    approx = ls.modes(ls.linearize(ls.approximate(m, "pade:4")).eigenvalues(), 300.0, oscillatory=True)
    near = min(approx, key=lambda mo: abs(mo.eigenvalue - weakest.eigenvalue))
    assert near.freq == pytest.approx(weakest.freq, rel=0.01)
