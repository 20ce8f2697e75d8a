"""FMI 2.0 export: FMPy validates every FMU and runs it; the results are lpre_sym's own transients.

References: ``ls.simulate`` with the same fixed-step method and h (co-simulation: the FMU runs the
same C, so to 1e-9 relative), CasADi's CVODES/IDAS (model exchange run by FMPy's own CVode, to 1e-5),
and hand-derived incidence for the ModelStructure dependencies.
"""

import zipfile

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.errors import DelayError, SpecError
from lpre_sym import FmuOverwriteError, fmu as write_fmu
from lpre_sym import simulate

fmpy = pytest.importorskip("fmpy")
import fmpy.validation  # noqa: E402

from tests.shared import fmpy_callbacks as _callbacks  # noqa: E402
from tests.shared import fmpy_slave as _slave  # noqa: E402
from tests.shared import ring_model  # noqa: E402

H = 1e-3


def loop_model(k=2.0, name="loop"):
    """dx/dt = -k x(t - tau) + u: an exact delay in a loop (tau = 10.5 h, not a multiple), a lower limit."""
    m = ls.Model(name)
    kk = m.parameter("k", k, unit="1/s", doc="loop gain")
    tau = m.parameter("tau", 0.0105, unit="s", doc="loop delay")
    x = m.state("x", 1.0, unit="m", doc="position")
    u = m.input("u", 0.5, unit="m/s")
    d = m.delay(x, tau, name="d1")
    m.ode(x, -kk * d + u)
    m.limit(x, lo=0.4)
    m.output("y", x + d, unit="m")
    return m


def dae_model(name="dae"):
    m = ls.Model(name)
    k = m.parameter("k", 2.0)
    x = m.state("x", 1.0)
    u = m.input("u", 0.5)
    z = m.algebraic("z", 0.0)
    d = m.delay(x, 0.0105, name="d1")
    m.ode(x, -k * d + u - 0.1 * z)
    m.alg(z ** 3 + z - x)
    m.output("y", x + d + z)
    return m


def _run(path, t_end, step, names, **kw):
    return fmpy.simulate_fmu(path, stop_time=t_end, output_interval=step, output=names, **kw)


def _assert_close(r, ref, names, rtol, stride=1):
    for n in names:
        want = np.asarray(ref[n])[::stride]
        got = np.asarray(r[n])
        assert got.shape == want.shape, n
        scale = np.max(np.abs(want))
        np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * 1e-3 * scale, err_msg=n)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmu")
    return {
        "loop": write_fmu(loop_model(), d / "loop.fmu", kind="cs", method="rk4", h=H),
        "dae": write_fmu(dae_model(), d / "dae.fmu", kind="cs", method="rk4", h=H),
        "loop_me": write_fmu(_ode_delay(), d / "odeme.fmu", kind="me", delays="pade:4"),
        "dae_me": write_fmu(dae_model("dae_me"), d / "daeme.fmu", kind="me", delays="pade:2"),
    }


def _ode_delay(k=2.0):
    m = ls.Model("odeme")
    k = m.parameter("k", k)
    x = m.state("x", 1.0)
    u = m.input("u", 0.5)
    d = m.delay(x, 0.3, name="d1")
    m.ode(x, -k * d + u)
    m.output("y", x + d)
    return m


def test_every_fmu_validates(fmus):
    for p in fmus.values():
        assert fmpy.validation.validate_fmu(p) == []
        md = fmpy.read_model_description(p)
        assert md.generationTool.startswith("lpre_sym")
        with zipfile.ZipFile(p) as z:
            names = z.namelist()
        assert any(n.startswith("binaries/linux64/") for n in names)
        assert "sources/fmi2Functions.h" in names


def test_cs_delay_loop_equals_simulate(fmus):
    m = loop_model()
    r = _run(fmus["loop"], 1.0, 5 * H, ["x", "y"])
    ref = simulate(m, 1.0, method="rk4", h=H)
    _assert_close(r, ref, ["x", "y"], 1e-9, stride=5)
    assert ref["x"].min() == pytest.approx(0.4)  # the limit is active: the FMU applies it too
    md = fmpy.read_model_description(fmus["loop"])
    v = {s.name: s for s in md.modelVariables}
    assert v["x"].unit == "m" and v["k"].description == "loop gain" and v["k"].causality == "parameter"
    assert v["u"].causality == "input" and v["y"].causality == "output" and float(v["u"].start) == 0.5


def test_cs_input_start_value(fmus):
    m = loop_model()
    r = _run(fmus["loop"], 0.3, H, ["x", "y"], start_values={"u": 0.8, "x": 0.9})
    ref = simulate(m, 0.3, method="rk4", h=H, inputs={"u": 0.8}, start={"x": 0.9})
    _assert_close(r, ref, ["x", "y"], 1e-9)


