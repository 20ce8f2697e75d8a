"""Pressure-fed LPRE: a long oxidizer feed line, manifolds, injectors and a chamber with combustion lags.

Built only from :mod:`lpre_sym.elements`. Tank pressures push LOX and
kerosene through the feed lines into the injector manifolds and through the
injectors into the chamber, where each propellant burns a combustion lag
after injection (the time-lag model of paper 1, "Accounting for delays in
LPRE low-frequency stability analysis by the matrix spectrum", 2017). This is
the classic setting of *chugging*: the chamber pressure acts back on the
injector flows, and the lags turn that feedback into a low-frequency
oscillation whose damping depends on the injector pressure drops.

Elements and the delays of the model::

    ox.line   DistributedLine  tank -> oxidizer manifold, by characteristics:
                               delays ox.line.fwd, ox.line.bwd (T = l/a = 3.6 ms),
                               algebraic flows ox.line.G_in, ox.line.G_out
    ox.man    LiquidVolume     oxidizer manifold pressure
    ox.inj    Line             oxidizer injector flow (inertance and drop)
    fu.line   Line             fuel feed-line flow (short, incompressible)
    fu.man    LiquidVolume     fuel manifold pressure
    fu.inj    Line             fuel injector flow
    cc        CombustionChamber  chamber pressure; delays cc.tau_o, cc.tau_f
                               (combustion lags), choked nozzle

Input ``P_o``: the oxidizer tank pressure (MPa); output ``p_c``, so that
W(jω) = dp_c/dP_o. Units as in :mod:`lpre_sym.elements` (MPa, kg/s, m^3,
1/m, MJ/kg).

Values: a representative ~45 kN LOX/kerosene engine. The nominal steady
state (``NOMINAL``) is chosen; the loss coefficients and the throat area are
derived from it by :func:`derive`, so that it is an exact steady state
whatever the dynamic values are.

Example
-------
>>> from lpre_sym.model import load_model
>>> m = load_model("pressure_fed")
>>> [d.name for d in m.delays]
['ox.line.fwd', 'ox.line.bwd', 'cc.tau_o', 'cc.tau_f']
"""

from __future__ import annotations

import math
from typing import Dict

from lpre_sym.elements import CombustionChamber, DistributedLine, Inflow, Line, LiquidVolume, nozzle_gamma
from lpre_sym.errors import ModelError
from lpre_sym.model import Model, _suggest

#: the chosen nominal steady state
NOMINAL = dict(
    P_o=3.0,     # MPa, oxidizer tank pressure
    P_f=2.9,     # MPa, fuel tank pressure
    G_o=16.0,    # kg/s, LOX
    G_f=6.4,     # kg/s, kerosene (mixture ratio 2.5)
    p_mo=2.6,    # MPa, oxidizer manifold
    p_mf=2.5,    # MPa, fuel manifold
    p_c=2.0,     # MPa, chamber (injector drops 30 % and 25 % of p_c)
    RT_c=1.2,    # MJ/kg, products
    kap_c=1.2,   # adiabatic index of the products
)

#: dynamic values: (value, unit, description)
DYNAMIC = dict(
    l_o=(4.0, "m", "oxidizer feed-line length"),
    A_o=(2.0e-3, "m^2", "oxidizer feed-line flow area (50 mm)"),
    a_o=(1100.0, "m/s", "wave speed in the LOX line (wall compliance included)"),
    C_mo=(6.7e-7, "m^3/MPa", "oxidizer manifold compliance: 1 l of LOX, bulk modulus 1500 MPa"),
    L_oi=(50.0, "1/m", "oxidizer injector inertance l/A"),
    L_fl=(2500.0, "1/m", "fuel feed-line inertance: 3 m, 1.2e-3 m^2"),
    C_mf=(7.0e-7, "m^3/MPa", "fuel manifold compliance: 1 l of kerosene, 1400 MPa"),
    L_fi=(60.0, "1/m", "fuel injector inertance l/A"),
    V_c=(0.02, "m^3", "chamber volume up to the throat"),
    eps_c=(0.27, "1", "d ln RT_c / d ln k below stoichiometric"),
    tau_o=(0.003, "s", "combustion lag of the oxidizer"),
    tau_f=(0.002, "s", "combustion lag of the fuel"),
    rho_o=(1140.0, "kg/m^3", "LOX"),
    rho_f=(820.0, "kg/m^3", "kerosene"),
)


#: units of the derived values (the throat area in 1e-3 m^2: A p / sqrt(RT) is kg/s with MPa and MJ/kg)
_DERIVED_UNITS = dict(xi_ol="MPa s^2/kg^2", xi_oi="MPa s^2/kg^2", xi_fl="MPa s^2/kg^2", xi_fi="MPa s^2/kg^2",
                      k_n="1", RT_n="MJ/kg", kap_c="1", Gam_c="1", A_t="1e-3 m^2", P_f="MPa")


