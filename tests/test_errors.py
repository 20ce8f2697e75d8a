"""Every user error, table-driven: exception type, its built-in base, and the words of its message.

Each row builds one bad input and names the culprit that the message must
repeat. Rows whose module has not landed yet are skipped (importorskip), so
the table grows with the library. A meta-test checks that the public
callables reject an unknown keyword with a TypeError that names it.
"""

import importlib
import inspect
import math
import re
import warnings

import casadi as ca
import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.errors import (ConvergenceError, DelayError, LpreError, LpreWarning, ModelError, ModelFileError,
                             SimulationError, SpecError, SpectrumError, StepSizeWarning,
                             StructuralSingularityError, UnbalancedModelError, UndeclaredSymbolError,
                             UnstableApproximantWarning)


def _mod(name):
    """Where the functions of the old module ``name`` are: the public package (``plots``: its figures)."""
    return importlib.import_module("lpre_sym.plots") if name == "plots" else ls


def delayed():
    """x' = -k x + x(t - 0.1) + u, y = x."""
    m = ls.Model("base")
    k = m.parameter("k", 2.0)
    x = m.state("x", 1.0)
    u = m.input("u", 0.5)
    m.ode(x, -k * x + m.delay(x, 0.1, name="dly") + u)
    m.output("y", x)
    return m


def lag():
    """x' = -k x + u (no delays)."""
    m = ls.Model("lag")
    k = m.parameter("k", 2.0)
    x = m.state("x", 1.0)
    u = m.input("u", 0.5)
    m.ode(x, -k * x + u)
    m.output("y", x)
    return m


# -- the bad inputs ------------------------------------------------------------------

def unbalanced_alg():
    m = ls.Model("ub")
    x = m.state("x")
    m.algebraic("zz")
    m.ode(x, -x)
    m.check()


def state_without_ode():
    m = ls.Model("ub")
    m.state("xq")
    m.check()


def two_odes():
    m = ls.Model("two")
    x = m.state("xx")
    m.ode(x, -x)
    m.ode(x, -2 * x)


def singular_block():
    m = ls.Model("sing")
    x = m.state("x")
    z1 = m.algebraic("z1")
    m.algebraic("z2")
    m.ode(x, -x + z1)
    m.alg(z1 - x, name="g1")
    m.alg(z1 - 2 * x, name="g2")  # z2 appears in no equation
    m.check()


def undeclared_symbol():
    m = ls.Model("u")
    x = m.state("x")
    m.ode(x, -ca.SX.sym("qq") * x)


def foreign_symbol():
    other = ls.Model("other")
    q = other.state("qforeign")
    m = ls.Model("mine")
    x = m.state("x")
    m.ode(x, q - x)


def delay_negative():
    m = ls.Model("d")
    x = m.state("x")
    m.delay(x, -0.1, name="dneg")


def delay_nan():
    m = ls.Model("d")
    x = m.state("x")
    m.delay(x, float("nan"), name="dnan")


def delay_of_state_tau():
    m = ls.Model("d")
    x = m.state("xs")
    m.delay(x, 0.1 + x, name="dstate")


def delay_parameter_goes_negative():
    m = ls.Model("d")
    T = m.parameter("T", 0.1)
    x = m.state("x")
    m.ode(x, -m.delay(x, T, name="dT"))
    m.with_parameters(T=-0.2)


def nonfinite_parameter():
    ls.Model("nf").parameter("kk", float("inf"))


def nonfinite_start():
    ls.Model("nf").state("xstart", start=float("nan"))


def parameter_not_a_number():
    delayed().with_parameters(k="abc")


def nonfinite_input_value():
    ls.steady_state(lag(), inputs={"u": float("nan")})


def input_not_a_number():
    ls.steady_state(lag(), inputs={"u": "abc"})


def nonfinite_guess():
    ls.steady_state(lag(), guess={"x": float("inf")})


def unknown_spec():
    _mod("approximants").approximant("pade:x3")


def spec_degree_zero():
    _mod("approximants").approximant("taylor0:0")


def spec_m_above_n():
    _mod("approximants").approximant("pade:3,2")


def unknown_spec_in_approximate():
    ls.approximate(delayed(), "padé:2")


def unknown_delay_in_scheme():
    ls.approximate(delayed(), {"dlyy": "pade:2"})


def scheme_missing_delay():
    ls.approximate(delayed(), {})


def unknown_method():
    _mod("methods").method("rk9")


def unknown_method_in_step_advice():
    _mod("methods").step_advice([-1.0], method="rk9")