def test_cs_dae_equals_simulate(fmus):
    r = _run(fmus["dae"], 0.5, 2 * H, ["x", "z", "y"])
    ref = simulate(dae_model(), 0.5, method="rk4", h=H)
    _assert_close(r, ref, ["x", "z", "y"], 1e-9, stride=2)


def test_cs_lpre_engine_five_delays(tmp_path):
    m = ls.load_model("lpre_engine")
    assert len(m.delays) == 5
    h = 1e-4
    p = write_fmu(m, tmp_path / "eng.fmu", kind="cs", method="rk4", h=h)
    assert fmpy.validation.validate_fmu(p) == []
    P1 = m.info("P1")["value"]
    names = m.outputs + m.states[:4]
    r = _run(p, 0.05, 10 * h, names, start_values={"P1": 1.05 * P1})
    ref = simulate(m, 0.05, method="rk4", h=h, inputs={"P1": 1.05 * P1})
    _assert_close(r, ref, names, 1e-9, stride=10)
    assert np.ptp(ref["p_c"]) > 1e-3 * abs(ref["p_c"][0])  # a real transient, not a steady state
    md = fmpy.read_model_description(p)
    fixed = [s.name for s in md.modelVariables if s.description and "exact delay" in s.description]
    assert len(fixed) >= 1


def test_me_cvode_equals_cvodes(fmus):
    r = _run(fmus["loop_me"], 3.0, 1e-2, ["x", "y"], relative_tolerance=1e-9)
    ref = simulate(_ode_delay(), 3.0, method="cvodes", h=1e-2, delays="pade:4", rtol=1e-10, atol=1e-12)
    _assert_close(r, ref, ["x", "y"], 1e-5)
    # a parameter set before initialisation is used by the derivatives
    r = _run(fmus["loop_me"], 3.0, 1e-2, ["x", "y"], relative_tolerance=1e-9, start_values={"k": 3.0})
    ref3 = simulate(_ode_delay(k=3.0), 3.0, method="cvodes", h=1e-2, delays="pade:4", rtol=1e-10, atol=1e-12)
    _assert_close(r, ref3, ["x", "y"], 1e-5)
    assert np.max(np.abs(ref3["x"] - ref["x"])) > 1e-2


def test_me_dae_equals_idas(fmus):
    r = _run(fmus["dae_me"], 1.0, 1e-2, ["x", "z", "y"], relative_tolerance=1e-9)
    ref = simulate(dae_model(), 1.0, method="idas", h=1e-2, delays="pade:2", rtol=1e-10, atol=1e-12)
    _assert_close(r, ref, ["x", "z", "y"], 1e-5)


def test_me_model_structure_from_sparsity(tmp_path):
    m = ls.Model("chain")
    x1 = m.state("x1", 1.0)
    x2 = m.state("x2", 0.0)
    u = m.input("u", 1.0)
    c = m.parameter("c", 3.0)
    z = m.algebraic("z", 0.0)
    m.ode(x1, -x1 + u)
    m.ode(x2, x1 - c * x2)
    m.alg(z ** 3 + z - x2)
    m.output("y", z)
    m.output("w", u)
    p = write_fmu(m, tmp_path / "chain.fmu", kind="me")
    assert fmpy.validation.validate_fmu(p) == []
    md = fmpy.read_model_description(p)
    names = lambda deps: sorted(v.name for v in deps)  # noqa: E731
    outs = {u_.variable.name: names(u_.dependencies) for u_ in md.outputs}
    ders = {u_.variable.name: names(u_.dependencies) for u_ in md.derivatives}
    init = {u_.variable.name: names(u_.dependencies) for u_ in md.initialUnknowns}
    assert outs == {"y": ["x2"], "w": ["u"]}
    assert ders == {"der(x1)": ["u", "x1"], "der(x2)": ["x1", "x2"]}
    assert init["der(x2)"] == ["c", "x1", "x2"] and init["y"] == ["x2"]


def _step_with_inputs(path, tmp_path, label, uk, names):
    """Steps of h with input u = uk[k] set before step k: the values of `names` after each step."""
    a, vr = _slave(path, tmp_path, label)
    a.setupExperiment(startTime=0.0)
    a.setReal([vr["u"]], [uk[0]])
    a.enterInitializationMode()
    a.exitInitializationMode()
    got = []
    for k in range(len(uk)):
        a.setReal([vr["u"]], [uk[k]])
        a.doStep(k * H, H)
        got.append(a.getReal([vr[n] for n in names]))
    a.terminate()
    a.freeInstance()
    return got


