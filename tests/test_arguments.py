"""Every numeric argument of the public analyses, and every physical parameter of the elements, checked.

Table-driven: for each function and argument, each class of bad value (the wrong type: a string, None
where it is not allowed, a bool for a number; not finite: nan, inf; out of range: negative, zero,
huge) raises a house error (an ``LpreError``) whose message names the argument and shows the value —
before any numerics: the linearisation every analysis starts with is replaced by a function that
fails the test if it is reached. Then the reported cases with their true answers (closed forms and
Lambert W, not this package's numbers), and the elements' parameters.
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym import elements as el
from lpre_sym.errors import LpreError, ModelError, SpecError


def _loop(k=2.0, tau=0.1):
    """L(s) = k e^{-s tau}/(s + 1) from e to y: the loop of the margins docstring and tests/test_margins.py."""
    m = ls.Model("loop")
    x = m.state("x")
    e = m.input("e")
    m.ode(x, -x + k * m.delay(e, tau, name="d"))
    m.output("y", x)
    return m


def _lag(a=-1.0, b=-0.5, tau=1.0):
    """x' = a x + b x(t - tau) + u, y = x: lambda - a - b e^{-lambda tau} = 0."""
    m = ls.Model("lag")
    x = m.state("x")
    u = m.input("u")
    m.ode(x, a * x + b * m.delay(x, tau, name="d") + u)
    m.output("y", x)
    return m


LOOP, LAG = _loop(), _lag()

STR, NONE, BOOL, NAN, INF, NEG, ZERO = "abc", None, True, math.nan, math.inf, -1.0, 0.0
TYPES, NONFINITE = [STR, NONE, BOOL], [NAN, INF]
OPTIONAL_TYPES = [STR, BOOL]               # None is the default of these


def _calls():
    """(function, argument, call taking the bad value, the bad values)."""
    mg = lambda name: (lambda v: ls.margins(LOOP, "e", "y", **{name: v}))          # noqa: E731
    st = lambda name: (lambda v: ls.stability(LAG, **{name: v}))                   # noqa: E731
    ex = lambda name: (lambda v: ls.exact_spectrum(LAG, **{name: v}))              # noqa: E731
    fr = lambda name: (lambda v: ls.frequency_response(LAG, "u", "y", **{name: v}))  # noqa: E731
    return [
        ("margins", "f_min", mg("f_min"), OPTIONAL_TYPES + NONFINITE + [NEG, ZERO, 1e300]),
        ("margins", "f_max", mg("f_max"), OPTIONAL_TYPES + NONFINITE + [NEG, ZERO, 1e300]),
        ("margins", "points_per_decade", mg("points_per_decade"), TYPES + NONFINITE + [NEG, ZERO, 2.5, 1e8]),
        ("margins", "xtol", mg("xtol"), TYPES + NONFINITE + [NEG, ZERO, 0.5, 1e300]),
        ("stability", "margin", st("margin"), TYPES + NONFINITE + [-math.inf]),
        ("stability", "tol", st("tol"), TYPES + NONFINITE + [NEG, ZERO, 1e300]),
        ("stability", "max_points", st("max_points"), TYPES + NONFINITE + [NEG, ZERO, 2.5, 1e300]),
        ("stability", "validate", st("validate"), [STR, NONE, 1, 0.0]),
        ("exact_spectrum", "f_max", ex("f_max"), TYPES + NONFINITE + [NEG, ZERO]),
        ("exact_spectrum", "re_min", ex("re_min"), OPTIONAL_TYPES + NONFINITE + [-math.inf, ZERO, 1.0, 1e300]),
        ("exact_spectrum", "re_max", ex("re_max"), OPTIONAL_TYPES + NONFINITE + [-1e4, -1e300]),
        ("exact_spectrum", "tol", ex("tol"), TYPES + NONFINITE + [NEG, ZERO, 1e300]),
        ("exact_spectrum", "max_points", ex("max_points"), TYPES + NONFINITE + [NEG, ZERO, 2.5, 1e300]),
        ("exact_spectrum", "validate", ex("validate"), [STR, NONE, 1]),
        ("exact_spectrum", "return_info", ex("return_info"), [STR, NONE, 1]),
        ("exact_spectrum", "seeds", ex("seeds"), [STR, [NAN], [INF], [complex(INF, 0)], ["1"]]),
        ("freqresp", "freqs_hz", lambda v: ls.freqresp(LAG, "u", "y", v),
         [STR, NONE, BOOL, [True, False], ["1"], [NAN], [INF], [NEG], [1e300], np.ones((2, 2)),
          np.ones(10 ** 6 + 1)]),
        ("frequency_response", "f_min", fr("f_min"), OPTIONAL_TYPES + NONFINITE + [NEG, ZERO, 1e300]),
        ("frequency_response", "f_max", fr("f_max"), OPTIONAL_TYPES + NONFINITE + [NEG, ZERO, 1e300]),
        ("frequency_response", "n", fr("n"), TYPES + NONFINITE + [NEG, ZERO, 1.0, 2.5, 1e300]),
        ("frequency_response", "freqs_hz", fr("freqs_hz"), [STR, BOOL, [NAN], [INF], [NEG], [1e300]]),
        ("modes", "f_max", lambda v: ls.modes([-1.0 + 60j, -1.0 - 60j], f_max=v), TYPES + NONFINITE + [NEG]),
        ("modes", "match_tol", lambda v: ls.modes([-1.0 + 60j], match_tol=v), [STR, NONE] + NONFINITE + [NEG, ZERO]),
        ("modes", "re_min", lambda v: ls.modes([-1.0 + 60j], re_min=v), OPTIONAL_TYPES + NONFINITE),
    ]


