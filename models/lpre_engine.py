"""Turbopump-fed LPRE, oxidizer-rich staged combustion: low-frequency model (paper 1).

A representative engine (not a specific one): LOX/kerosene, all the
oxidizer and a little fuel burn in an oxidizer-rich gas generator (GG); its
gas drives the turbopump (TPU) turbine, flows through the gas duct to the
combustion chamber and burns there with the main fuel. The model is written
with reusable components and contains the five delays of paper 1:

=========  ==========  =======================================================
delay      tau (s)     where and why
=========  ==========  =======================================================
gg.tau_f   0.0049      GG: conversion lag of the fuel (tau' in eqs (1)-(2))
gg.tau_o   0.011       GG: conversion lag of the oxidizer (tau in eqs (1)-(2));
                       the large excess of liquid oxygen evaporates slowly
duct.tau   0.032       gas duct: transport of the gas composition (mixture
                       ratio) from the GG, through turbine and duct, to the
                       chamber's gas injector
cc.tau_g   0.0019      chamber: combustion lag of the oxidizer-rich gas
cc.tau_f   0.0023      chamber: combustion lag of the liquid fuel
=========  ==========  =======================================================

State variables (13) and algebraic variables (3)::

    ox.suc.G   oxidizer suction-line flow        (feed pressure P1 -> pump inlet)
    ox.pin     oxidizer pump inlet pressure      (cavitation compliance)
    ox.dis.G   oxidizer pump/discharge-line flow (pump -> GG injector)
    fu.suc.G, fu.pin                             the same for the fuel pump
    fu.dis.G   main fuel flow, pump -> cooling jacket
    fu.jk.p    cooling-jacket pressure           (liquid compressibility)
    fu.inj.G   main fuel flow, jacket -> chamber injector
    fu.gg.G    GG fuel flow through the kick stage
    tpu.w      TPU rotor speed
    gg.p       GG pressure                       eq (1)
    gg.k, gg.RT  GG mixture ratio and gas "work capacity" RT(k)   eq (2)
    gg.GT      turbine (GG outflow) gas flow     eq (3)
    duct.p     gas-duct pressure (turbine exit)
    cc.p       chamber pressure, with RT_c(k_c) of the chamber mixture ratio

Input ``P1``: the oxidizer feed pressure (MPa); output ``p_c`` (MPa), so that
W(jw) = dp_c/dP1 as in paper 1. Units: MPa, kg/s, rad/s, MJ/kg (for RT),
m^3; line inertances l/A in 1/m; the flow areas of the gas paths (A_T,
A_t, K_gi) in 10^-3 m^2, the unit in which A p / sqrt(RT) is kg/s with MPa
and MJ/kg (the example below prints the throat in m^2).

How the values were obtained: a consistent nominal steady state is chosen
(``NOMINAL``: flows, pressures, speed, temperatures typical of a 15 MPa
LOX/kerosene staged-combustion engine of ~1.2 MN thrust); every loss
coefficient, pump and turbine coefficient, throat area and the turbine
efficiency is then *derived* from it by :func:`derive`, so that the nominal
point is an exact steady state whatever the dynamic values are. The dynamic
values (volumes, line inertances, cavitation compliances, rotor inertia,
the RT(k) slopes, the pump-curve shape h0) are representative magnitudes,
then adjusted inside physical ranges (a differential-evolution search over
the linearised spectrum, rounded afterwards) so that the spectrum shows what
paper 1 shows.

The modes at nominal, as printed by
``lpre_sym.demo.mode_errors("lpre_engine", 50.0)`` (also part of
``python -m lpre_sym.demo``; ``tests/test_auto.py`` regenerates this text and
checks it): the exact roots of the delay system (``exact_spectrum``), then,
for each approximant, the errors of its mode that matches each exact root
(``ls.modes(..., exact=roots)``) and the oscillatory modes it adds that match
no exact root::

    exact modes of the delay system, 0…50 Hz, Re λ ≥ -500 1/s:
       11.946 Hz δ 1.904  14.705 Hz δ 1.959  20.688 Hz δ 7.618  46.011 Hz δ 0.2866  48.247 Hz δ 2.483
    each approximant's mode matching each exact root: Δf in %, Δδ (— : none within 10 %)
      scheme          states        11.9 Hz        14.7 Hz        20.7 Hz        46.0 Hz        48.2 Hz
      auto                16   +0.01 -0.000   -0.01 +0.001   +0.13 -0.013   +0.04 +0.002   -0.57 +0.015
      taylor0:1            5              —              —              —   +0.06 +0.122              —
      pade:1               5              —              —              —   -0.18 +0.057              —
      pade:2              10   +0.01 -0.000   +0.03 -0.004              —   -0.02 +0.010              —
      chain:4*pade:1      20   +0.31 +0.011   -0.53 +0.013              —   +0.03 +0.005              —
      pade:4              20   +0.00 -0.000   +0.00 +0.000              —   -0.00 -0.002              —
    artefacts: oscillatory modes in the band with no exact root within 10 %
      auto            none
      taylor0:1       8.25 Hz δ 4, 14.32 Hz δ 1.01, 43.78 Hz δ 3.73
      pade:1          12.66 Hz δ 2.52, 13.26 Hz δ 1.75
      pade:2          9.03 Hz δ 10.4, 31.50 Hz δ 13.1
      chain:4*pade:1  14.05 Hz δ 12.3, 24.18 Hz δ 16
      pade:4          12.18 Hz δ 16.9, 24.63 Hz δ 5.38

The dynamic values were tuned for paper 1's picture: a low mode of the
oxidizer feed system (suction line and cavitation compliance) coupled with
the GG through its conversion lags, and a lightly damped GG mode that
follows V_g and the GG oxidizer lag. ``"auto"`` chooses the approximants by
these modes (see :func:`lpre_sym.approximate`); a fixed approximant of the
same order for every delay can miss exact modes and add modes the engine
does not have, as the table shows.

Example
-------
>>> from lpre_sym.model import load_model
>>> m = load_model("lpre_engine")
>>> sorted(round(d.tau, 4) for d in m.delays)
[0.0019, 0.0023, 0.0049, 0.011, 0.032]
>>> m.info("A_t")["unit"], round(m.parameters["A_t"] * 1e-3, 4)     # the throat area, m^2
('1e-3 m^2', 0.0477)
"""