def test_two_instances_alternately(fmus, tmp_path):
    n = 300
    a, vr = _slave(fmus["loop"], tmp_path, "a")
    b, _ = _slave(fmus["loop"], tmp_path, "b")
    for s, k in ((a, 2.0), (b, 3.0)):
        s.setupExperiment(startTime=0.0)
        s.setReal([vr["k"]], [k])
        s.enterInitializationMode()
        s.exitInitializationMode()
    xa, xb = [], []
    for i in range(n):
        a.doStep(i * H, H)
        b.doStep(i * H, H)
        xa.append(a.getReal([vr["x"]])[0])
        xb.append(b.getReal([vr["x"]])[0])
    ra = simulate(loop_model(k=2.0), n * H, method="rk4", h=H)["x"][1:]
    rb = simulate(loop_model(k=3.0), n * H, method="rk4", h=H)["x"][1:]
    np.testing.assert_allclose(xa, ra, rtol=1e-9)
    np.testing.assert_allclose(xb, rb, rtol=1e-9)
    assert np.max(np.abs(ra - rb)) > 1e-2
    # FMU state: a copy of the instance, ring buffers included; reset: back to the start
    st = a.getFMUstate()
    a.doStep(n * H, 50 * H)
    x1 = a.getReal([vr["x"]])[0]
    a.setFMUstate(st)
    a.doStep(n * H, 50 * H)
    assert a.getReal([vr["x"]])[0] == x1
    blob = a.serializeFMUstate(st)
    st2 = a.deSerializeFMUstate(blob)
    a.setFMUstate(st2)
    a.doStep(n * H, 50 * H)
    assert a.getReal([vr["x"]])[0] == x1
    a.freeFMUstate(st)
    a.freeFMUstate(st2)
    a.reset()
    a.setupExperiment(startTime=0.0)
    a.enterInitializationMode()
    a.exitInitializationMode()
    a.doStep(0.0, 10 * H)
    ref = simulate(loop_model(), 10 * H, method="rk4", h=H)["x"][-1]  # default k again
    assert a.getReal([vr["x"]])[0] == pytest.approx(ref, rel=1e-12)
    for s in (a, b):
        s.terminate()
        s.freeInstance()


def test_bad_steps_and_parameters_are_refused(fmus, tmp_path):
    log = []
    s, vr = _slave(fmus["loop"], tmp_path, "c", log)
    s.setupExperiment(startTime=0.0)
    with pytest.raises(Exception, match="fmi2SetReal"):
        s.setReal([vr["tau"]], [0.02])  # sets the exact delay: its ring buffer was sized at export
    assert "history was sized at export" in log[-1][1] and "tau" in log[-1][1] and "--tau-max" in log[-1][1]
    s.setReal([vr["tau"]], [0.0105])  # its own value is accepted
    s.enterInitializationMode()
    s.exitInitializationMode()
    with pytest.raises(Exception, match="fmi2DoStep"):
        s.doStep(0.0, 1.5 * H)
    assert "not a multiple" in log[-1][1]
    with pytest.raises(Exception, match="fmi2SetReal"):
        s.setReal([vr["k"]], [5.0])  # parameters only before initialisation
    s.setReal([vr["u"]], [0.7])  # inputs between steps
    s.doStep(0.0, 2 * H)
    assert np.isfinite(s.getReal([vr["x"]])[0])
    s.terminate()
    s.freeInstance()


def test_bad_arguments_raise_our_errors(tmp_path):
    with pytest.raises(SpecError, match="kind"):
        write_fmu(loop_model(), tmp_path / "a.fmu", kind="xx")
    with pytest.raises(DelayError, match="delays=SPEC"):
        write_fmu(loop_model(), tmp_path / "a.fmu", kind="me")
    with pytest.raises(TypeError):
        write_fmu(loop_model(), tmp_path / "a.fmu", kidn="cs")
    with pytest.raises(SpecError, match="h"):
        write_fmu(loop_model(), tmp_path / "a.fmu", h=-1.0)
    assert not (tmp_path / "a.fmu").exists()


def test_never_replaces_a_foreign_file(tmp_path, capsys):
    from lpre_sym.cli import main
    mf = tmp_path / "lag.py"
    mf.write_text("import lpre_sym as ls\n\n\ndef build(tau=0.5):\n    m = ls.Model('lag')\n"
                  "    x = m.state('x', 0.0)\n    u = m.input('u', 1.0)\n    m.ode(x, (u - x) / tau)\n"
                  "    m.output('y', x)\n    return m\n")
    out = tmp_path / "lag.fmu"
    out.write_text("my notes\n")
    assert main(["fmu", str(mf), "--out", str(out)]) == 6   # file error (lpre-sym --help: exit codes)
    assert "refusing to overwrite" in capsys.readouterr().err
    assert out.read_text() == "my notes\n"
    with pytest.raises(FmuOverwriteError):
        write_fmu(ls.load_model(str(mf)), out)
    assert main(["fmu", str(mf), "--out", str(out), "--force", "--param", "tau=0.25", "--h", "0.01"]) == 0
    assert fmpy.validation.validate_fmu(str(out)) == []
    # our own FMU is replaced without --force
    assert main(["fmu", str(mf), "--out", str(out), "--kind", "me"]) == 0
    assert fmpy.read_model_description(str(out)).modelExchange is not None
    r = _run(str(out), 1.0, 0.01, ["y"], relative_tolerance=1e-10)
    np.testing.assert_allclose(r["y"], 1 - np.exp(-r["time"] / 0.5), rtol=1e-6, atol=1e-9)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporaries left