def unknown_method_in_simulate():
    _mod("simulate").simulate(lag(), 0.1, method="rk9")


def unknown_parameter():
    lag().with_parameters(kay=2.0)


def unknown_parameter_load_model():
    ls.load_model("gte_turbofan", K_zz=2.0)


def unknown_input_steady():
    ls.steady_state(lag(), inputs={"uu": 1.0})


def unknown_input_simulate():
    _mod("simulate").simulate(lag(), 0.1, inputs={"uu": 1.0})


def unknown_guess():
    ls.steady_state(lag(), guess={"xx": 1.0})


def unknown_output_freqresp():
    ls.freqresp(delayed(), "u", "yy", [1.0])


def unknown_input_freqresp():
    ls.freqresp(delayed(), "uu", "y", [1.0])


def unknown_result_name():
    res = _mod("simulate").simulate(lag(), 0.01, h=1e-3)
    res["xq"]


def nonfinite_freqs():
    ls.freqresp(delayed(), "u", "y", [1.0, float("nan")])


def modes_nonfinite_fmax():
    ls.modes([-1 + 2j], f_max=float("nan"))


def modes_nonfinite_eigenvalue():
    ls.modes([-1.0, complex("nan+1j")], f_max=10.0)


def linearize_with_delays():
    ls.linearize(delayed())


def missing_model_file():
    ls.load_model("/nonexistent/dir/engine_model.py")


def build_raises():
    import tempfile
    from pathlib import Path
    f = Path(tempfile.mkdtemp()) / "broken_build.py"
    f.write_text("def build(**params):\n    return {}['no_such_key']\n")
    ls.load_model(str(f))


def unknown_bundled_model():
    ls.load_model("gte_turbofn")


def exact_spectrum_bad_fmax():
    _mod("spectrum").exact_spectrum(delayed(), f_max=-1.0)


def exact_spectrum_nonfinite_remin():
    _mod("spectrum").exact_spectrum(delayed(), re_min=-math.inf)


def simulate_nonfinite_h():
    _mod("simulate").simulate(lag(), 0.1, h=math.inf)


def simulate_negative_h():
    _mod("simulate").simulate(lag(), 0.1, h=-1e-3)


def no_steady_state():
    m = ls.Model("nc")
    x = m.state("xb", 1.0)
    m.ode(x, x ** 2 + 1)  # no real root
    ls.steady_state(m)


def no_steady_state_algebraic():
    m = ls.Model("an")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 1.0)
    m.ode(x, -x + z)
    m.alg(z ** 2 + 1, name="balance")
    ls.steady_state(m)


def steady_state_not_evaluable():
    m = ls.Model("ne")
    x = m.state("xr", -1.0)
    m.ode(x, 1 - ca.sqrt(x))  # sqrt(-1) at the start
    ls.steady_state(m)


def spectrum_not_certified():
    # λ + e^{-λ} = 0 has 4 roots (2 pairs) in this box; one Newton start finds one pair only
    m = ls.Model("sp")
    x = m.state("x")
    m.ode(x, -m.delay(x, 1.0, name="d"))
    _mod("spectrum").exact_spectrum(m, f_max=2.0, re_min=-5.0, seeds=[-0.3 + 1.3j])


def blowup():
    m = ls.Model("blow")
    x = m.state("xb", 1.0)
    v = m.state("v", 1.0)
    m.ode(x, x ** 2)  # x = 1/(1 - t): infinite at t = 1
    m.ode(v, -v)
    return _mod("simulate").simulate(m, 3.0, method="rk4", h=1e-2)