from __future__ import annotations

import math
from typing import Dict

import casadi as ca

from lpre_sym.elements import (CavitatingInlet, CombustionChamber, GasGenerator, GasVolume, Inflow, Line,
                               LiquidVolume, Rotor, nozzle_gamma, pump_rise, pump_torque,
                               subsonic_flow_function, turbine_flow, turbine_work)
from lpre_sym.errors import ModelError
from lpre_sym.model import Model, _suggest

# -- the nominal steady state (chosen) ---------------------------------------------
NOMINAL = dict(
    P1=0.50,        # MPa, oxidizer feed pressure at the suction-line entry
    P_f=0.45,       # MPa, fuel feed pressure
    G_o=300.0,      # kg/s, oxidizer (all of it through the GG)
    G_fg=6.0,       # kg/s, GG fuel (GG mixture ratio 50: ~700 K oxidizer-rich gas)
    G_fc=109.0,     # kg/s, main fuel (engine mixture ratio 300/115 = 2.61)
    p_io=0.40,      # MPa, oxidizer pump inlet (0.1 MPa suction-line loss)
    p_if=0.35,      # MPa, fuel pump inlet
    p_g=28.0,       # MPa, GG pressure
    dp_oi=3.0,      # MPa, GG oxidizer injector drop
    dp_ol=1.0,      # MPa, oxidizer discharge-line loss
    dp_fl=1.0,      # MPa, main fuel line loss pump -> jacket
    dp_jk=1.5,      # MPa, cooling-jacket loss
    dp_fi=2.5,      # MPa, chamber fuel injector drop
    dp_gl=0.5,      # MPa, GG fuel line loss
    dp_gi=3.0,      # MPa, GG fuel injector drop
    p_d=19.0,       # MPa, gas duct (turbine pressure ratio 1.47)
    p_c=15.0,       # MPa, chamber
    w=1800.0,       # rad/s, TPU speed (17 200 rpm)
    RT_g=0.19,      # MJ/kg, GG gas R*T (~700 K, R ~ 270 J/kg/K)
    RT_c=1.25,      # MJ/kg, chamber products R*T (~3600 K)
    kap_g=1.33,     # adiabatic index, oxidizer-rich gas
    kap_c=1.20,     # adiabatic index, chamber products
    eta_o=0.75,     # oxidizer pump efficiency
    eta_f=0.70,     # fuel pump efficiency (main and kick stage)
    rho_o=1140.0,   # kg/m^3, LOX
    rho_f=820.0,    # kg/m^3, kerosene
    h0=1.164,       # pump shut-off head / nominal head (head-flow curve shape)
)