def test_inputs_set_between_steps_are_held_over_each_step(fmus, tmp_path):
    m = loop_model()
    st = ls.build_stepper(m, "rk4", H)  # the reference: lpre_sym's step graph with a zero-order-hold input
    s = m.system()
    n = 200
    uk = 0.5 + 0.3 * np.sin(np.arange(n) / 7.0)
    x, hist = s.x0, st.initial_history(s.x0, s.z0, [uk[0]], s.p0)
    want = []
    for k in range(n):
        x, hist, _, _, y = st.step(x, hist, uk[k], s.p0, k * H)
        want.append((float(x[0]), float(y[0])))
    reg = write_fmu(m, tmp_path / "loop_register.fmu", kind="cs", method="rk4", h=H, delay_history="register")
    got = _step_with_inputs(reg, tmp_path, "d", uk, ["x", "y"])
    np.testing.assert_allclose(got, want, rtol=1e-9)


# ---------------------------------------------------------------------------
# linear multistep methods in co-simulation FMUs (paper 2: the starter at every start and stop)
# ---------------------------------------------------------------------------

LMM = ("ab3", "bdf2", "trapezoid")


def stop_model(name="stop", k=2.0):
    """A DAE with a lower stop on x that the transient reaches (u = 0.1) and leaves again (u = 1)."""
    m = ls.Model(name)
    k = m.parameter("k", k)
    x = m.state("x", 1.0, unit="m")
    v = m.state("v", 0.0, unit="m/s")
    u = m.input("u", 0.1, unit="m")
    z = m.algebraic("z", 0.0)
    m.ode(x, v - 0.1 * z)
    m.ode(v, -k * (x - u) - 0.5 * v)
    m.alg(z ** 3 + z - x)
    m.limit(x, lo=0.4)
    m.output("y", x + z)
    return m


@pytest.fixture(scope="module")
def lmm_fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmu_lmm")
    out = {M: write_fmu(stop_model(), d / f"{M}.fmu", kind="cs", method=M, h=H, name=f"stop_{M}")
           for M in LMM}
    out["ab2_pade"] = write_fmu(loop_model(name="loop_ab2"), d / "ab2.fmu", kind="cs", method="ab2", h=H,
                                delays="pade:2")
    return out


def _lmm_slave(path, tmp_path, label, u=0.1, start=None):
    s, vr = _slave(path, tmp_path, label)
    s.setupExperiment(startTime=0.0)
    s.setReal([vr["u"]] + [vr[n] for n in (start or {})], [u] + list((start or {}).values()))
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, vr


def _steps(s, vr, t0, n, names=("x", "v", "z", "y")):
    rows = []
    for i in range(n):
        s.doStep(t0 + i * H, H)
        rows.append(s.getReal([vr[nm] for nm in names]))
    return np.array(rows)


@pytest.mark.parametrize("M", LMM)
def test_cs_multistep_validates_and_equals_simulate(lmm_fmus, M):
    p = lmm_fmus[M]
    assert fmpy.validation.validate_fmu(p) == []
    md = fmpy.read_model_description(p)
    assert f"fixed-step {M}" in md.description and float(md.defaultExperiment.stepSize) == H
    assert ("starter rk4" in md.description) == (ls.method(M).steps > 1)
    names = ["x", "v", "z", "y"]
    r = _run(p, 1.5, 5 * H, names, start_values={"u": 0.2, "k": 2.5})
    ref = simulate(stop_model(k=2.5), 1.5, method=M, h=H, inputs={"u": 0.2})
    _assert_close(r, ref, names, 1e-9, stride=5)
    assert ref["x"].min() == pytest.approx(0.4) and ref["x"][-1] == pytest.approx(0.4)  # the stop is reached
    if ls.method(M).steps > 1:  # the starter restarted there (a one-step method needs no history)
        assert "2 start(s)" in " ".join(ref.notes)
        assert ref.cost["starter_steps"] == 2 * (ls.method(M).steps - 1)


def test_cs_multistep_with_approximated_delays(lmm_fmus):
    r = _run(lmm_fmus["ab2_pade"], 1.0, 10 * H, ["x", "y"])
    ref = simulate(loop_model(), 1.0, method="ab2", h=H, delays="pade:2")
    _assert_close(r, ref, ["x", "y"], 1e-9, stride=10)
    assert ref["x"].min() == pytest.approx(0.4)


