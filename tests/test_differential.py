"""The differential matrix: one question, every path that answers it, one answer.

A few models (hand-written and bundled: a DAE with delays on and off the step grid and a limit, the
pressure-fed engine's neutral feed line, a non-default input from t0, ``start=op``, ``delays=SPEC``)
× every path that computes the same transient (the Python loop, ``jit``, the generated C through
ctypes, the co-simulation FMU through FMPy, the CLI) must agree: paths that run the same
discretisation (method and step) to rounding (``SAME``), and every other path — other method
families, the model-exchange FMU under FMPy's CVODE — with the tight reference of the same model to
the tolerance of its own discretisation (``TOLERANCE``). Steady states and verdicts likewise:
``steady_state``, one-point and grid ``sweep``, ``sweep(exact=True)``, ``stability`` and the CLI; a
``continuation`` branch point and a ``stability_chart`` region against the same single-point answers.
"""

import csv
import ctypes
import subprocess
import textwrap

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.cli import main

#: paths of one discretisation: the largest difference relative to the trajectory's scale
SAME = 1e-12
#: other discretisations against the tight reference (rk4 at h/10), relative to the trajectory's scale
TOLERANCE = {"rk4": 2e-6, "heun": 2e-4, "bs32": 2e-5, "dopri5-adaptive": 1e-8, "merson-adaptive": 1e-8,
             "ab3": 1e-4, "bdf2": 3e-4, "idas": 1e-8, "fmu-me": 1e-6}
H = 1e-3
T_END = 0.2

MODEL_FILE = '''
import casadi as ca
import lpre_sym as ls


def build(k=4.0):
    """A DAE loop with one delay on the step grid and one off it, and a limit."""
    m = ls.Model("dae_delays")
    k = m.parameter("k", k)
    x = m.state("x", 0.5)
    v = m.state("v", 0.0)
    z = m.algebraic("z", 0.5)
    u = m.input("u", 1.0)
    m.alg(z - (x + 0.2 * ca.tanh(v)))
    m.ode(x, k * (u - m.delay(z, 0.02, name="d_grid")) - x)
    m.ode(v, 30.0 * (m.delay(x, 0.0137, name="d_off") - v))
    m.limit(x, -10.0, 1.6)
    m.output("y", x + v)
    return m
'''


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("diff") / "dae_delays.py"
    path.write_text(textwrap.dedent(MODEL_FILE))
    return path


def _cases(model_file):
    """(label, model, simulate's keywords, the CLI's arguments or None, step, end time)."""
    m = ls.load_model(str(model_file))
    pf = ls.load_model("pressure_fed")
    u_pf = {"P_o": 1.1 * float(pf.system().u0[0])}
    op = ls.steady_state(m)
    return [
        ("dae-exact", m, dict(inputs={"u": 1.3}), ["--input", "u=1.3"], H, T_END),
        ("pressure_fed-exact", pf, dict(inputs=u_pf), ["--input", f"P_o={u_pf['P_o']!r}"], 1e-4, 0.02),
        ("dae-pade-at-op", m, dict(start=op, inputs={"u": 1.3}, delays="pade:4"), None, H, T_END),
    ]


def _scale(ref, names):
    return max(float(np.max(np.abs(ref[n]))) for n in names) + 1e-300


def _diff(a, b, names):
    return max(float(np.max(np.abs(np.asarray(a[n]) - np.asarray(b[n])))) for n in names)


def _c_states(tmp_path, model, h, n, inputs, delays, label):
    """NAME_simulate of the generated C through ctypes: the states after each of n steps."""
    d = tmp_path / label
    files = ls.codegen(model, d, method="rk4", h=h, delays=delays)
    lib_path = d / "libmodel.so"
    subprocess.check_call(["cc", "-std=c99", "-O2", "-shared", "-fPIC", "-o", str(lib_path), files["c"], "-lm"])
    lib = ctypes.CDLL(str(lib_path))
    s = (ls.approximate(model, delays) if delays not in (None, "exact") else model).system()
    u = np.array([inputs.get(nm, s.u0[i]) for i, nm in enumerate(s.u_names)], float)
    x0 = np.ascontiguousarray(s.x0, float)
    out = np.zeros(n * s.nx)
    dp = ctypes.POINTER(ctypes.c_double)
    fn = getattr(lib, f"{s.name}_simulate")
    fn.argtypes = [dp, dp, dp, ctypes.c_int, dp]
    rc = fn(x0.ctypes.data_as(dp), u.ctypes.data_as(dp), None, n, out.ctypes.data_as(dp))
    assert rc == 0
    return out.reshape(n, s.nx), s