def derive(nominal: Dict[str, float] = NOMINAL) -> Dict[str, float]:
    """Loss, pump, turbine and nozzle coefficients that make ``nominal`` a steady state.

    Examples
    --------
    >>> d = derive()
    >>> round(d["xi_oi"] * 300.0 ** 2, 6)          # GG oxidizer injector drop, MPa
    3.0
    """
    n = dict(NOMINAL, **nominal)
    G_o, G_fg, G_fc = n["G_o"], n["G_fg"], n["G_fc"]
    G_f = G_fg + G_fc
    d = {}
    d["xi_os"] = (n["P1"] - n["p_io"]) / G_o ** 2
    d["xi_fs"] = (n["P_f"] - n["p_if"]) / G_f ** 2
    d["xi_ol"] = n["dp_ol"] / G_o ** 2
    d["xi_oi"] = n["dp_oi"] / G_o ** 2
    d["xi_fl"] = n["dp_fl"] / G_fc ** 2
    d["xi_jk"] = n["dp_jk"] / G_fc ** 2
    d["xi_fi"] = n["dp_fi"] / G_fc ** 2
    d["xi_gl"] = n["dp_gl"] / G_fg ** 2
    d["xi_gi"] = n["dp_gi"] / G_fg ** 2
    # pump rises dp = dp_n * (h0 (w/w_n)^2 - (h0 - 1) (G/G_n)^2), nominal rises from the balances
    dp_o = n["p_g"] + n["dp_oi"] + n["dp_ol"] - n["p_io"]
    p_jk = n["p_c"] + n["dp_fi"] + n["dp_jk"]
    dp_f = p_jk + n["dp_fl"] - n["p_if"]
    dp_k = n["p_g"] + n["dp_gi"] + n["dp_gl"] - (n["p_if"] + dp_f)
    d.update(dp_on=dp_o, dp_fn=dp_f, dp_kn=dp_k, G_on=G_o, G_fn=G_f, G_kn=G_fg, w_n=n["w"], h0=n["h0"])
    d.update(eta_o=n["eta_o"], eta_f=n["eta_f"], rho_o=n["rho_o"], rho_f=n["rho_f"])
    # GG: RT(k) around k_n; turbine flow coefficient from eq (3) at nominal
    kap_g, pi = n["kap_g"], n["p_g"] / n["p_d"]
    G_T = G_o + G_fg
    d["k_gn"] = G_o / G_fg
    d["RT_gn"] = n["RT_g"]
    d["kap_g"] = kap_g
    d["A_T"] = G_T * math.sqrt(n["RT_g"]) / (n["p_g"] * float(subsonic_flow_function(pi, kap_g)))
    # turbine efficiency from the power balance  N_T = sum of pump powers
    N_p = (G_o * dp_o / (n["rho_o"] * n["eta_o"]) + G_f * dp_f / (n["rho_f"] * n["eta_f"])
           + G_fg * dp_k / (n["rho_f"] * n["eta_f"]))                        # MW (MPa * m^3/s)
    L_is = kap_g / (kap_g - 1) * n["RT_g"] * (1 - pi ** (-(kap_g - 1) / kap_g))   # MJ/kg
    d["eta_T"] = N_p / (G_T * L_is)
    # gas duct: gas after the turbine, gas injector
    RT_d = n["RT_g"] * (1 - d["eta_T"] * (1 - pi ** (-(kap_g - 1) / kap_g)))
    d["K_gi"] = G_T / math.sqrt(n["p_d"] * (n["p_d"] - n["p_c"]) / RT_d)
    # chamber: RT_c(k_c) around the engine mixture ratio, nozzle throat from p_c
    d["k_cn"] = G_o / G_f
    d["RT_cn"] = n["RT_c"]
    d["kap_c"] = kap_c = n["kap_c"]
    gam = nozzle_gamma(kap_c)
    d["A_t"] = (G_o + G_f) * math.sqrt(n["RT_c"]) / (n["p_c"] * gam)    # 1e-3 m^2 (with MPa, MJ/kg)
    d["Gam_c"] = gam
    return d