@pytest.mark.parametrize("M", ["ab3", "bdf2"])
def test_cs_multistep_inputs_between_steps_and_leaving_the_stop(lmm_fmus, tmp_path, M):
    from lpre_sym import multistep_stepper
    from lpre_sym.core.kernels import consistent_z
    m = stop_model()
    st = multistep_stepper(m, M, H)  # the reference: lpre_sym's step graph, input held over each step
    s = m.system()
    n = 2000
    uk = np.where(np.arange(n) < 1000, 0.1, 1.0) + 0.05 * np.sin(np.arange(n) / 13.0)
    z0 = consistent_z(s, s.x0, s.z0, [uk[0]], s.p0)  # as the FMU starts
    x, hist = s.x0, st.initial_history(s.x0, z0, [uk[0]], s.p0)
    want = []
    for k in range(n):
        x, hist, z, _, y = st.step(x, hist, uk[k], s.p0, k * H)
        want.append([float(x[0]), float(x[1]), float(z[0]), float(y[0])])
    want = np.array(want)
    starts = float(hist[st.hist_slices["starts"]][0])
    # the stop is reached, rests and is left: the history restarts at both switches (ab3 by the starter's
    # departure step, bdf2 after the step of its implicit formula that leaves the stop)
    assert want[:, 0].min() == pytest.approx(0.4) and want[-1, 0] > 0.41
    assert starts == 3
    got = _step_with_inputs(lmm_fmus[M], tmp_path, f"in_{M}", uk, ["x", "v", "z", "y"])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("M", ["ab3", "bdf2"])
@pytest.mark.parametrize("n1", [1, 905])  # inside the first start; just before the stop (the restart)
def test_cs_multistep_fmu_state_and_reset(lmm_fmus, tmp_path, M, n1):
    n2 = 20
    a, vr = _lmm_slave(lmm_fmus[M], tmp_path, f"a_{M}_{n1}")
    a.doStep(0.0, n1 * H)
    st = a.getFMUstate()
    blob = a.serializeFMUstate(st)
    ya = _steps(a, vr, n1 * H, n2)
    a.setFMUstate(st)
    assert np.array_equal(_steps(a, vr, n1 * H, n2), ya)
    # another instance with a history of its own (other input, other points) takes the whole saved one
    b, _ = _lmm_slave(lmm_fmus[M], tmp_path, f"b_{M}_{n1}", u=0.7)
    yb_own = _steps(b, vr, 0.0, 300)
    b.setFMUstate(b.deSerializeFMUstate(blob))
    assert np.array_equal(_steps(b, vr, n1 * H, n2), ya)
    ref = simulate(stop_model(), (n1 + n2) * H, method=M, h=H)
    want = np.column_stack([ref[nm][n1 + 1:] for nm in ("x", "v", "z", "y")])
    np.testing.assert_allclose(ya, want, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(yb_own[-1] - ya[0])) > 1e-2  # b's own history was another one
    # fmi2Reset: the starter again, as in a fresh instance
    a.reset()
    a.setupExperiment(startTime=0.0)
    a.setReal([vr["u"]], [0.1])
    a.enterInitializationMode()
    a.exitInitializationMode()
    c, _ = _lmm_slave(lmm_fmus[M], tmp_path, f"c_{M}_{n1}")
    ra, rc = _steps(a, vr, 0.0, 10), _steps(c, vr, 0.0, 10)
    assert np.array_equal(ra, rc)
    want = np.column_stack([ref[nm][1:11] for nm in ("x", "v", "z", "y")])
    np.testing.assert_allclose(ra, want, rtol=1e-9, atol=1e-12)
    a.freeFMUstate(st)
    for s in (a, b, c):
        s.terminate()
        s.freeInstance()


def test_multistep_method_choices_are_checked(tmp_path):
    from lpre_sym.errors import LpreWarning
    with pytest.raises(DelayError, match="delays=SPEC.*exact as ring buffers"):  # approximate, or Runge-Kutta
        write_fmu(loop_model(), tmp_path / "a.fmu", kind="cs", method="ab3")
    with pytest.raises(SpecError, match="valid names"):
        write_fmu(stop_model(), tmp_path / "a.fmu", kind="me", method="bdf3")
    assert not (tmp_path / "a.fmu").exists()
    # model exchange: the importer integrates; a method given is not used, says so and is not claimed
    with pytest.warns(LpreWarning, match="not used by a model-exchange FMU"):
        p = write_fmu(dae_model("dae_me2"), tmp_path / "me.fmu", kind="me", method="bdf2", delays="pade:2")
    with zipfile.ZipFile(p) as z:
        assert "bdf2" not in z.read("modelDescription.xml").decode()
        assert "bdf2" not in z.read("sources/lpre_fmu_config.h").decode()
    assert fmpy.validation.validate_fmu(p) == []


def test_cli_fmu_with_a_multistep_method(tmp_path, capsys):
    from lpre_sym.cli import main
    mf = tmp_path / "lag.py"
    mf.write_text("import lpre_sym as ls\n\n\ndef build(tau=0.5):\n    m = ls.Model('lag')\n"
                  "    x = m.state('x', 0.0)\n    u = m.input('u', 1.0)\n    m.ode(x, (u - x) / tau)\n"
                  "    m.output('y', x)\n    return m\n")
    out = tmp_path / "lag.fmu"
    assert main(["fmu", str(mf), "--out", str(out), "--method", "bdf2", "--h", "0.01"]) == 0
    assert "bdf2" in fmpy.read_model_description(str(out)).description
    r = _run(str(out), 1.0, 0.05, ["y"])
    ref = simulate(ls.load_model(str(mf)), 1.0, method="bdf2", h=0.01)
    _assert_close(r, ref, ["y"], 1e-9, stride=5)
    capsys.readouterr()
    assert main(["fmu", str(mf), "--out", str(out), "--kind", "me", "--method", "bdf2"]) == 0
    assert "--method bdf2 is not used by a model-exchange FMU" in capsys.readouterr().err


