"""Twin-spool turbofan with a hydromechanical HP-rotor speed governor (paper 2, Fig. 4).

A nonlinear element-by-element model in relative units (speeds and fuel flow
divided by their values at the maximum regime), 4th order: the two rotor
speeds and the two states of an isodromic (proportional-integral)
hydromechanical governor. The same equations and parameters serve both
regimes; ``regime`` only chooses the throttle demand (and the start values,
which are the exact steady state), so an acceleration idle -> max is a step of
the input ``n_dem``.

Equations (``'`` = d/dt, relative units)::

    HP rotor   T_H n_H' = G n_H^(-q_t) - n_H^(q_c)        turbine torque ~ G/n_H^q_t, compressor ~ n_H^q_c
    LP rotor   T_L n_L' = G^r - n_L^(q_l)                 LP turbine torque ~ G^r, fan torque ~ n_L^q_l
    governor   s = k_n (n_dem^2 - n_H^2)/2 - zeta         centrifugal sensor against the lever spring,
                                                          minus the isodromic feedback: pilot-valve opening
               y' = K_s s                                 servo piston of the metering needle (integrator)
               zeta' = k_i K_s s - zeta / T_i             isodrome (dashpot + spring) feedback
    metering   G = y^m_w                                  profiled metering window

The isodrome makes the governor isochronous: in steady state n_H = n_dem,
zeta = 0, G = n_H^(q_c+q_t), y = G^(1/m_w), n_L = G^(r/q_l). The HP spool is
not loaded by the LP spool in this model (the HP compressor's inlet
conditions are taken as fixed), so the Jacobian is block triangular: the LP
root is -q_l n_L^(q_l-1)/T_L, the other three are the roots of the HP +
governor loop

    s (s + c)(s + a) + g (s + 1/T_i) = 0,
    a = (q_c+q_t) n_H^(q_c-1)/T_H,  c = 1/T_i + k_i K_s,
    g = (n_H^(-q_t)/T_H) * K_s k_n n_H * m_w y^(m_w-1).

Calibration (how the parameter values below were derived; :func:`calibrate`
repeats it and the tests check the resulting eigenvalues):

* Chosen physically: idle HP speed n_H = 0.70 and LP speed n_L = 0.35; HP
  self-regulation a = 2.0 1/s at max and 1.0 1/s at idle (rotor time
  constants 0.5 s and 1 s); turbine torque exponent q_t = 1 (power ~ fuel at
  fixed gas state); at max the third root of the HP loop at -2 1/s and the
  LP root at -2.5 1/s.
* From the targets: matching the cubic's coefficients at max with
  (s + 2)(s^2 + 20.4 s + 214.29) — the roots -10.2 +- 10.5i and -2 — gives
  c, g_max and T_i in closed form (a + c = 22.4, a c + g = 255.09,
  g/T_i = 428.58). At idle, requiring the root -17 makes the cubic linear in
  g_idle; the ratio g_idle/g_max then fixes the metering-window exponent m_w.
  q_c follows from a_idle/a_max = 0.7^(q_c-1). The LP exponents follow from
  its roots -2.5 (max) and -0.9 (idle) and n_L(idle) = 0.35.
* Result: max regime -10.2 +- 10.5i, -2.0, -2.5; idle regime -17.0,
  -2.2 +- 1.55i, -0.9 (stiffness 17/0.9 = 18.9, the paper's "about 20").
  The third root at max (-2) is chosen so that at idle the pair stays slow
  (|λ| = 2.7): with Euler, the real root -17 then limits the accurate step
  (h = 0.0114 s, the paper's 0.01 s) as in Fig. 4; with a third root at -4
  the idle pair would be -3.2 +- 3.4i and its damping error would limit h.

Mechanical stops of the servo piston (``limit``) keep y in [0.2, 1.1]; the
governor has no acceleration schedule, so an idle -> max acceleration is
limited by the stop, as a governor on its maximum-fuel stop is.

Example
-------
>>> from lpre_sym.model import load_model
>>> m = load_model("gte_turbofan", regime="idle")
>>> m.inputs
['n_dem']
"""

from __future__ import annotations

import math
from typing import Dict


from lpre_sym.elements import IsodromicGovernor, Spool
from lpre_sym.errors import ModelError
from lpre_sym.model import Component, Model, _suggest

REGIMES = {"max": 1.0, "idle": 0.70}

# Targets of paper 2's Fig. 4 and the physically chosen values (see the docstring).
TARGETS = dict(pair_max=complex(-10.2, 10.5), third_max=-2.0, lp_max=-2.5, fast_idle=-17.0, lp_idle=-0.9)
CHOICES = dict(n_idle=0.70, nl_idle=0.35, a_max=2.0, a_idle=1.0, q_t=1.0, k_n=1.0)