@pytest.mark.parametrize("case", [0, 1, 2])
def test_one_discretisation_one_answer(case, model_file, tmp_path):
    """simulate, jit, C, the CS FMU and the CLI: rk4 at h — equal to rounding."""
    label, m, kw, cli, h, t_end = _cases(model_file)[case]
    ref = ls.simulate(m, t_end, method="rk4", h=h, warn=False, **kw)
    states = ref.names["states"]
    scale = _scale(ref, states)
    jit = ls.simulate(m, t_end, method="rk4", h=h, warn=False, jit=True, **kw)
    assert _diff(jit, ref, states) <= SAME * scale, label
    n = len(ref.t) - 1
    if "start" not in kw:   # NAME_simulate starts from the model's start values
        X, s = _c_states(tmp_path, m, h, n, kw.get("inputs", {}), kw.get("delays", "exact"), label)
        c_res = {nm: np.concatenate([[ref[nm][0]], X[:, i]]) for i, nm in enumerate(s.x_names)}
        assert _diff(c_res, ref, states) <= SAME * scale, label
    fmpy = pytest.importorskip("fmpy")
    if "start" not in kw:
        path = ls.fmu(m, tmp_path / f"{label}.fmu", kind="cs", h=h, delays=kw.get("delays"))
        r = fmpy.simulate_fmu(path, stop_time=t_end, output_interval=h, output=list(states),
                              start_values=kw.get("inputs", {}))
        fmu_res = {nm: r[nm] for nm in states}
        assert _diff(fmu_res, ref, states) <= SAME * scale, label
    if cli is not None:
        target = model_file if label.startswith("dae") else "pressure_fed"
        out = tmp_path / f"{label}.csv"
        assert main(["simulate", str(target), "--t-end", repr(t_end), "--h", repr(h), "--method", "rk4",
                     "--allow-unstable", "--out", str(out), *sum((["--show", nm] for nm in states), []),
                     *cli]) == 0
        rows = list(csv.DictReader(out.open()))
        cli_res = {nm: np.array([float(r[nm]) for r in rows]) for nm in states}
        assert _diff(cli_res, ref, states) <= SAME * scale, label


@pytest.mark.parametrize("case", [0, 2])
def test_every_method_family_agrees_with_the_tight_reference(case, model_file, tmp_path):
    label, m, kw, _, _, _ = _cases(model_file)[case]
    tight = ls.simulate(m, T_END, method="rk4", h=H / 10, warn=False, t_out=np.linspace(0, T_END, 21), **kw)
    states = tight.names["states"]
    scale = _scale(tight, states)
    methods = ["rk4", "heun", "bs32", "dopri5-adaptive", "merson-adaptive"]
    if "delays" in kw:
        methods += ["ab3", "bdf2", "idas"]
    for meth in methods:
        opts = dict(rtol=1e-9, atol=1e-11) if meth.endswith("adaptive") or meth == "idas" else {}
        r = ls.simulate(m, T_END, method=meth, h=H, warn=False, t_out=tight.t, **opts, **kw)
        err = _diff(r, tight, states) / scale
        assert err <= TOLERANCE[meth], (label, meth, err)


def test_model_exchange_fmu_agrees_with_the_tight_reference(model_file, tmp_path):
    fmpy = pytest.importorskip("fmpy")
    m = ls.load_model(str(model_file))
    tight = ls.simulate(m, T_END, method="rk4", h=H / 10, warn=False, delays="pade:4", inputs={"u": 1.3},
                        t_out=np.linspace(0, T_END, 21))
    states = [n for n in tight.names["states"] if "." not in n]
    with pytest.warns(ls.LpreWarning, match="limits"):   # (the limit is not reached in this run)
        path = ls.fmu(m, tmp_path / "me.fmu", kind="me", delays="pade:4")
    r = fmpy.simulate_fmu(path, stop_time=T_END, output_interval=T_END / 20, output=states, solver="CVode",
                          relative_tolerance=1e-10, start_values={"u": 1.3})
    got = {nm: np.interp(tight.t, r["time"], r[nm]) for nm in states}
    assert _diff(got, tight, states) / _scale(tight, states) <= TOLERANCE["fmu-me"]