# ---------------------------------------------------------------------------
# model exchange: the numeric Newton (CasADi's g and dg/dz, the LU in the wrapper)
# ---------------------------------------------------------------------------

def _fx_size(path, mid):
    with zipfile.ZipFile(path) as z:
        return z.getinfo(f"sources/{mid}_fx.c").file_size


def test_me_coupled_algebraic_block_equals_idas(tmp_path):
    m = ring_model(30)
    p = write_fmu(m, tmp_path / "ring30.fmu", kind="me")
    assert fmpy.validation.validate_fmu(p) == []
    names = ["x1", "x2", "z0", "z17", "z29", "y"]
    r = _run(p, 2.0, 1e-2, names, relative_tolerance=1e-9, start_values={"u": 1.5, "c": 0.3})
    ref = simulate(ring_model(30, c=0.3), 2.0, method="idas", h=1e-2, inputs={"u": 1.5}, rtol=1e-10, atol=1e-12)
    _assert_close(r, ref, names, 1e-5)
    assert np.ptp(ref["z17"]) > 0.1 and np.ptp(ref["x2"]) > 0.1  # a real transient of the whole block
    # the generated C grows with the Jacobian's nonzeros, not as the symbolic solve's O(nz^3)
    # (the CasADi ca.solve Newton it replaces: 33580 -> 201928 bytes for nz = 10 -> 30)
    p10 = write_fmu(ring_model(10), tmp_path / "ring10.fmu", kind="me")
    assert _fx_size(p, "ring30") < 3.5 * _fx_size(p10, "ring10")


def _model(path, tmp_path, label, log=None):
    from fmpy.fmi2 import FMU2Model
    md = fmpy.read_model_description(path)
    unz = fmpy.extract(path, unzipdir=str(tmp_path / label))
    s = FMU2Model(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.modelExchange.modelIdentifier,
                  instanceName=label)
    s.instantiate(callbacks=_callbacks(log if log is not None else []))
    return s, {v.name: v.valueReference for v in md.modelVariables}, md


def test_me_newton_failure_names_the_equation(tmp_path):
    m = ls.Model("nosol")
    x = m.state("x", 1.0)
    u = m.input("u", -1.0)
    z = m.algebraic("z", 0.5)
    w = m.algebraic("w", 0.0)
    m.ode(x, u * x - z)
    m.alg(w - x, name="copy")
    m.alg(z ** 2 - w, name="root")   # z = sqrt(x): no real root once x < 0
    p = write_fmu(m, tmp_path / "nosol.fmu", kind="me")
    log = []
    s, vr, _ = _model(p, tmp_path, "nosol", log)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    assert s.getReal([vr["z"]])[0] == pytest.approx(1.0, rel=1e-12)
    s.enterContinuousTimeMode()
    import ctypes
    s.setContinuousStates((ctypes.c_double * 1)(-0.25), 1)
    from fmpy.fmi1 import FMICallException
    with pytest.raises(FMICallException, match="fmi2GetDerivatives") as exc:
        s.getDerivatives((ctypes.c_double * 1)(), 1)
    assert exc.value.status == 2             # fmi2Discard: the importer may retry with a smaller step
    status, msg = log[-1]
    assert status == 2 and "did not converge" in msg and "|root|" in msg and "equation 2 of 2" in msg, msg
    with pytest.raises(FMICallException) as exc:                     # the outputs at that point: the same
        s.getReal([vr["z"]])
    assert exc.value.status == 2
    # the instance is still usable: a point with a root is solved again
    s.setContinuousStates((ctypes.c_double * 1)(4.0), 1)
    assert s.getReal([vr["z"]])[0] == pytest.approx(2.0, rel=1e-12)
    der = (ctypes.c_double * 1)()
    s.getDerivatives(der, 1)
    assert der[0] == pytest.approx(-4.0 - 2.0, rel=1e-12)
    s.terminate()
    s.freeInstance()


# ---------------------------------------------------------------------------
# model exchange: fmi2GetDirectionalDerivative
# ---------------------------------------------------------------------------