def derive(nominal: Dict[str, float] = NOMINAL) -> Dict[str, float]:
    """Loss coefficients (MPa s^2/kg^2) and throat area (10^-3 m^2, see nozzle_flow) that make ``nominal`` a
    steady state.

    Examples
    --------
    >>> d = derive()
    >>> round(d["xi_oi"] * 16.0 ** 2, 12)       # oxidizer injector drop, MPa
    0.6
    """
    n = dict(NOMINAL, **nominal)
    G_o, G_f = n["G_o"], n["G_f"]
    gam = nozzle_gamma(n["kap_c"])
    return dict(
        xi_ol=(n["P_o"] - n["p_mo"]) / G_o ** 2,
        xi_oi=(n["p_mo"] - n["p_c"]) / G_o ** 2,
        xi_fl=(n["P_f"] - n["p_mf"]) / G_f ** 2,
        xi_fi=(n["p_mf"] - n["p_c"]) / G_f ** 2,
        k_n=G_o / G_f, RT_n=n["RT_c"], kap_c=n["kap_c"], Gam_c=gam,
        A_t=(G_o + G_f) * math.sqrt(n["RT_c"]) / (n["p_c"] * gam),
        P_f=n["P_f"],
    )


def build(**params) -> Model:
    """The pressure-fed engine; keyword arguments override parameter values.

    Parameters
    ----------
    **params
        New values of any parameter (``m.parameters`` lists them); unknown
        names raise :class:`~lpre_sym.errors.ModelError`. The feed line's
        geometry (``l_o``, ``A_o``, ``a_o``) sets its delay and impedance when
        the model is built.

    Examples
    --------
    >>> m = build(tau_o=0.004)
    >>> m.inputs, m.outputs[:1]
    (['P_o'], ['p_c'])
    """
    d = derive()
    known = dict(d, **{k: v[0] for k, v in DYNAMIC.items()})
    unknown = [k for k in params if k not in known]
    if unknown:
        raise ModelError(f"model 'pressure_fed': unknown parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(repr(k) for k in unknown)}" + "".join(_suggest(k, known) for k in unknown)
                         + f"; valid parameters: {', '.join(sorted(known))}")
    vals = dict(known, **{k: float(v) for k, v in params.items()})
    n = NOMINAL
    m = Model("pressure_fed")
    geometry = ("l_o", "A_o", "a_o")
    P = {k: m.parameter(k, vals[k], unit=_DERIVED_UNITS.get(k),
                        doc="derived from the nominal steady state (NOMINAL) by derive()") for k in d}
    for k, (_, unit, doc) in DYNAMIC.items():
        if k not in geometry:
            P[k] = m.parameter(k, vals[k], unit=unit, doc=doc)
    P_o = m.input("P_o", n["P_o"], unit="MPa", doc="oxidizer tank pressure")
    ox, fu = m.component("ox"), m.component("fu")

    # -- declare the elements (and their variables)
    ox_line = DistributedLine(ox.component("line"), length=vals["l_o"], area=vals["A_o"], a=vals["a_o"],
                              xi=P["xi_ol"], G0=n["G_o"], doc="LOX flow leaving the tank")
    ox_man = LiquidVolume(ox.component("man"), C=P["C_mo"], rho=P["rho_o"], p0=n["p_mo"],
                          doc="oxidizer manifold pressure")
    ox_inj = Line(ox.component("inj"), L=P["L_oi"], xi=P["xi_oi"], G0=n["G_o"], doc="oxidizer injector flow")
    fu_line = Line(fu.component("line"), L=P["L_fl"], xi=P["xi_fl"], G0=n["G_f"], doc="fuel feed-line flow")
    fu_man = LiquidVolume(fu.component("man"), C=P["C_mf"], rho=P["rho_f"], p0=n["p_mf"],
                          doc="fuel manifold pressure")
    fu_inj = Line(fu.component("inj"), L=P["L_fi"], xi=P["xi_fi"], G0=n["G_f"], doc="fuel injector flow")
    cc = CombustionChamber(m.component("cc"), kap=P["kap_c"], V=P["V_c"], p0=n["p_c"], RT_n=P["RT_n"],
                           k_n=P["k_n"], eps=P["eps_c"], A_t=P["A_t"], gamma=P["Gam_c"])

    # -- connect
    ox_line.connect(P_o, ox_man.p)
    ox_man.connect(ox_line.G_out, ox_inj.G)
    ox_inj.connect(ox_man.p, cc.p)
    fu_line.connect(P["P_f"], fu_man.p)
    fu_man.connect(fu_line.G, fu_inj.G)
    fu_inj.connect(fu_man.p, cc.p)
    cc.connect(Inflow(ox_inj.G, 1.0, P["tau_o"], "tau_o", "oxidizer burnt: G_o(t - tau_o)"),
               Inflow(fu_inj.G, 0.0, P["tau_f"], "tau_f", "fuel burnt: G_f(t - tau_f)"))

    m.output("p_c", cc.p, unit="MPa", doc="chamber pressure")
    m.output("k_c", cc.k_c, unit="1", doc="mixture ratio of what burns")
    m.output("G_noz", cc.G_noz, unit="kg/s", doc="nozzle flow")
    m.meta["nominal"] = dict(NOMINAL)
    return m