def test_steady_state_and_verdicts_one_answer(model_file):
    """steady_state, a one-point sweep, a point inside a grid, sweep(exact=True), stability and the CLI."""
    m = ls.load_model(str(model_file))
    ks = [2.0, 4.0, 9.0]
    grid = ls.sweep(m, {"k": ks}, delays="pade:4")
    exact = ls.sweep(m, {"k": ks}, exact=True)
    for i, k in enumerate(ks):
        mk = m.with_parameters(k=k)
        op = ls.steady_state(mk)
        one = ls.sweep(m, {"k": [k]}, delays="pade:4")
        names = list(op.system.x_names) + list(op.system.z_names)
        w = np.concatenate([op.x, op.z])
        for sw in (grid, exact):
            got = dict(zip(sw.steady_names, sw.steady[i]))
            assert np.allclose([got[nm] for nm in names], w, rtol=1e-10, atol=1e-12), (k, sw.approx)
        assert np.array_equal(one.steady[0], grid.steady[i])
        cert = ls.stability(mk)
        assert bool(exact.stable[i]) == bool(cert.stable), k
        assert bool(grid.stable[i]) == bool(cert.stable), k    # pade:4 keeps the verdict at these points


@pytest.mark.parametrize("jump", [0.25, 0.2505])
def test_cli_step_input_against_the_closed_form(tmp_path, jump):
    """``--step NAME=V@T`` is ls.steps: integrated exactly, on the step grid and off it."""
    path = tmp_path / "lag1.py"
    path.write_text(textwrap.dedent('''
        import lpre_sym as ls


        def build():
            m = ls.Model("lag1")
            x = m.state("x", 0.0)
            u = m.input("u", 0.0)
            m.ode(x, u - x)
            return m
    '''))
    out = tmp_path / "lag1.csv"
    assert main(["simulate", str(path), "--t-end", "1", "--h", "1e-3", "--method", "rk4", "--step", f"u=1@{jump}",
                 "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    t = np.array([float(r["t"]) for r in rows])
    x = np.array([float(r["x"]) for r in rows])
    exact = np.where(t >= jump, 1.0 - np.exp(-(t - jump)), 0.0)
    assert np.max(np.abs(x - exact)) < 1e-9
    api = ls.simulate(ls.load_model(str(path)), 1.0, method="rk4", h=1e-3, inputs={"u": ls.steps(0.0, [(jump, 1.0)])})
    assert np.array_equal(api["x"], x)


def test_branch_agrees_with_single_points(model_file):
    """continuation against the single-point answers, at a non-default input and start values: every
    certified branch point's equilibrium is steady_state's there, its verdict ls.stability's (count too),
    and its rightmost tracked root one of exact_spectrum's."""
    m = ls.load_model(str(model_file)).set_values(u=1.3, x=0.9, z=0.8)
    br = ls.continuation(m, "k", 2.0, 9.0, f_max=50.0)
    names = list(br.states)
    checked = np.flatnonzero(br.certified)
    assert checked.size >= 2
    for i in checked:
        mk = m.with_parameters(k=float(br.parameter[i]))
        op = ls.steady_state(mk)
        assert np.allclose([br.states[nm][i] for nm in names], [op[nm] for nm in names], rtol=1e-9, atol=1e-12)
        cert = ls.stability(mk)
        assert bool(br.stable[i]) == bool(cert.stable) and int(br.unstable[i]) == cert.count
        lam = ls.exact_spectrum(mk, f_max=50.0)
        top = br.rightmost[i][np.isfinite(br.rightmost[i])][0]
        assert np.min(np.abs(lam - top)) <= 1e-8 * max(1.0, abs(top))


def test_chart_agrees_with_single_points():
    """stability_chart against the single-point answers: each region's count is ls.stability's at its point,
    and every curve point has an exact root on the imaginary axis at the curve's ω."""
    m = ls.Model("chamber")
    n, tau = m.parameter("n", 1.0), m.parameter("tau", 1.0)
    phi = m.state("phi", 0.0)
    m.ode(phi, -phi + n * (phi - m.delay(phi, tau, name="lag")))       # θ = 1
    ch = ls.stability_chart(m, {"n": (0.6, 2.0), "tau": (0.5, 3.0)}, f_max=1.0, scan=5)
    assert ch.curves and ch.regions
    for r in ch.regions:
        assert r.certified and r.unstable == ls.stability(m.with_parameters(**dict(zip(ch.names, r.point)))).count
    for c in ch.curves:
        for q, w in list(zip(c.points, c.omega))[::max(1, len(c.omega) // 4)]:
            M = ls.delayed_linearization(m.with_parameters(**dict(zip(ch.names, q)))).char_matrix(1j * w)
            assert abs(np.linalg.det(M)) <= 1e-8 * max(1.0, abs(w))