def _casadi_jacobian(s, x, z, u, p):
    """d(der(x), y, z)/d(x, u, p) of a System at a consistent point, from CasADi's symbolic Jacobians of
    f, g, y with z eliminated by the implicit function theorem (numpy's solve): independent of the C."""
    import casadi as ca
    k = ca.vertcat(s.x, s.u, s.p)
    args = [s.x, s.z, s.u, s.p]
    F = ca.Function("ref_jacobians", args, [ca.jacobian(e, v) for e in (s.f, s.y, s.g) for v in (k, s.z)])
    shapes = [(int(e.numel()), int(v.numel())) for e in (s.f, s.y, s.g) for v in (k, s.z)]
    fk, fz, yk, yz, gk, gz = (np.asarray(a, float).reshape(sh) for a, sh in zip(F(x, z, u, p), shapes))
    dz = -np.linalg.solve(gz, gk) if s.nz else np.zeros((0, k.numel()))
    return np.vstack([fk + fz @ dz, yk + yz @ dz, dz])


def _dd_setup(path, tmp_path, label):
    s, vr, md = _model(path, tmp_path, label)
    assert md.modelExchange.providesDirectionalDerivative
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    return s, vr


@pytest.mark.parametrize("which", ["ode", "dae", "ring"])
def test_me_directional_derivatives(fmus, tmp_path, which):
    import ctypes
    if which == "ode":
        m, p, delays = _ode_delay(), fmus["loop_me"], "pade:4"
    elif which == "dae":
        m, p, delays = dae_model(), fmus["dae_me"], "pade:2"
    else:
        m, delays = ring_model(8), None
        p = write_fmu(m, tmp_path / "ring8.fmu", kind="me")
    fm, vr = _dd_setup(p, tmp_path, which)
    s = (ls.approximate(m, delays) if delays else m).system()
    J0 = _casadi_jacobian(s, *(fm.getReal([vr[n] for n in ns]) for ns in (s.x_names, s.z_names, s.u_names,
                                                                           s.p_names)))
    unknowns = [vr[f"der({n})"] for n in s.x_names] + [vr[n] for n in s.y_names + s.z_names]
    knowns = [vr[n] for n in s.x_names + s.u_names + s.p_names]
    scale = np.maximum(1.0, np.abs(J0))

    def fmu_jac():
        return np.column_stack([fm.getDirectionalDerivative(unknowns, [kv], [1.0]) for kv in knowns])

    def fd_jac(set_value):
        cols = []
        for kv in knowns:
            v0 = fm.getReal([kv])[0]
            d = 1e-6 * (1 + abs(v0))
            set_value(kv, v0 + d)
            hi = np.array(fm.getReal(unknowns))
            set_value(kv, v0 - d)
            lo = np.array(fm.getReal(unknowns))
            set_value(kv, v0)
            cols.append((hi - lo) / (2 * d))
        return np.column_stack(cols)

    # initialization mode: every known is set by fmi2SetReal
    J = fmu_jac()
    np.testing.assert_allclose(J, J0, rtol=1e-10, atol=1e-12 * scale.max())
    np.testing.assert_allclose(J, fd_jac(lambda kv, v: fm.setReal([kv], [v])), rtol=1e-6, atol=1e-7 * scale.max())
    assert np.count_nonzero(np.abs(J) > 1e-8) > len(knowns)
    if s.nz:
        assert np.max(np.abs(J[s.nx + s.ny:, :s.nx])) > 1e-2  # the algebraic block does depend on the states
    # one seed over all knowns at once: the Jacobian times it (a linear map)
    seed = np.linspace(-1.0, 2.0, len(knowns))
    np.testing.assert_allclose(fm.getDirectionalDerivative(unknowns, knowns, list(seed)), J @ seed,
                               rtol=1e-12, atol=1e-13 * np.abs(J).sum())
    # continuous-time mode at another point: states by fmi2SetContinuousStates, inputs by fmi2SetReal
    fm.exitInitializationMode()
    fm.enterContinuousTimeMode()
    x = np.array(fm.getReal([vr[n] for n in s.x_names])) * 0.9 + 0.05
    arr = (ctypes.c_double * s.nx)(*x)
    fm.setContinuousStates(arr, s.nx)
    fm.setReal([vr[n] for n in s.u_names], [0.8] * s.nu)

    def set_cont(kv, v):
        if kv < s.nx:  # states come first in value-reference order
            arr[kv] = v
            fm.setContinuousStates(arr, s.nx)
        else:
            fm.setReal([kv], [v])

    knowns = knowns[:s.nx + s.nu]   # parameters are fixed after initialisation
    J = fmu_jac()
    zc = fm.getReal([vr[n] for n in s.z_names])
    J1 = _casadi_jacobian(s, x, zc, np.full(s.nu, 0.8), s.p0)
    np.testing.assert_allclose(J, J1[:, :s.nx + s.nu], rtol=1e-10, atol=1e-12 * scale.max())
    np.testing.assert_allclose(J, fd_jac(set_cont), rtol=1e-6, atol=1e-7 * scale.max())
    fm.terminate()
    fm.freeInstance()