# (id, build, exception, built-in base, words of the message)
ERRORS = [
    ("unbalanced algebraic", unbalanced_alg, UnbalancedModelError, ValueError, ["zz", "algebraic"]),
    ("state without ODE", state_without_ode, UnbalancedModelError, ValueError, ["xq", "ODE"]),
    ("two ODEs", two_odes, ModelError, ValueError, ["xx", "two ODEs"]),
    ("singular algebraic block", singular_block, StructuralSingularityError, ValueError, ["z2", "g2"]),
    ("undeclared symbol", undeclared_symbol, UndeclaredSymbolError, ValueError, ["qq", "did not declare"]),
    ("foreign symbol", foreign_symbol, UndeclaredSymbolError, ValueError, ["qforeign", "mine"]),
    ("negative delay", delay_negative, DelayError, ValueError, ["dneg", "positive"]),
    ("NaN delay", delay_nan, DelayError, ValueError, ["dnan", "nan"]),
    ("delay depends on a state", delay_of_state_tau, DelayError, ValueError, ["dstate", "xs"]),
    ("parameter makes a delay negative", delay_parameter_goes_negative, DelayError, ValueError, ["dT", "-0.2"]),
    ("infinite parameter", nonfinite_parameter, ModelError, ValueError, ["kk", "inf"]),
    ("NaN start value", nonfinite_start, ModelError, ValueError, ["xstart", "nan"]),
    ("parameter not a number", parameter_not_a_number, ModelError, ValueError, ["'k'", "abc"]),
    ("NaN input value", nonfinite_input_value, ModelError, ValueError, ["'u'", "nan"]),
    ("input not a number", input_not_a_number, ModelError, ValueError, ["'u'", "abc"]),
    ("infinite guess", nonfinite_guess, ModelError, ValueError, ["'x'", "inf"]),
    ("unknown approximant spec", unknown_spec, SpecError, ValueError, ["pade:x3", "valid forms", "chain:k*SPEC"]),
    ("approximant degree 0", spec_degree_zero, SpecError, ValueError, ["taylor0:0", "n must be >= 1"]),
    ("Padé m > n", spec_m_above_n, SpecError, ValueError, ["pade:3,2", "m <= n"]),
    ("unknown spec in approximate", unknown_spec_in_approximate, SpecError, ValueError, ["padé:2", "valid forms"]),
    ("unknown delay in scheme", unknown_delay_in_scheme, DelayError, ValueError, ["dlyy", "dly"]),
    ("delay left out of scheme", scheme_missing_delay, DelayError, ValueError, ["dly", "'*'"]),
    ("unknown method", unknown_method, SpecError, ValueError, ["rk9", "euler", "rk4"]),
    ("unknown method, step_advice", unknown_method_in_step_advice, SpecError, ValueError, ["rk9", "euler"]),
    ("unknown method, simulate", unknown_method_in_simulate, SpecError, ValueError, ["rk9", "euler"]),
    ("unknown parameter", unknown_parameter, ModelError, ValueError, ["kay", "lag"]),
    ("unknown parameter, load_model", unknown_parameter_load_model, ModelError, ValueError, ["K_zz", "K_s"]),
    ("unknown input, steady_state", unknown_input_steady, ModelError, ValueError, ["uu", "did you mean 'u'"]),
    ("unknown input, simulate", unknown_input_simulate, ModelError, ValueError, ["uu"]),
    ("unknown guess name", unknown_guess, ModelError, ValueError, ["xx", "did you mean 'x'"]),
    ("unknown output, freqresp", unknown_output_freqresp, ModelError, ValueError, ["yy", "did you mean 'y'"]),
    ("unknown input, freqresp", unknown_input_freqresp, ModelError, ValueError, ["uu"]),
    ("unknown name in a result", unknown_result_name, ls.UnknownNameError, KeyError, ["xq"]),
    ("NaN frequency", nonfinite_freqs, SpecError, ValueError, ["freqs_hz", "finite"]),
    ("NaN f_max, modes", modes_nonfinite_fmax, SpecError, ValueError, ["f_max", "nan"]),
    ("NaN eigenvalue, modes", modes_nonfinite_eigenvalue, SpecError, ValueError, ["eigenvalue", "nan"]),
    ("linearize with delays", linearize_with_delays, DelayError, ValueError, ["dly", "approximate"]),
    ("missing model file", missing_model_file, ModelFileError, ValueError, ["engine_model.py", "not found"]),
    ("build() raises", build_raises, ModelFileError, ValueError, ["broken_build.py", "KeyError", "no_such_key"]),
    ("unknown bundled model", unknown_bundled_model, ModelFileError, ValueError, ["gte_turbofn", "gte_turbofan"]),
    ("exact_spectrum negative f_max", exact_spectrum_bad_fmax, SpecError, ValueError, ["f_max", "-1"]),
    ("exact_spectrum infinite re_min", exact_spectrum_nonfinite_remin, SpecError, ValueError, ["re_min", "inf"]),
    ("simulate infinite h", simulate_nonfinite_h, SpecError, ValueError, ["`h`", "inf"]),
    ("simulate negative h", simulate_negative_h, SpecError, ValueError, ["`h`", "-0.001"]),
    ("no steady state", no_steady_state, ConvergenceError, RuntimeError, ["nc", "residual", "ODE of xb"]),
    ("no steady state (algebraic)", no_steady_state_algebraic, ConvergenceError, RuntimeError,
     ["an", "residual", "equation balance"]),
    ("steady state not evaluable", steady_state_not_evaluable, ConvergenceError, RuntimeError, ["ODE of xr", "finite"]),
    ("spectrum not certified", spectrum_not_certified, SpectrumError, RuntimeError, ["counts 4", "2 were found"]),
    ("transient blows up", blowup, SimulationError, RuntimeError, ["blow", "t = ", "step", "'xb'", ".result"]),
]