def _id(v):
    if isinstance(v, np.ndarray):
        return f"array{v.shape}"
    return repr(v)[:20]


ROWS = [pytest.param(fn, name, call, v, id=f"{fn}-{name}={_id(v)}") for fn, name, call, values in _calls()
        for v in values]


def _shows(msg, v):
    """The message shows the bad value (as the checks print it)."""
    if isinstance(v, (list, np.ndarray)):
        return True    # an array is named by the offending element or its shape
    tokens = {repr(v), str(v)}
    if isinstance(v, float) and math.isfinite(v):
        tokens |= {f"{v:g}", repr(float(v))}
        if v.is_integer():
            tokens.add(str(int(v)))
    return any(t in msg for t in tokens)


@pytest.fixture
def no_numerics(monkeypatch):
    """Every analysis starts with the delayed linearisation: reaching it fails the test."""
    def reached(*args, **kwargs):
        raise AssertionError("the analysis reached its numerics before refusing the argument")
    from lpre_sym.analysis import certificate, margins, response, spectrum

    for mod in (certificate, margins, response, spectrum):
        monkeypatch.setattr(mod, "delayed_linearization", reached)


@pytest.mark.parametrize("fn, name, call, value", ROWS)
def test_bad_argument_is_refused_before_any_numerics(no_numerics, fn, name, call, value):
    with pytest.raises(LpreError) as info:
        call(value)
    msg = str(info.value)
    assert isinstance(info.value, ValueError) and not isinstance(info.value, AssertionError)
    assert f"`{name}`" in msg, msg
    assert _shows(msg, value), msg


@pytest.mark.parametrize("kw", [dict(match_tol=1e300), dict(match_tol=True), dict(match_tol=0.0),
                                dict(oscillatory="yes"), dict(oscillatory=None)], ids=repr)
def test_modes_keywords_are_checked(kw):
    with pytest.raises(SpecError, match=f"`{next(iter(kw))}`"):
        ls.modes([-1.0 + 60j], **kw)


@pytest.mark.parametrize("call", [
    lambda: ls.margins(LOOP, "e", "y", f_min=10.0, f_max=1.0),
    lambda: ls.frequency_response(LAG, "u", "y", f_min=10.0, f_max=1.0),
], ids=["margins", "frequency_response"])
def test_band_upside_down_is_refused(no_numerics, call):
    with pytest.raises(SpecError, match="f_min"):
        call()


# -- the reported cases, with their true answers ----------------------------------------------------

def _gm_closed_form(k=2.0, tau=0.1):
    """GM of k e^{-s tau}/(s + 1): the first phase crossover solves atan(w) + w tau = pi; GM = sqrt(1 + w^2)/k."""
    w180 = brentq(lambda w: math.atan(w) + w * tau - math.pi, 1e-9, math.pi / tau + 10)
    return math.sqrt(1 + w180 ** 2) / k


def test_reported_margins_xtol_huge_is_refused_and_sane_ones_give_the_true_gain_margin():
    with pytest.raises(SpecError, match="`xtol`.*1e\\+300"):
        ls.margins(LOOP, "e", "y", xtol=1e300)
    gm = _gm_closed_form()
    assert gm == pytest.approx(8.175, abs=1e-3)
    for xtol in (1e-13, 1e-6, 1e-4, 1e-2):      # a coarse xtol no longer loses the phase crossovers
        mg = ls.margins(LOOP, "e", "y", xtol=xtol)
        assert mg.gain_margin == pytest.approx(gm, rel=1e-8), xtol


def test_reported_points_per_decade_huge_is_refused_without_allocating(no_numerics):
    with pytest.raises(SpecError, match="`points_per_decade`.*\\[10, 10000\\]"):
        ls.margins(LOOP, "e", "y", points_per_decade=1e8)


