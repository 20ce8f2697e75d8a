"""Hydromechanical selector spool valve (paper 2): models A, B and C of one device.

The device: a spool of piston area F3 on both ends, held by a spring of rate
C_pr; cavity 1 (pressure p1) is fed from the governor's command pressure
p_s through orifice 1 and connected to cavity 2 (pressure p2) through
orifice 2; cavity 2 drains to p_dr through orifice 3. Every orifice passes
Q = mu f sqrt(2 dp / rho), written with a smooth signed square root
``ssqrt(dp) = dp / (dp^2 + dp_eps^2)^(1/4)`` so that Jacobians exist at
dp = 0. The pressure difference p1 - p2 moves the spool against the spring;
its position X (mm from the spring's free position) is the selector's output
(in the engine loop it sets the fuel metering).

Model A (fully dynamic; the paper's "computational decoupling")::

    dX/dt = v
    m_s dv/dt = F3 (p1 - p2) - C_pr X - b_v v
    (V1 + F3 X)/E dp1/dt = Q1 - Q2 - F3 v
    (V2 - F3 X)/E dp2/dt = Q2 - Q3 + F3 v

Model B (DAE; spool mass and compressibility neglected): an ODE for X from
the continuity of cavity 1, the linear force balance (paper 2's (4), (12))
and the nonlinear flow balance (5)::

    F3 dX/dt = Q1(p1) - Q2(p1, p2)
    0 = p1 - p2 - (C_pr/F3) X                      (4), (12)
    0 = Q1(p1) - Q3(p2)                            (5)

Model C (static): p1 and p2 from the squared flow balances in sequence,
then X — explicit, no algebraic loop::

    Q1 = Q2 = Q3:  k1^2 (p_s - p1) = K23^2 (p1 - p_dr)  ->  p1     (7)
                   k2^2 (p1 - p2)  = k3^2 (p2 - p_dr)   ->  p2     (8)
                   X = F3 (p1 - p2) / C_pr                         (9)

with k_i = mu f_i sqrt(2/rho) and 1/K23^2 = 1/k2^2 + 1/k3^2. A, B and C share
one steady state (a static balance of the same equations; the tests check
agreement within 0.5 %). ``inflation`` multiplies the small dynamic factors
— the spool mass and the cavities' compressible volumes — as in the paper's
artificial inflation; as it goes to 0, model A tends to model B (singular
perturbation: A's slow eigenvalue tends to B's).

Values: a representative fuel-control selector (kerosene, rho = 800 kg/m^3,
effective bulk modulus 1400 MPa with some entrained air); the orifice areas
are chosen so that at the nominal command pressure 2.0 MPa over a 0.2 MPa
drain the spool sits at 1.83 mm of its ~3 mm stroke, and the slow (B)
time constant is about 35 ms while the compressibility roots of A are near
-3e4 1/s — the stiffness the paper warns about.

Example
-------
>>> from lpre_sym.model import load_model
>>> m = load_model("selector", variant="B")
>>> m.states, m.algebraics
(['X'], ['p1', 'p2'])
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import casadi as ca

from lpre_sym.elements import Cavity, SpoolPiston, orifice_coefficient, orifice_flow, ssqrt  # noqa: F401
from lpre_sym.errors import ModelError
from lpre_sym.model import Model, _suggest

VARIANTS = ("A", "B", "C")

#: parameter: (value, unit, where it comes from)
PARAMS = dict(
    F3=(1.0e-4, "m^2", "spool piston area (diameter 11.3 mm)"),
    C_pr=(1.5e4, "N/m", "spring rate: 1.8 mm for the nominal 0.28 MPa across the spool"),
    f1=(0.30e-6, "m^2", "supply orifice (0.62 mm)"),
    f2=(0.50e-6, "m^2", "connecting orifice (0.80 mm)"),
    f3=(0.30e-6, "m^2", "drain orifice (0.62 mm)"),
    mu=(0.70, "1", "orifice discharge coefficient"),
    rho=(800.0, "kg/m^3", "kerosene"),
    E=(1.4e9, "Pa", "effective bulk modulus (liquid with some entrained air)"),
    V1=(1.0e-6, "m^3", "cavity 1 volume at X = 0 (1 cm^3)"),
    V2=(1.0e-6, "m^3", "cavity 2 volume at X = 0"),
    m_s=(0.02, "kg", "spool mass (with the spring's reduced mass)"),
    b_v=(0.0, "N s/m", "viscous friction of the spool (neglected: the orifices damp; B has no such term)"),
    p_dr=(0.2, "MPa", "drain pressure"),
    dp_eps=(1.0e-3, "MPa", "regularisation of the signed square root near dp = 0"),
)
P_S0 = 2.0  # MPa, nominal command pressure from the governor


def static_solution(p_s: float = P_S0, **params):
    """The closed-form steady state (model C's sequence) in MPa and mm, with numbers.

    Examples
    --------
    >>> sol = static_solution()
    >>> round(sol["X"], 3)
    1.831
    """
    p = {k: v[0] for k, v in PARAMS.items()}
    p.update(params)
    k = [p["mu"] * p[f] * math.sqrt(2 / p["rho"]) for f in ("f1", "f2", "f3")]
    K23 = 1 / math.sqrt(1 / k[1] ** 2 + 1 / k[2] ** 2)
    p1 = (k[0] ** 2 * p_s + K23 ** 2 * p["p_dr"]) / (k[0] ** 2 + K23 ** 2)
    p2 = (k[1] ** 2 * p1 + k[2] ** 2 * p["p_dr"]) / (k[1] ** 2 + k[2] ** 2)
    X = p["F3"] * (p1 - p2) * 1e6 / p["C_pr"] * 1e3
    return dict(p1=p1, p2=p2, X=X, Q=k[0] * math.sqrt((p_s - p1) * 1e6))


def selector(c, p_s, *, variant: str = "A", inflation: float = 1.0, values=None):
    """Declare the selector in ``c`` (a Model or a Component) driven by the command pressure ``p_s``.

    Returns a dict with the symbols/expressions ``X`` (mm), ``p1``, ``p2``
    (MPa) and the flows ``Q1``..``Q3`` (m^3/s). In variant C, X, p1 and p2
    are explicit expressions (declared as outputs by the caller).
    """
    vals = {k: v[0] for k, v in PARAMS.items()}
    vals.update(values or {})
    P = {k: c.parameter(k, vals[k], unit=PARAMS[k][1], doc=PARAMS[k][2]) for k in PARAMS}
    infl = c.parameter("inflation", inflation, unit="1",
                       doc="multiplier of the small dynamic factors (spool mass, cavity volumes)")
    st = static_solution(float(_value(p_s, P_S0)), **vals)
    kf = [orifice_coefficient(P["mu"], P[f], P["rho"]) for f in ("f1", "f2", "f3")]
    eps = P["dp_eps"] * 1e6

    def flows(p1, p2):
        return (orifice_flow((p_s - p1) * 1e6, k=kf[0], eps=eps), orifice_flow((p1 - p2) * 1e6, k=kf[1], eps=eps),
                orifice_flow((p2 - P["p_dr"]) * 1e6, k=kf[2], eps=eps))

    doc_x = "spool position from the spring's free position"
    if variant == "A":
        spool = SpoolPiston(c, "X", x0=st["X"], x_unit="mm", x_scale=1e-3, doc=doc_x)
        cav1 = Cavity(c, "p1", p0=st["p1"], doc="cavity 1 pressure")
        cav2 = Cavity(c, "p2", p0=st["p2"], doc="cavity 2 pressure")
        X, v, p1, p2 = spool.x, spool.v, cav1.p, cav2.p
        Q1, Q2, Q3 = flows(p1, p2)
        spool.connect(p1 - p2, F=P["F3"], C_spring=P["C_pr"], mass=P["m_s"], b=P["b_v"], inflation=infl)
        cav1.connect(Q1 - Q2, E=P["E"], V0=P["V1"], F=P["F3"], x=X, v=v, sign=+1, x_scale=1e-3, inflation=infl)
        cav2.connect(Q2 - Q3, E=P["E"], V0=P["V2"], F=P["F3"], x=X, v=v, sign=-1, x_scale=1e-3, inflation=infl)
    elif variant == "B":
        X = c.state("X", start=st["X"], unit="mm", doc=doc_x)
        p1 = c.algebraic("p1", start=st["p1"], unit="MPa", doc="cavity 1 pressure")
        p2 = c.algebraic("p2", start=st["p2"], unit="MPa", doc="cavity 2 pressure")
        Q1, Q2, Q3 = flows(p1, p2)
        c.ode(X, 1e3 * (Q1 - Q2) / P["F3"])
        c.alg(p1 - p2 - P["C_pr"] * X * 1e-3 / P["F3"] * 1e-6, name="force_balance")
        c.alg((Q1 - Q3) * 1e6, name="flow_balance")          # cm^3/s, for scaling
    else:
        k1s, k2s, k3s = (k ** 2 for k in kf)
        K23s = 1 / (1 / k2s + 1 / k3s)
        p1 = (k1s * p_s + K23s * P["p_dr"]) / (k1s + K23s)
        p2 = (k2s * p1 + k3s * P["p_dr"]) / (k2s + k3s)
        X = P["F3"] * (p1 - p2) * 1e6 / P["C_pr"] * 1e3
        Q1, Q2, Q3 = flows(p1, p2)
    return dict(X=X, p1=p1, p2=p2, Q1=Q1, Q2=Q2, Q3=Q3, static=st)


def _value(expr, default):
    try:
        return float(ca.DM(expr)) if isinstance(expr, (ca.SX, ca.DM)) and expr.is_constant() else default
    except Exception:  # noqa: BLE001 - a symbolic input: use the nominal value
        return default


def _check(variant, inflation, params, extra=()):
    if variant not in VARIANTS:
        raise ModelError(f"model 'selector': variant={variant!r} is not one of 'A', 'B', 'C'"
                         + _suggest(str(variant), VARIANTS))
    try:
        infl = float(inflation)
    except (TypeError, ValueError):
        infl = float("nan")
    if not (math.isfinite(infl) and infl > 0):
        raise ModelError(f"model 'selector': inflation={inflation!r} must be a positive finite number")
    known = set(PARAMS) | set(extra)
    unknown = [k for k in params if k not in known]
    if unknown:
        raise ModelError(f"model 'selector': unknown parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(repr(k) for k in unknown)}" + "".join(_suggest(k, known) for k in unknown)
                         + f"; valid parameters: {', '.join(sorted(known))}")
    return infl


def build(variant: str = "A", inflation: float = 1.0, *, with_engine: bool = False, regime: str = "max",
          **params) -> Model:
    """The selector alone (input ``p_s``, the governor's command pressure), or in the engine loop.

    Parameters
    ----------
    variant : {"A", "B", "C"}
    inflation : float
        Multiplier of the spool mass and cavity volumes (> 0).
    with_engine : bool
        True: :func:`build_loop` (the selector between the turbofan's governor and its fuel metering).
    regime : {"max", "idle"}
        The turbofan regime when ``with_engine``.
    **params
        Parameter overrides (``PARAMS``; with the engine also the turbofan's).

    Examples
    --------
    >>> m = build("A", inflation=10.0)
    >>> m.states
    ['X', 'v', 'p1', 'p2']
    """
    if with_engine:
        return build_loop(variant=variant, regime=regime, inflation=inflation, **params)
    infl = _check(variant, inflation, params)
    m = Model(f"selector_{variant}")
    p_s = m.input("p_s", P_S0, unit="MPa", doc="command pressure from the HP-speed governor")
    s = selector(m, p_s, variant=variant, inflation=infl, values={k: float(v) for k, v in params.items()})
    if variant == "C":
        for name, unit in (("X", "mm"), ("p1", "MPa"), ("p2", "MPa")):
            m.output(name, s[name], unit=unit)
    m.output("Q", s["Q1"] * 1e6, unit="cm^3/s", doc="supply flow")
    m.meta.update(variant=variant, inflation=infl)
    return m


def _turbofan_module():
    """The sibling model file gte_turbofan.py, imported from this file's directory."""
    key = "lpre_sym_bundled_gte_turbofan"
    if key not in sys.modules:
        path = Path(__file__).resolve().parent / "gte_turbofan.py"
        spec = importlib.util.spec_from_file_location(key, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        sys.modules[key] = mod
    return sys.modules[key]


def build_loop(variant: str = "A", regime: str = "max", inflation: float = 1.0, **params) -> Model:
    """The selector in the loop: governor servo -> command pressure -> selector spool -> fuel metering.

    The governor's servo position y sets the command pressure
    p_s = p_dr + dp_cmd * y; the selector spool position X sets the metering
    window, G = (X / X_max)^m_w, X_max being the steady spool position for
    y = 1. The selector's steady X is proportional to p_s - p_dr, so the
    loop has the turbofan's steady states; its dynamics add the selector's.
    Selector parameters are prefixed ``sel.``; turbofan ones keep their names.

    Examples
    --------
    >>> m = build_loop("B", regime="idle")
    >>> m.states
    ['hp.n', 'lp.n', 'gov.y', 'gov.zeta', 'sel.X']
    """
    gte = _turbofan_module()
    sel_params = {k[4:]: float(v) for k, v in params.items() if k.startswith("sel.")}
    eng_params = {k: v for k, v in params.items() if not k.startswith("sel.") and k != "dp_cmd"}
    infl = _check(variant, inflation, sel_params)
    gte._check_regime(regime)
    gte._check_params(eng_params)
    p = dict(gte._DEFAULTS, **{k: float(v) for k, v in eng_params.items()})
    ss = gte.steady(p, gte.REGIMES[regime])
    vals = {k: v[0] for k, v in PARAMS.items()}
    vals.update(sel_params)
    dp_cmd0 = float(params.get("dp_cmd", P_S0 - vals["p_dr"]))
    X_max0 = static_solution(vals["p_dr"] + dp_cmd0, **vals)["X"]

    m = Model(f"turbofan_selector_{variant}")
    P = gte.declare_parameters(m, p)
    n_dem = m.input("n_dem", gte.REGIMES[regime], unit="1", doc="throttle: demanded HP speed")
    sel = m.component("sel")
    dp_cmd = sel.parameter("dp_cmd", dp_cmd0, unit="MPa", doc="command pressure span for y = 1")
    X_max = sel.parameter("X_max", X_max0, unit="mm", doc="steady spool position at y = 1 (from C's sequence)")
    out = {}

    def metering(y):
        p_s = vals["p_dr"] + dp_cmd * y
        s = selector(sel, p_s, variant=variant, inflation=infl, values=vals)
        out.update(s)
        # the window only opens for X > 0: keep the base of the power positive
        return ca.fmax(s["X"] / X_max, 1e-6) ** P["m_w"]

    v = gte.turbofan(m, n_dem, P, ss, gov_signal=metering)
    # start values: the selector at the steady y of this regime
    st = static_solution(vals["p_dr"] + dp_cmd0 * ss["y"], **vals)
    for name in ("X", "p1", "p2"):
        full = f"sel.{name}"
        if full in m.start:
            m.set_values(**{full: st[name]})
    if variant == "C":
        for name, unit in (("X", "mm"), ("p1", "MPa"), ("p2", "MPa")):
            sel.output(name, out[name], unit=unit)
    m.output("G", v["G"], unit="1", doc="fuel flow / max-regime fuel flow")
    m.output("n_H", v["n_H"], unit="1")
    m.output("n_L", v["n_L"], unit="1")
    m.meta.update(variant=variant, regime=regime, inflation=infl)
    return m