@pytest.mark.parametrize("build, exc, base, words", [pytest.param(*row[1:], id=row[0]) for row in ERRORS])
def test_user_error(build, exc, base, words):
    with pytest.raises(exc) as info:
        build()
    err = info.value
    assert isinstance(err, base)
    assert isinstance(err, LpreError), f"{type(err).__name__} is not an LpreError"
    msg = str(err)
    for w in words:
        assert w in msg, f"{w!r} not in message: {msg}"
    assert "Traceback" not in msg and len(msg) < 2000


def test_convergence_error_gives_the_residual_as_a_number():
    with pytest.raises(ConvergenceError) as info:
        no_steady_state()
    nums = [float(v) for v in re.findall(r"(?:scaled residual|largest residual) ([0-9.]+e[+-]\d+)", str(info.value))]
    assert nums and all(v > 1e-3 for v in nums)


def test_simulation_error_holds_the_part_computed():
    """x' = x^2, x(0) = 1: x = 1/(1 - t) goes to Inf at t = 1; the partial result is right up to there."""
    with pytest.raises(SimulationError) as info:
        blowup()
    err = info.value
    res = err.result
    assert res is not None
    t = np.asarray(res.t)
    x = np.asarray(res["xb"])
    v = np.asarray(res["v"])
    assert t.size == x.size >= 2 and np.all(np.isfinite(x)) and np.all(np.isfinite(v))
    # stops near the blow-up at t = 1 (the last finite point lies before it, within a few steps)
    t_bad = float(re.search(r"t = ([0-9.eE+-]+)", str(err)).group(1))
    assert 0.9 < t[-1] < t_bad < 1.2
    # and what is kept is accurate: 1/(1 - t) and e^{-t} where the solution is smooth
    early = t < 0.5
    assert np.allclose(x[early], 1 / (1 - t[early]), rtol=1e-6)
    assert np.allclose(v[early], np.exp(-t[early]), rtol=1e-6)


def test_unstable_approximant_warns_naming_the_delay():
    m = ls.Model("w")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.2, name="feedline"))
    with pytest.warns(UnstableApproximantWarning, match="feedline") as rec:
        mo = ls.approximate(m, {"*": "taylor0:5"})
    assert any("taylor0:5" in str(w.message) for w in rec)
    assert issubclass(UnstableApproximantWarning, LpreWarning) and issubclass(LpreWarning, UserWarning)
    assert mo.states[0] == "x"
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnstableApproximantWarning)
        ls.approximate(m, "taylor0:4")  # stable: no warning


def test_fixed_step_outside_stability_region_warns():
    sim = _mod("simulate")
    m = ls.Model("stiff")
    x = m.state("x", 1.0)
    m.ode(x, -100.0 * x)
    with pytest.warns(StepSizeWarning) as rec:
        res = sim.simulate(m, 1.0, method="euler", h=0.05)  # h·λ = -5: |1 + hλ| = 4 per step
    x = np.asarray(res["x"])
    assert abs(x[-1]) > 1e6  # the numerical instability the warning announced
    msg = " ".join(str(w.message) for w in rec if issubclass(w.category, StepSizeWarning))
    assert "stiff" in msg and "-100" in msg and "0.02" in msg  # the eigenvalue and the largest stable step
    with warnings.catch_warnings():
        warnings.simplefilter("error", StepSizeWarning)
        sim.simulate(m, 0.05, method="euler", h=0.01)  # h·λ = -1: inside


def test_codegen_never_overwrites_a_foreign_file(tmp_path):
    cg = _mod("codegen")
    (tmp_path / "lag.c").write_text("/* my own file */\n")
    with pytest.raises(LpreError) as info:
        cg.codegen(lag(), tmp_path, method="rk4", h=1e-3)
    assert "lag.c" in str(info.value)
    assert (tmp_path / "lag.c").read_text() == "/* my own file */\n"
    # a second run in a clean directory works, and re-running over its own files is allowed
    out = tmp_path / "gen"
    files = cg.codegen(lag(), out, method="rk4", h=1e-3)
    again = cg.codegen(lag(), out, method="rk4", h=1e-3)
    assert set(files) == set(again) and all(p.endswith((".c", ".h")) for k, p in files.items() if k in ("c", "h"))