def calibrate(targets: Dict[str, complex] = TARGETS, choices: Dict[str, float] = CHOICES) -> Dict[str, float]:
    """Parameter values from the target roots by matching characteristic polynomials.

    Returns the dict of parameter values used as the defaults of :func:`build`.

    Examples
    --------
    >>> p = calibrate()
    >>> round(p["T_i"], 4)
    0.5
    """
    t, ch = dict(TARGETS, **targets), dict(CHOICES, **choices)
    lam, r3 = complex(t["pair_max"]), float(t["third_max"])
    s1, p1 = -2 * lam.real, abs(lam) ** 2          # s^2 + s1 s + p1 for the pair
    a_m, a_i, n_i = ch["a_max"], ch["a_idle"], ch["n_idle"]
    # max: s^3 + (a+c) s^2 + (a c + g) s + g/T_i == (s - r3)(s^2 + s1 s + p1)
    c = s1 - r3 - a_m
    g_m = p1 - s1 * r3 - a_m * c
    T_i = g_m / (-p1 * r3)
    if not (c > 1.0 / T_i and g_m > 0):
        raise ModelError("gte_turbofan calibration: the chosen third root and HP self-regulation give no "
                         "physical governor (need c > 1/T_i, g > 0); change third_max or a_max")
    # idle: the root s = fast_idle of s (s+c)(s+a) + g (s + 1/T_i)
    s = float(t["fast_idle"])
    g_i = -s * (s + c) * (s + a_i) / (s + 1.0 / T_i)
    q_t = ch["q_t"]
    q_c = 1.0 + math.log(a_i / a_m) / math.log(n_i)
    T_H = (q_c + q_t) / a_m
    G_i = n_i ** (q_c + q_t)
    # g_i/g_m = n_i^(-q_t) * n_i * (y_i)^(m-1), y_i = G_i^(1/m)  ->  G_i^((m-1)/m) = ratio
    ratio = g_i / g_m * n_i ** (q_t - 1.0)
    e = math.log(ratio) / math.log(G_i)           # (m-1)/m
    m_w = 1.0 / (1.0 - e)
    k_n = ch["k_n"]
    K_s = g_m * T_H / (k_n * m_w)
    k_i = (c - 1.0 / T_i) / K_s
    # LP: root -q_l n_L^(q_l-1)/T_L ; max n_L = 1
    q_l = 1.0 + math.log(t["lp_idle"] / t["lp_max"]) / math.log(ch["nl_idle"])
    T_L = -q_l / t["lp_max"]
    r = q_l * math.log(ch["nl_idle"]) / math.log(G_i)
    return dict(T_H=T_H, q_t=q_t, q_c=q_c, T_L=T_L, q_l=q_l, r=r, K_s=K_s, k_n=k_n, k_i=k_i, T_i=T_i, m_w=m_w)


_DEFAULTS = calibrate()

_DOC = {
    "T_H": ("s", "HP rotor inertia time constant (J w^2 / P at max); from a_max = (q_c+q_t)/T_H = 2 1/s"),
    "q_t": ("1", "HP turbine torque ~ G / n_H^q_t at fixed fuel (power ~ fuel): chosen 1"),
    "q_c": ("1", "HP compressor torque ~ n_H^q_c along the operating line; from a_idle/a_max = 0.7^(q_c-1)"),
    "T_L": ("s", "LP rotor time constant; from the LP root -2.5 1/s at max (= -q_l/T_L)"),
    "q_l": ("1", "fan torque ~ n_L^q_l; from the LP roots -2.5 (max) and -0.9 (idle) at n_L(idle) = 0.35"),
    "r": ("1", "LP turbine torque ~ G^r; from n_L(idle) = 0.35 at the idle fuel flow"),
    "K_s": ("1/s", "servo piston velocity per unit pilot-valve opening; from the max cubic's g"),
    "k_n": ("1", "centrifugal sensor gain (normalises the pilot-valve opening): 1"),
    "k_i": ("1", "isodrome feedback gain; from c = 1/T_i + k_i K_s of the max cubic"),
    "T_i": ("s", "isodrome time constant; from g/T_i = 428.58 of the max cubic"),
    "m_w": ("1", "metering window profile exponent, G = y^m_w; from the idle root -17"),
}


def _param(c, name, value):
    unit, doc = _DOC[name]
    return c.parameter(name, value, unit=unit, doc=doc)


def steady(params: Dict[str, float], n_dem: float) -> Dict[str, float]:
    """The exact steady state (isochronous governor) for a demanded HP speed."""
    p = dict(_DEFAULTS, **params)
    G = n_dem ** (p["q_c"] + p["q_t"])
    return dict(n_H=n_dem, n_L=G ** (p["r"] / p["q_l"]), y=G ** (1.0 / p["m_w"]), zeta=0.0, G=G)