_DERIVED = derive()

# -- dynamic (representative) values and the delays ------------------------------------
_DYNAMIC = dict(
    L_os=(83.0, "1/m", "oxidizer suction line l/A: 4.2 m, 0.05 m^2"),
    C_o=(1.24e-3, "m^3/MPa", "oxidizer pump cavitation compliance (cavity volume per inlet pressure)"),
    L_od=(131.0, "1/m", "oxidizer pump + discharge line to the GG, l/A: 2.6 m, 0.02 m^2"),
    L_fs=(64.0, "1/m", "fuel suction line l/A: 3.2 m, 0.05 m^2"),
    C_f=(0.23e-3, "m^3/MPa", "fuel pump cavitation compliance"),
    L_fd=(235.0, "1/m", "fuel pump + line to the cooling jacket, l/A: 2.35 m, 0.01 m^2"),
    C_jk=(3.0e-5, "m^3/MPa", "cooling jacket: 0.04 m^3 of kerosene, bulk modulus 1300 MPa"),
    L_fi=(300.0, "1/m", "jacket outlet manifold + injector l/A"),
    L_fg=(4200.0, "1/m", "GG fuel line through the kick stage, l/A: 2.5 m, 0.0006 m^2"),
    J=(0.27, "kg m^2", "TPU rotor polar moment of inertia"),
    V_g=(0.030, "m^3", "GG volume"),
    V_d=(0.040, "m^3", "turbine exit manifold + gas duct volume"),
    V_c=(0.105, "m^3", "combustion chamber volume up to the throat"),
    nu_g=(1.94, "1", "GG: RT ~ ((1 + k_n)/(1 + k))^nu_g (oxidizer excess cools the gas)"),
    eps_c=(0.27, "1", "chamber: d ln RT_c / d ln k_c below stoichiometric (LOX/kerosene)"),
    tau_go=(0.011, "s", "GG oxidizer conversion lag (paper 1: tau = 0.011)"),
    tau_gf=(0.0049, "s", "GG fuel conversion lag (paper 1: tau' = 0.0049)"),
    tau_d=(0.032, "s", "gas-duct transport lag of the gas composition (paper 1: 0.032)"),
    tau_cg=(0.0019, "s", "chamber combustion lag of the oxidizer-rich gas (paper 1: 0.0019)"),
    tau_cf=(0.0023, "s", "chamber combustion lag of the liquid fuel (paper 1: 0.0023)"),
)

_DERIVED_DOC = "derived from the nominal steady state (NOMINAL) by derive()"
# the units of the derived values; the flow areas of A p / sqrt(RT) (A_T, A_t, K_gi) are in 1e-3 m^2, the unit
# that makes the formula kg/s with MPa and MJ/kg (see lpre_sym.elements.nozzle_flow)
_DERIVED_UNITS = dict(
    **{k: "MPa s^2/kg^2" for k in ("xi_os", "xi_fs", "xi_ol", "xi_oi", "xi_fl", "xi_jk", "xi_fi", "xi_gl", "xi_gi")},
    dp_on="MPa", dp_fn="MPa", dp_kn="MPa", G_on="kg/s", G_fn="kg/s", G_kn="kg/s", w_n="rad/s", h0="1",
    eta_o="1", eta_f="1", rho_o="kg/m^3", rho_f="kg/m^3", k_gn="1", RT_gn="MJ/kg", kap_g="1", A_T="1e-3 m^2",
    eta_T="1", K_gi="1e-3 m^2", k_cn="1", RT_cn="MJ/kg", kap_c="1", A_t="1e-3 m^2", Gam_c="1",
)