# -- unknown keywords ---------------------------------------------------------------------

# Callables whose **kwargs are data (parameter values), not options: an unknown name is a
# ModelError naming it, not a TypeError. Callables that forward **kwargs to another callable
# are checked with a real call below.
KWARGS_ARE_DATA = {"load_model"}
KWARGS_FORWARDED = {"inflation_check", "savefig_atomic"}


def _public_callables():
    out = []
    for name in sorted(getattr(ls, "__all__", dir(ls))):
        if name.startswith("_"):
            continue
        try:
            obj = getattr(ls, name)
        except (AttributeError, ImportError):
            continue  # a module still being written
        if inspect.isclass(obj) and issubclass(obj, (BaseException, Warning)):
            continue
        if callable(obj):
            out.append((name, obj))
    model_methods = ["parameter", "state", "algebraic", "input", "delay", "alg", "output", "limit"]
    out += [(f"Model.{n}", getattr(ls.Model, n)) for n in model_methods]
    return out


def _call_with_bogus(name, obj):
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        pytest.skip(f"{name}: no signature")
    params = list(sig.parameters.values())
    if any(p.kind == p.VAR_KEYWORD for p in params) and name not in KWARGS_ARE_DATA | KWARGS_FORWARDED:
        pytest.fail(f"{name} takes **kwargs: it must check them itself; list it in KWARGS_ARE_DATA "
                    "with a real-call test, or give it explicit keyword-only options")
    args = [None for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
            and p.default is p.empty]
    if inspect.isfunction(obj) and "." in name:  # an unbound method: self
        args[0] = ls.Model("kw")
    return obj(*args, bogus_option=1)


@pytest.mark.parametrize("name, obj", _public_callables(), ids=[n for n, _ in _public_callables()])
def test_unknown_keyword_is_a_type_error(name, obj):
    if name in KWARGS_ARE_DATA | KWARGS_FORWARDED:
        pytest.skip("checked with a real call")
    with pytest.raises(TypeError, match="bogus_option"):
        _call_with_bogus(name, obj)


def test_load_model_unknown_keyword_is_named():
    with pytest.raises(ModelError, match="bogus_option"):
        ls.load_model("gte_turbofan", bogus_option=1)


@pytest.mark.parametrize("call", [
    lambda: ls.steady_state(lag(), bogus_option=1),
    lambda: ls.linearize(lag(), bogus_option=1),
    lambda: ls.approximate(delayed(), "pade:2", bogus_option=1),
    lambda: _mod("spectrum").exact_spectrum(delayed(), bogus_option=1),
    lambda: _mod("simulate").simulate(lag(), 0.01, bogus_option=1),
    lambda: _mod("sweep").sweep(lag(), {"k": [1.0, 2.0]}, bogus_option=1),
    lambda: _mod("methods").step_advice([-1.0], bogus_option=1),
], ids=["steady_state", "linearize", "approximate", "exact_spectrum", "simulate", "sweep", "step_advice"])
def test_unknown_keyword_with_real_arguments(call):
    with pytest.raises(TypeError, match="bogus_option"):
        call()


def test_forwarded_keywords_are_rejected(tmp_path):
    plots = _mod("plots")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure()
    with pytest.raises(TypeError, match="bogus_option"):
        plots.savefig_atomic(fig, tmp_path / "fig.png", bogus_option=1)
    plt.close(fig)
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind

    def build(**params):
        return lag().with_parameters(**params)
    with pytest.raises(TypeError, match="bogus_option"):
        _mod("simulate").inflation_check(build, 0.01, inflated=["k"], bogus_option=1)


def test_unknown_names_are_lpre_errors_and_key_errors_with_a_plain_message():
    m = ls.Model("lag")
    x = m.state("x", 1.0)
    m.ode(x, -x)
    res = _mod("simulate").simulate(m, 0.01, h=1e-3)
    op = ls.steady_state(m)
    for lookup in (lambda: res["xx"], lambda: op["xx"], lambda: m.system().index("xx")):
        with pytest.raises(ls.UnknownNameError) as info:
            lookup()
        assert isinstance(info.value, KeyError) and isinstance(info.value, LpreError)
        assert str(info.value).startswith("'xx' is not") and "did you mean 'x'" in str(info.value)