def test_margins_grid_over_the_cap_is_refused_before_it_is_built():
    # the default band spans 10^-3 of the slowest to 10^2 of the fastest rate: 41 decades here, which
    # at 10^4 points per decade would be 410 001 frequencies
    m = ls.Model("stiff")
    x1, x2, e = m.state("x1"), m.state("x2"), m.input("e")
    m.ode(x1, -1e-11 * x1 + e)
    m.ode(x2, -1e25 * x2 + x1)
    m.output("y", x2)
    with pytest.raises(SpecError, match="410001 frequencies.*points_per_decade"):
        ls.margins(m, "e", "y", points_per_decade=10 ** 4)


def _lambert_roots(a, b, tau, branches=60):
    """Roots of lambda - a - b e^{-lambda tau}: lambda = a + W_k(b tau e^{-a tau}) / tau."""
    return np.array([a + complex(lambertw(b * tau * math.exp(-a * tau), k)) / tau
                     for k in range(-branches, branches + 1)])


def test_reported_stability_margin_huge_is_a_house_error_and_a_sane_one_is_right():
    with pytest.raises(SpecError, match="`margin`.*1e\\+300") as info:
        ls.stability(LAG, margin=1e300)
    assert "50" in str(info.value) and "τ_max = 1 s" in str(info.value)
    # margin 2 on x' = -x - 0.5 x(t - 1): the roots with Re >= -2 from Lambert W
    lam = _lambert_roots(-1.0, -0.5, 1.0)
    ref = lam[lam.real >= -2.0]
    cert = ls.stability(LAG, margin=2.0)
    assert cert.count == ref.size and not cert.stable
    assert np.max(np.abs(np.sort_complex(cert.roots) - np.sort_complex(ref))) < 1e-8


def test_stability_margin_whose_region_is_too_large_to_count_is_refused_before_the_count():
    # margin 30 on a delay of 1 s: the roots with Re >= -30 lie out to |lambda| ~ 0.5 e^30
    with pytest.raises(SpecError, match="max_points"):
        ls.stability(LAG, margin=30.0)


def test_valid_edge_values_work():
    ls.stability(LAG, margin=0.0, validate=np.bool_(False))
    assert ls.freqresp(LAG, "u", "y", 0.0).shape == (1,)
    assert ls.freqresp(LAG, "u", "y", [0, 1, 2]).shape == (3,)          # integers are frequencies too
    r = ls.frequency_response(LAG, "u", "y", f_min=1.0, f_max=2.0, n=2)
    np.testing.assert_allclose(r.freqs, [1.0, 2.0])
    roots = ls.exact_spectrum(LAG, f_max=1.0, re_min=-5.0, re_max=1.0, seeds=None)
    lam = _lambert_roots(-1.0, -0.5, 1.0)
    ref = lam[(lam.real >= -5.0) & (lam.imag >= 0) & (lam.imag <= 2 * math.pi)]
    assert roots.size == ref.size


# -- element parameters -------------------------------------------------------------------------------

def _line(c, v):
    return el.Line(c, L=v, xi=1e-6, G0=1.0)


ELEMENTS = {
    "L": (_line, "Line"),
    "C": (lambda c, v: el.LiquidVolume(c, C=v, rho=1000.0, p0=1.0), "LiquidVolume"),
    "rho": (lambda c, v: el.LiquidVolume(c, C=1e-3, rho=v, p0=1.0), "LiquidVolume"),
    "V": (lambda c, v: el.GasVolume(c, kap=1.2, V=v, p0=1.0), "GasVolume"),
    "J": (lambda c, v: el.Rotor(c, J=v, w0=100.0), "Rotor"),
}


@pytest.mark.parametrize("value", [math.inf, 0.0, -1.0, math.nan], ids=["inf", "zero", "negative", "nan"])
@pytest.mark.parametrize("param", sorted(ELEMENTS))
def test_reported_element_parameters_inf_zero_negative(param, value):
    make, kind = ELEMENTS[param]
    with pytest.raises(ModelError) as info:
        make(ls.Model("e").component("part"), value)
    msg = str(info.value)
    assert f"{kind} 'part'" in msg and f"`{param}`" in msg and repr(value) in msg, msg


@pytest.mark.parametrize("value", ["83", None, True, [1.0], 1j], ids=repr)
@pytest.mark.parametrize("param", sorted(ELEMENTS))
def test_element_parameters_of_the_wrong_kind(param, value):
    make, kind = ELEMENTS[param]
    with pytest.raises(ModelError) as info:        # not a bare TypeError from CasADi
        make(ls.Model("e").component("part"), value)
    assert f"{kind} 'part'" in str(info.value) and f"`{param}`" in str(info.value)