# -- elements ----------------------------------------------------------------------------
# The elements (lines, volumes, the gas generator of paper 1's eqs (1)-(3), the chamber, pumps,
# turbine, rotor) are those of lpre_sym.elements: each declares its variables when it is created
# and writes its equations in connect(), since the engine's elements feed each other in loops.

# -- the engine ----------------------------------------------------------------------------

def _check_params(params, known):
    unknown = [k for k in params if k not in known]
    if unknown:
        raise ModelError(f"model 'lpre_engine': unknown parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(repr(k) for k in unknown)}" + "".join(_suggest(k, known) for k in unknown)
                         + f"; valid parameters: {', '.join(sorted(known))}")


def build(**params) -> Model:
    """The LPRE low-frequency model; keyword arguments override parameter values.

    Parameters
    ----------
    **params
        New values of any parameter (``m.parameters`` lists them); unknown
        names raise :class:`~lpre_sym.errors.ModelError`.

    Examples
    --------
    >>> m = build(V_g=0.05)
    >>> m.inputs, m.outputs[:1]
    (['P1'], ['p_c'])
    """
    known = dict(_DERIVED, P_f=NOMINAL["P_f"], **{k: v[0] for k, v in _DYNAMIC.items()})
    _check_params(params, known)
    n, d = NOMINAL, _DERIVED
    m = Model("lpre_engine")
    P = {}
    for k, v in d.items():
        P[k] = m.parameter(k, params.get(k, v), unit=_DERIVED_UNITS.get(k), doc=_DERIVED_DOC)
    for k, (v, unit, doc) in _DYNAMIC.items():
        P[k] = m.parameter(k, params.get(k, v), unit=unit, doc=doc)
    P["P_f"] = m.parameter("P_f", params.get("P_f", n["P_f"]), unit="MPa", doc="fuel feed pressure (tank)")
    P1 = m.input("P1", n["P1"], unit="MPa", doc="oxidizer feed pressure at the suction-line entry")

    ox, fu = m.component("ox"), m.component("fu")
    G_f_n = n["G_fg"] + n["G_fc"]
    p_jk0 = n["p_c"] + n["dp_fi"] + n["dp_jk"]

    # -- declare every element (and its states)
    tpu = Rotor(m.component("tpu"), J=P["J"], w0=n["w"])
    ox_suc = Line(ox.component("suc"), L=P["L_os"], xi=P["xi_os"], G0=n["G_o"], doc="oxidizer suction-line flow")
    ox_in = CavitatingInlet(ox, C=P["C_o"], rho=P["rho_o"], p0=n["p_io"])
    ox_dis = Line(ox.component("dis"), L=P["L_od"], xi=P["xi_ol"] + P["xi_oi"], G0=n["G_o"],
                  doc="oxidizer flow through the pump, discharge line and GG injector")
    fu_suc = Line(fu.component("suc"), L=P["L_fs"], xi=P["xi_fs"], G0=G_f_n, doc="fuel suction-line flow")
    fu_in = CavitatingInlet(fu, C=P["C_f"], rho=P["rho_f"], p0=n["p_if"])
    fu_dis = Line(fu.component("dis"), L=P["L_fd"], xi=P["xi_fl"], G0=n["G_fc"], doc="main fuel, pump -> jacket")
    jacket = LiquidVolume(fu.component("jk"), C=P["C_jk"], rho=P["rho_f"], p0=p_jk0, doc="cooling-jacket pressure")
    fu_inj = Line(fu.component("inj"), L=P["L_fi"], xi=P["xi_jk"] + P["xi_fi"], G0=n["G_fc"],
                  doc="main fuel, jacket -> chamber injector")
    fu_gg = Line(fu.component("gg"), L=P["L_fg"], xi=P["xi_gl"] + P["xi_gi"], G0=n["G_fg"],
                 doc="GG fuel through the kick stage and the GG injector")
    gg = GasGenerator(m.component("gg"), p0=n["p_g"], k0=d["k_gn"], RT0=d["RT_gn"], GT0=n["G_o"] + n["G_fg"],
                      kap=P["kap_g"], V=P["V_g"], RT_n=P["RT_gn"], k_n=P["k_gn"], nu=P["nu_g"],
                      tau_o=P["tau_go"], tau_f=P["tau_gf"])
    duct = GasVolume(m.component("duct"), kap=P["kap_g"], V=P["V_d"], p0=n["p_d"], doc="gas-duct pressure")
    cc = CombustionChamber(m.component("cc"), kap=P["kap_c"], V=P["V_c"], p0=n["p_c"], RT_n=P["RT_cn"],
                           k_n=P["k_cn"], eps=P["eps_c"], A_t=P["A_t"], gamma=P["Gam_c"])
    w = tpu.w

    # -- pumps
    G_fp = fu_dis.G + fu_gg.G
    dp_o = pump_rise(w, ox_dis.G, dp_n=P["dp_on"], G_n=P["G_on"], w_n=P["w_n"], h0=P["h0"])
    dp_f = pump_rise(w, G_fp, dp_n=P["dp_fn"], G_n=P["G_fn"], w_n=P["w_n"], h0=P["h0"])
    dp_k = pump_rise(w, fu_gg.G, dp_n=P["dp_kn"], G_n=P["G_kn"], w_n=P["w_n"], h0=P["h0"])

    # -- turbine and gas duct
    G_T = turbine_flow(gg.p, duct.p, gg.RT, A_T=P["A_T"], kap=P["kap_g"])
    L_T, RT_d = turbine_work(gg.p, duct.p, gg.RT, kap=P["kap_g"], eta_T=P["eta_T"])
    G_gi = P["K_gi"] * ca.sqrt(duct.p * (duct.p - cc.p) / RT_d)      # gas injector into the chamber
    k_arr = m.component("duct").delay(gg.k, P["tau_d"], name="tau",
                                      doc="mixture ratio of the gas reaching the chamber: k(t - tau_d)")

    # -- chamber: burning rates lag the injected flows; RT_c from the chamber mixture ratio
    cc.connect(Inflow(G_gi, k_arr / (1 + k_arr), P["tau_cg"], "tau_g", "oxidizer-rich gas burnt: G_gi(t - tau_g)"),
               Inflow(fu_inj.G, 0.0, P["tau_cf"], "tau_f", "liquid fuel burnt: G_f(t - tau_f)"))

    # -- equations
    ox_suc.connect(P1, ox_in.p)
    ox_in.connect(ox_suc.G, ox_dis.G)
    ox_dis.connect(ox_in.p + dp_o, gg.p)
    fu_suc.connect(P["P_f"], fu_in.p)
    fu_in.connect(fu_suc.G, G_fp)
    fu_dis.connect(fu_in.p + dp_f, jacket.p)
    jacket.connect(fu_dis.G, fu_inj.G)
    fu_inj.connect(jacket.p, cc.p)
    fu_gg.connect(fu_in.p + dp_f + dp_k, gg.p)
    gg.connect(ox_dis.G, fu_gg.G, G_T)
    tpu.connect(1e6 * gg.GT * L_T / w
                - pump_torque(w, ox_dis.G, dp_o, rho=P["rho_o"], eta=P["eta_o"])
                - pump_torque(w, G_fp, dp_f, rho=P["rho_f"], eta=P["eta_f"])
                - pump_torque(w, fu_gg.G, dp_k, rho=P["rho_f"], eta=P["eta_f"]))
    duct.connect(gg.GT, G_gi, RT_d)

    m.output("p_c", cc.p, unit="MPa", doc="chamber pressure")
    m.output("p_g", gg.p, unit="MPa", doc="GG pressure")
    m.output("w", w, unit="rad/s", doc="TPU speed")
    m.output("k_c", cc.k_c, unit="1", doc="chamber mixture ratio (burning)")
    m.output("G_noz", cc.G_noz, unit="kg/s", doc="nozzle flow")
    m.meta["nominal"] = dict(NOMINAL)
    return m
