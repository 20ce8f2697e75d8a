"""The DSL: declarations, components, validation errors, model files."""

import math
import textwrap

import casadi as ca
import pytest

import lpre_sym as ls
from lpre_sym.errors import (DelayError, ModelError, ModelFileError, StructuralSingularityError,
                             UnbalancedModelError, UndeclaredSymbolError)


def small():
    m = ls.Model("small")
    k = m.parameter("k", 2.0, unit="1/s")
    x = m.state("x", start=1.0)
    z = m.algebraic("z", start=0.5)
    u = m.input("u", 0.25)
    xd = m.delay(x + z, 0.1 * k, name="d1")
    m.ode(x, -k * x + xd)
    m.alg(z - 0.5 * x - u, name="zdef")
    m.output("y", x + z)
    return m


def test_declarations_and_views():
    m = small()
    assert m.states == ["x"] and m.algebraics == ["z"] and m.inputs == ["u"] and m.outputs == ["y"]
    assert m.parameters == {"k": 2.0}
    (d,) = m.delays
    assert d.name == "d1" and d.tau == pytest.approx(0.2)
    s = m.system()
    assert s.nx == 1 and s.nz == 1 and s.nd == 1 and s.tau0[0] == pytest.approx(0.2)
    assert m.info("k")["unit"] == "1/s"
    # a parameter change reaches the delay
    assert m.with_parameters(k=3.0).delays[0].tau == pytest.approx(0.3)
    assert m.parameters == {"k": 2.0}  # the original is untouched


def test_components_namespace():
    m = ls.Model("eng")

    def chamber(c, V, inflow):
        p = c.state("p", start=1.0)
        c.ode(p, (inflow - p) / V)
        return p

    p_gg = chamber(m.component("gg"), 0.1, 1.0)
    p_cc = chamber(m.component("cc"), 0.2, p_gg)
    sub = m.component("ox").component("line")
    sub.parameter("L", 3.0)
    assert m.states == ["gg.p", "cc.p"]
    assert "ox.line.L" in m.parameters
    assert ca.is_equal(m["gg.p"], p_gg)
    assert ca.is_equal(m.component("cc")["p"], p_cc)
    m.check()


@pytest.mark.parametrize("case, exc, words", [
    ("no_ode", UnbalancedModelError, ["'x'", "no ODE"]),
    ("two_odes", ModelError, ["'x'", "two ODEs"]),
    ("alg_count", UnbalancedModelError, ["algebraic equations", "you have 1", "you have 2"]),
    ("undeclared", UndeclaredSymbolError, ["'w'", "did not declare"]),
    ("duplicate", ModelError, ["duplicate name", "'x'"]),
    ("negative_delay", DelayError, ["'dneg'", "positive"]),
    ("nan_delay", DelayError, ["'dnan'", "nan"]),
    ("state_delay", DelayError, ["'dx'", "state 'x'"]),
    ("nan_start", ModelError, ["'x'", "finite"]),
    ("inf_param", ModelError, ["'k'", "finite"]),
    ("singular", StructuralSingularityError, ["structurally singular", "'b'"]),
    ("foreign_model", UndeclaredSymbolError, ["'x'", "did not declare"]),
    ("bad_name", ModelError, ["not a valid name"]),
])
def test_validation_errors(case, exc, words):
    def run():
        m = ls.Model("bad")
        if case == "nan_start":
            m.state("x", start=math.nan)
        if case == "inf_param":
            m.parameter("k", math.inf)
        x = m.state("x", start=1.0)
        if case == "no_ode":
            m.check()
        if case == "two_odes":
            m.ode(x, -x)
            m.ode(x, -2 * x)
        if case == "alg_count":
            m.ode(x, -x)
            m.algebraic("a")
            m.algebraic("b")
            m.alg(m["a"] - x, name="e1")
            m.check()
        if case == "undeclared":
            m.ode(x, -x + ca.SX.sym("w"))
        if case == "duplicate":
            m.state("x")
        if case == "negative_delay":
            m.delay(x, -0.1, name="dneg")
        if case == "nan_delay":
            m.delay(x, float("nan"), name="dnan")
        if case == "state_delay":
            m.delay(x, 0.1 * x, name="dx")
        if case == "singular":
            m.ode(x, -x)
            a = m.algebraic("a")
            m.algebraic("b")
            m.alg(a - x, name="e1")
            m.alg(a + 1, name="e2")
            m.check()
        if case == "foreign_model":
            other = ls.Model("other")
            y = other.state("x")
            m.ode(x, -y)
        if case == "bad_name":
            m.state("1x")

    with pytest.raises(exc) as info:
        run()
    msg = str(info.value)
    for w in words:
        assert w in msg, msg
    assert isinstance(info.value, ls.LpreError) and isinstance(info.value, ValueError)


def test_unknown_parameter_override_is_named():
    m = small()
    with pytest.raises(ModelError, match="'kk'.*did you mean 'k'"):
        m.with_parameters(kk=1.0)
    with pytest.raises(DelayError, match="'d1'"):
        m.with_parameters(k=-1.0)


def test_fingerprint_changes_with_values():
    m = small()
    assert m.system().fingerprint() == small().system().fingerprint()
    assert m.system().fingerprint() != m.with_parameters(k=2.5).system().fingerprint()


def test_load_model_file(tmp_path):
    f = tmp_path / "lag.py"
    f.write_text(textwrap.dedent("""
        import lpre_sym as ls
        def build(T=0.5, **params):
            m = ls.Model("lag")
            Tp = m.parameter("T", T)
            g = m.parameter("gain", 2.0)
            x = m.state("x", 0.0)
            u = m.input("u", 1.0)
            m.ode(x, (g * u - x) / Tp)
            return m
    """))
    m = ls.load_model(f, T=0.25, gain=3.0)
    assert m.parameters == {"T": 0.25, "gain": 3.0}
    g = tmp_path / "strict.py"
    g.write_text("import lpre_sym as ls\ndef build(T=0.5):\n    m = ls.Model('s'); x = m.state('x');"
                 " m.ode(x, -x / m.parameter('T', T)); return m\n")
    assert ls.load_model(g, T=2.0).parameters == {"T": 2.0}
    with pytest.raises(ModelError, match="'nope'"):
        ls.load_model(g, nope=1.0)


@pytest.mark.parametrize("content, words", [
    (None, ["not found"]),
    ("def build(:\n", ["syntax error", "line 1"]),
    ("x = 1\n", ["defines no build"]),
    ("def build():\n    return 3\n", ["not an lpre_sym Model"]),
    ("raise RuntimeError('boom')\n", ["failed while loading", "boom"]),
])
def test_load_model_errors(tmp_path, content, words):
    f = tmp_path / "m.py"
    if content is not None:
        f.write_text(content)
    with pytest.raises(ModelFileError) as info:
        ls.load_model(str(f))
    for w in words:
        assert w in str(info.value)


def test_unknown_bundled_model():
    with pytest.raises(ModelFileError, match="no bundled model named 'nosuch'"):
        ls.load_model("nosuch")