def test_directional_derivative_bad_calls(fmus, tmp_path):
    log = []
    fm, vr, _ = _model(fmus["dae_me"], tmp_path, "dd_bad", log)
    with pytest.raises(Exception, match="fmi2GetDirectionalDerivative"):
        fm.getDirectionalDerivative([vr["der(x)"]], [vr["x"]], [1.0])  # before initialization mode
    assert "initialization" in log[-1][1]
    fm.setupExperiment(startTime=0.0)
    fm.enterInitializationMode()
    with pytest.raises(Exception, match="fmi2GetDirectionalDerivative"):
        fm.getDirectionalDerivative([vr["der(x)"]], [vr["y"]], [1.0])  # an output is not a known
    assert "the known y is not a state, input or parameter" in log[-1][1]
    with pytest.raises(Exception, match="fmi2GetDirectionalDerivative"):
        fm.getDirectionalDerivative([10 ** 6], [vr["x"]], [1.0])
    assert "no variable has value reference 1000000" in log[-1][1]
    fm.terminate()
    fm.freeInstance()
    # co-simulation: not provided, and says so
    md = fmpy.read_model_description(fmus["dae"])
    assert not md.coSimulation.providesDirectionalDerivative
    log = []
    cs, vr = _slave(fmus["dae"], tmp_path, "dd_cs", log)
    cs.setupExperiment(startTime=0.0)
    cs.enterInitializationMode()
    with pytest.raises(Exception, match="fmi2GetDirectionalDerivative"):
        cs.getDirectionalDerivative([vr["y"]], [vr["u"]], [1.0])
    assert "not provided by a co-simulation FMU" in log[-1][1]
    cs.terminate()
    cs.freeInstance()


def test_me_dae_whose_jacobian_needs_pivoting_equals_idas(tmp_path):
    """dg/dz has zeros on its diagonal (each equation is solved for the other variable): the LU pivots."""
    m = ls.Model("swap")
    x = m.state("x", 0.5)
    u = m.input("u", 1.0)
    a = m.algebraic("a", 0.0)
    b = m.algebraic("b", 0.0)
    c = m.algebraic("c", 0.0)
    m.alg(b - x, name="gives_b")
    m.alg(c ** 3 + c - a - b, name="gives_c")
    m.alg(a + 0.5 * b ** 2 - u, name="gives_a")
    m.ode(x, u - x - 0.3 * c)
    m.output("y", a + c)
    import casadi as ca
    s = m.system()
    S = ca.jacobian(s.g, s.z).sparsity()
    assert not S.has_nz(0, 0) and not S.has_nz(2, 2)  # LU without row exchanges would divide by zero
    p = write_fmu(m, tmp_path / "swap.fmu", kind="me")
    names = ["x", "a", "b", "c", "y"]
    r = _run(p, 2.0, 1e-2, names, relative_tolerance=1e-9)
    ref = simulate(m, 2.0, method="idas", h=1e-2, rtol=1e-10, atol=1e-12)
    _assert_close(r, ref, names, 1e-5)


def test_wrapper_and_model_c_compile_warning_free(fmus, tmp_path):
    # every C file of the FMU (the wrapper, CasADi's functions NAME_fx.c and, for co-simulation, codegen's
    # model code) under the strictest flags, with gcc and with clang
    import shutil
    import subprocess
    import zipfile

    compilers = [c for c in (shutil.which("gcc"), shutil.which("clang")) if c]
    if not compilers:
        pytest.skip("neither gcc nor clang installed")
    for key, path in fmus.items():
        d = tmp_path / key
        zipfile.ZipFile(path).extractall(d)
        src = d / "sources"
        files = sorted(src.glob("*.c"))
        assert any(f.name.endswith("_fx.c") for f in files) and len(files) >= 2, key
        for cc in compilers:
            for f in files:
                r = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-c", str(f),
                                    "-I", str(src), "-o", str(d / (f.stem + ".o"))], capture_output=True, text=True)
                assert r.returncode == 0 and r.stderr == "", (key, cc, f.name, r.stderr[:2000])


def test_me_singular_algebraic_jacobian(tmp_path):
    # z^2 = x: dg/dz = 2z is singular at z = 0. At x = 0 the start z = 0 solves g exactly and is kept;
    # with x = 1 from z = 0 the first Newton step is not finite, and the message says why
    m = ls.Model("sing")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, u - x)
    m.alg(z ** 2 - x, name="square")
    p = write_fmu(m, tmp_path / "sing.fmu", kind="me")
    log = []
    s, vr, _ = _model(p, tmp_path, "sing", log)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    assert s.getReal([vr["z"]])[0] == 0.0
    s.enterContinuousTimeMode()
    import ctypes
    from fmpy.fmi1 import FMICallException
    s.setContinuousStates((ctypes.c_double * 1)(1.0), 1)
    with pytest.raises(FMICallException) as exc:
        s.getReal([vr["z"]])
    assert exc.value.status == 2
    assert "singular Jacobian dg/dz" in log[-1][1] and "|square|" in log[-1][1], log[-1]
    s.terminate()
    s.freeInstance()