# -- elements ---------------------------------------------------------------------
# The rotors and the governor are lpre_sym.elements' Spool and IsodromicGovernor: the governor
# needs the HP speed and the rotors need the governor's fuel flow, so each declares its states
# first and its equations afterwards.

def hp_spool(c: Component, *, start):
    """HP spool; drive with ``G * n**(-q_t) - n**q_c`` (turbine minus compressor torque)."""
    return Spool(c, start, "HP rotor speed / its max-regime value")


def lp_spool(c: Component, *, start):
    """LP spool; drive with ``G**r - n**q_l`` (LP turbine minus fan torque)."""
    return Spool(c, start, "LP rotor speed / its max-regime value")


def isodromic_governor(c: Component, n, n_dem, *, K_s, k_n, k_i, T_i, m_w, y0, y_lim=(0.2, 1.1)):
    """:class:`lpre_sym.elements.IsodromicGovernor` with the profiled metering window G = y^m_w.

    Returns (fuel flow expression, servo position symbol, pilot-valve opening expression).
    """
    gov = IsodromicGovernor(c, n, n_dem, K_s=K_s, k_n=k_n, k_i=k_i, T_i=T_i, y0=y0, y_lim=y_lim)
    return gov.y ** m_w, gov.y, gov.sigma


def turbofan(m, n_dem, P, ss, gov_signal=None):
    """The two spools and the governor in model ``m``; returns a dict of the main symbols.

    ``gov_signal`` (optional) maps the servo position y to the fuel flow
    instead of the metering window y**m_w (used by the selector loop).
    """
    hp = hp_spool(m.component("hp"), start=ss["n_H"])
    lp = lp_spool(m.component("lp"), start=ss["n_L"])
    G, y, sig = isodromic_governor(m.component("gov"), hp.n, n_dem, K_s=P["K_s"], k_n=P["k_n"], k_i=P["k_i"],
                                   T_i=P["T_i"], m_w=P["m_w"], y0=ss["y"])
    if gov_signal is not None:
        G = gov_signal(y)
    hp.drive(G * hp.n ** (-P["q_t"]) - hp.n ** P["q_c"], P["T_H"])
    lp.drive(G ** P["r"] - lp.n ** P["q_l"], P["T_L"])
    return dict(n_H=hp.n, n_L=lp.n, y=y, G=G, sigma=sig)


def declare_parameters(m, p):
    """Declare every turbofan parameter of ``p`` in ``m``; returns their symbols by name."""
    return {k: _param(m, k, p[k]) for k in _DEFAULTS}


def _check_regime(regime):
    if regime not in REGIMES:
        raise ModelError(f"model 'gte_turbofan': regime={regime!r} is not one of "
                         f"{', '.join(repr(k) for k in REGIMES)}" + _suggest(str(regime), REGIMES))


def _check_params(params):
    unknown = [k for k in params if k not in _DEFAULTS]
    if unknown:
        raise ModelError(f"model 'gte_turbofan': unknown parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(repr(k) for k in unknown)}"
                         + "".join(_suggest(k, _DEFAULTS) for k in unknown)
                         + f"; valid parameters: {', '.join(sorted(_DEFAULTS))}")
    for k, v in params.items():
        try:
            ok = math.isfinite(float(v))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ModelError(f"model 'gte_turbofan': parameter {k!r} = {v!r} must be a finite number")


def build(regime: str = "max", **params) -> Model:
    """The turbofan + HP-speed governor model at a regime.

    Parameters
    ----------
    regime : {"max", "idle"}
        Sets the throttle demand ``n_dem`` (1.0 or 0.70) and the start values
        (the exact steady state).
    **params
        Overrides of the parameters (see ``_DOC``); unknown names raise
        :class:`~lpre_sym.errors.ModelError`.

    Examples
    --------
    >>> m = build("idle")
    >>> m.states
    ['hp.n', 'lp.n', 'gov.y', 'gov.zeta']
    """
    _check_regime(regime)
    _check_params(params)
    p = dict(_DEFAULTS, **{k: float(v) for k, v in params.items()})
    ss = steady(p, REGIMES[regime])
    m = Model("gte_turbofan")
    P = declare_parameters(m, p)
    n_dem = m.input("n_dem", REGIMES[regime], unit="1", doc="throttle: demanded HP speed (lever spring preload)")
    v = turbofan(m, n_dem, P, ss)
    m.output("G", v["G"], unit="1", doc="fuel flow / max-regime fuel flow")
    m.output("n_H", v["n_H"], unit="1")
    m.output("n_L", v["n_L"], unit="1")
    m.output("sigma", v["sigma"], unit="1", doc="pilot-valve opening")
    m.meta.update(regime=regime, targets=TARGETS)
    return m