def test_every_element_checks_its_parameters():
    m = ls.Model("all")
    c = m.component
    cases = [
        (lambda: el.DistributedLine(c("d1"), length=0.0, area=0.01, a=1000.0), "DistributedLine 'd1'", "length"),
        (lambda: el.DistributedLine(c("d2"), length=1.0, area=-0.01, a=1000.0), "DistributedLine 'd2'", "area"),
        (lambda: el.DistributedLine(c("d3"), length=1.0, area=0.01, a=math.inf), "DistributedLine 'd3'", "a"),
        (lambda: el.Line(c("l"), L=1.0, xi=-1e-6, G0=1.0), "Line 'l'", "xi"),
        (lambda: el.Line(c("l2"), L=1.0, xi=0.0, G0=math.nan), "Line 'l2'", "G0"),
        (lambda: el.GasVolume(c("g"), kap=0.9, V=1.0, p0=1.0), "GasVolume 'g'", "kap"),
        (lambda: el.GasGenerator(c("gg"), p0=1, k0=1, RT0=1, GT0=1, kap=1.3, V=1, RT_n=1, k_n=1, nu=1,
                                 tau_o=0.0, tau_f=0.01), "GasGenerator 'gg'", "tau_o"),
        (lambda: el.CombustionChamber(c("cc"), kap=1.2, V=0.1, p0=1, RT_n=1, k_n=2, eps=0.3, A_t=0.0, gamma=0.65),
         "CombustionChamber 'cc'", "A_t"),
        (lambda: el.Spool(c("s"), 1.0, "spool").drive(0.0, -1.0), "Spool 's'", "T"),
        (lambda: el.IsodromicGovernor(c("gov"), 1.0, 1.0, K_s=1.0, k_n=1.0, k_i=0.1, T_i=0.0, y0=0.5),
         "IsodromicGovernor 'gov'", "T_i"),
        (lambda: el.SpoolPiston(c("sp"), x0=0.0).connect(0.1, F=1e-4, C_spring=1e4, mass=0.0), "SpoolPiston 'sp.X'",
         "mass"),
        (lambda: el.Cavity(c("cv"), "p", p0=1.0).connect(0.0, E=-1.0, V0=1e-6, F=1e-4, x=0.0, v=0.0),
         "Cavity 'cv.p'", "E"),
        (lambda: el.Cavity(c("cv2"), "p", p0=1.0).connect(0.0, E=1e9, V0=1e-6, F=1e-4, x=0.0, v=0.0, sign=2),
         "Cavity 'cv2.p'", "sign"),
    ]
    for make, where, name in cases:
        with pytest.raises(ModelError) as info:
            make()
        assert where in str(info.value) and f"`{name}`" in str(info.value), str(info.value)


@pytest.mark.parametrize("call, name", [
    (lambda: el.pump_power(1.0, 1.0, rho=0.0, eta=0.5), "rho"),
    (lambda: el.pump_torque(1.0, 1.0, 1.0, rho=1.0, eta=1.5), "eta"),
    (lambda: el.pump_rise(1.0, 1.0, dp_n=1.0, G_n=0.0, w_n=1.0, h0=1.2), "G_n"),
    (lambda: el.turbine_flow(2.0, 1.0, 0.2, A_T=-1.0, kap=1.3), "A_T"),
    (lambda: el.turbine_work(2.0, 1.0, 0.2, kap=1.0, eta_T=0.8), "kap"),
    (lambda: el.nozzle_gamma(1.0), "kap"),
    (lambda: el.nozzle_flow(1.0, 1.0, A_t="47.7", gamma=0.65), "A_t"),
    (lambda: el.ssqrt(0.0, 0.0), "eps"),
    (lambda: el.orifice_coefficient(0.7, 1e-6, -800.0), "rho"),
    (lambda: el.quadratic_loss(1.0, math.nan), "xi"),
    (lambda: el.Inflow(1.0, 1.5, 0.01, "tau"), "ox_fraction"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_element_functions_check_their_numbers(call, name):
    with pytest.raises(ModelError, match=f"`{name}`"):
        call()


def test_parameter_symbols_stay_accepted_and_are_checked_through_their_values():
    m = ls.Model("p")
    L = m.parameter("L", 80.0, unit="1/m")
    xi = m.parameter("xi", 1e-6)
    line = el.Line(m.component("l"), L=L, xi=xi + xi, G0=100.0)       # a symbol and an expression of parameters
    line.connect(0.5, 0.4)
    assert "L" in m.parameters
    bad = m.parameter("Lbad", -80.0, unit="1/m")
    with pytest.raises(ModelError, match=r"Line 'l2'.*`L`.*'Lbad' = -80.0"):
        el.Line(m.component("l2"), L=bad, xi=xi, G0=100.0)
    with pytest.raises(ModelError, match="`c`"):
        el.Line(None, L=1.0, xi=0.0, G0=1.0)
