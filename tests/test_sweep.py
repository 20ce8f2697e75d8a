"""Stability maps: per-point agreement with the public API, closed-form stability regions,
executors (threads, a real Dask LocalCluster) equal to the local run, errors and files."""

import json
import os
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

import lpre_sym as ls
from lpre_sym.errors import ConvergenceError, DelayError, ModelError, SpecError
from lpre_sym import sweep, sweep_cli_args
from lpre_sym import approximate


def feed_model():
    """Nonlinear, with an algebraic variable (Schur elimination) and a delay whose tau is a parameter."""
    m = ls.Model("feed")
    k = m.parameter("k", 2.0)
    tau = m.parameter("tau", 0.05)
    V = m.parameter("V", 0.5)
    x = m.state("x", 1.0)
    y = m.state("y", 1.0)
    q = m.algebraic("q", 1.0)
    u = m.input("u", 1.0)
    m.alg(q ** 3 + q - k * m.delay(y, tau, name="d") * ca.sqrt(x), name="flow")
    m.ode(x, (u - q) / V)
    m.ode(y, (x - y) / 0.02)
    m.output("p", x)
    return m


def scalar_delay_model():
    """x' = a x + b x(t - 1)."""
    m = ls.Model("hayes")
    a = m.parameter("a", -1.0)
    b = m.parameter("b", 0.0)
    x = m.state("x", 0.0)
    m.ode(x, a * x + b * m.delay(x, 1.0, name="d"))
    return m


def test_eigenvalues_equal_per_point_public_api():
    m = feed_model()
    grid = {"k": [1.0, 6.0, 40.0], "tau": [0.01, 0.2, 0.5], "u": [0.5, 1.5]}
    sw = sweep(m, grid, delays="pade:3")
    assert sw.points.shape == (18, 3) and sw.eigenvalues.shape == (18, 5)
    # first key varies slowest
    assert sw.points[:6, 0].tolist() == [1.0] * 6 and sw.points[:2, 2].tolist() == [0.5, 1.5]
    assert sw.converged.all()
    for i in range(sw.npoints):
        p = sw.point(i)
        mi = approximate(m.with_parameters(k=p["k"], tau=p["tau"]), "pade:3")
        lin = ls.linearize(mi, inputs={"u": p["u"]})
        ev = lin.eigenvalues()
        np.testing.assert_allclose(sw.eigenvalues[i], ev, rtol=0, atol=1e-9 * max(1.0, np.abs(ev).max()))
        assert sw.stable[i] == bool(np.all(ev.real < 0))
        assert sw.rightmost[i] == pytest.approx(ev.real.max(), abs=1e-9)
        op = ls.steady_state(mi, inputs={"u": p["u"]})
        np.testing.assert_allclose(sw.steady[i], np.concatenate([op.x, op.z]), rtol=1e-10, atol=1e-12)
    # rows sorted by descending real part
    assert np.all(np.diff(sw.eigenvalues.real, axis=1) <= 1e-12)
    # some of each, or the comparison above would be weak
    assert sw.stable.any() and not sw.stable.all()


def test_points_forms_agree_with_grid():
    m = feed_model()
    g = sweep(m, {"k": [1.0, 3.0], "tau": [0.02, 0.1]}, delays="pade:2")
    a = sweep(m, points=g.points, names=["k", "tau"], delays="pade:2")
    d = sweep(m, points=[{"k": k, "tau": t} for k, t in g.points], delays="pade:2")
    c = sweep(m, points={"k": g.points[:, 0], "tau": g.points[:, 1]}, delays="pade:2")
    for r in (a, d, c):
        np.testing.assert_array_equal(r.eigenvalues, g.eigenvalues)
        assert r.axes is None and r.names == ["k", "tau"]


def test_margin_and_modes_against_damped_oscillator():
    # x'' + 2 zeta w x' + w^2 x = 0: decrement delta = 2 pi zeta / sqrt(1 - zeta^2), Re = -zeta w
    m = ls.Model("osc")
    zeta = m.parameter("zeta", 0.1)
    w = m.parameter("w", 2 * np.pi * 5)
    x = m.state("x", 0.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, -2 * zeta * w * v - w ** 2 * x)
    zs = np.array([-0.2, 0.05, 0.3, 0.7])
    sw = sweep(m, {"zeta": zs, "w": [2 * np.pi * 5, 2 * np.pi * 80]}, f_max=50.0)
    Z, Wn = sw.points[:, 0], sw.points[:, 1]
    np.testing.assert_allclose(sw.rightmost, -Z * Wn, rtol=1e-12)
    inband = Wn * np.sqrt(1 - Z ** 2) / (2 * np.pi) <= 50.0
    expected = np.where(inband, 2 * np.pi * Z / np.sqrt(1 - Z ** 2), np.nan)
    np.testing.assert_allclose(sw.margin, expected, rtol=1e-10)
    assert sw.stable.tolist() == (Z > 0).tolist()
    modes = sw.modes(int(np.flatnonzero(inband & (Z == 0.3))[0]))
    assert len(modes) == 1 and modes[0].freq == pytest.approx(5 * np.sqrt(1 - 0.09), rel=1e-12)


def _hayes_stable(a, b):
    """Hayes (1950): every root of s = a + b e^{-s} has Re < 0 iff a < 1 and a < -b < sqrt(a1^2 + a^2),
    a1 the root of a1 = a tan a1 in (0, pi) (a1 = pi/2 for a = 0)."""
    if a >= 1:
        return False
    if a == 0:
        a1 = np.pi / 2
    else:
        a1 = brentq(lambda t: t * np.cos(t) - a * np.sin(t), 1e-12, np.pi - 1e-12)
    return a < -b < np.sqrt(a1 ** 2 + a ** 2)


def _distance_to_analytic_boundary(a, b):
    """Distance to the boundary: the line a + b = 0 (a <= 1) and the curve
    a = w cot w, b = -w / sin w, w in (0, pi) (a root s = j w)."""
    d_line = abs(a + b) / np.sqrt(2) if a <= 1 + 1e-9 else np.inf
    d_curve = np.inf
    if b < -1:
        w = brentq(lambda t: t / np.sin(t) + b, 1e-9, np.pi - 1e-12)
        d_curve = abs(a - w / np.tan(w))
    return min(d_line, d_curve)


def test_boundary_of_scalar_delay_equation_against_closed_form():
    m = scalar_delay_model()
    A = np.linspace(-3.0, 2.0, 11)
    B = np.linspace(-3.05, 2.95, 13)
    sw = sweep(m, {"a": A, "b": B}, delays="pade:8")
    ref = np.array([_hayes_stable(a, b) for a, b in sw.points])
    far = np.array([_distance_to_analytic_boundary(a, b) > 1e-3 for a, b in sw.points])
    assert far.sum() > 100
    np.testing.assert_array_equal(sw.stable[far], ref[far])
    bd = sw.boundary("a", "b")
    assert bd.shape[1] == 2 and len(bd) >= 15
    dist = np.array([_distance_to_analytic_boundary(a, b) for a, b in bd])
    assert dist.max() < 1e-6, dist.max()
    on_curve = bd[:, 1] < -1.0 - 1e-6
    on_line = np.abs(bd.sum(axis=1)) < 1e-6
    assert on_curve.sum() >= 3 and on_line.sum() >= 3  # both branches found
    # the crossings are in the plane (a, b) whatever the order asked
    bd_yx = sw.boundary("b", "a")
    assert len(bd_yx) == len(bd)
    np.testing.assert_allclose(np.sort(bd_yx[:, ::-1], axis=0), np.sort(bd, axis=0), atol=1e-8)


def test_sweeping_a_delay_parameter():
    # x' = -k x(t - T) is stable iff k T < pi/2
    m = ls.Model("lag")
    k = m.parameter("k", 1.0)
    T = m.parameter("T", 0.5)
    x = m.state("x", 0.0)
    m.ode(x, -k * m.delay(x, T, name="d"))
    ks = np.array([0.5, 1.0, 2.0, 4.0])
    Ts = np.array([0.1, 0.3, 0.45, 0.7, 1.2])
    sw = sweep(m, {"k": ks, "T": Ts}, delays="pade:6")
    kT = sw.points[:, 0] * sw.points[:, 1]
    np.testing.assert_array_equal(sw.stable, kT < np.pi / 2)
    bd = sw.boundary("k", "T")
    np.testing.assert_allclose(bd[:, 0] * bd[:, 1], np.pi / 2, rtol=1e-6)


def test_thread_executor_and_chunks_equal_local():
    m = feed_model()
    grid = {"k": np.linspace(1.0, 6.0, 7), "tau": np.linspace(0.01, 0.2, 6)}
    local = sweep(m, grid, delays="pade:2", chunk_size=8)
    with ThreadPoolExecutor(max_workers=2) as ex:
        threaded = sweep(m, grid, delays="pade:2", chunk_size=8, executor=ex)
    np.testing.assert_array_equal(threaded.eigenvalues, local.eigenvalues)
    np.testing.assert_array_equal(threaded.steady, local.steady)
    one = sweep(m, grid, delays="pade:2", n_threads=1)
    np.testing.assert_allclose(one.eigenvalues, local.eigenvalues, rtol=1e-12, atol=1e-12)


def test_dask_local_cluster_equals_local():
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed "
                                                            "(pip install 'lpre_sym[dask]')")
    m = feed_model()
    grid = {"k": np.linspace(1.0, 6.0, 6), "tau": np.linspace(0.01, 0.2, 5)}
    local = sweep(m, grid, delays="pade:2", chunk_size=7)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {"PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  env=env) as cluster, distributed.Client(cluster) as client:
        remote = sweep(m, grid, delays="pade:2", chunk_size=7, executor=client)
        pids = set(client.run(os.getpid).values())
    assert os.getpid() not in pids and len(pids) == 2
    np.testing.assert_array_equal(remote.eigenvalues, local.eigenvalues)
    np.testing.assert_array_equal(remote.stable, local.stable)
    np.testing.assert_array_equal(remote.steady, local.steady)


def test_bad_grids_raise_our_errors():
    m = feed_model()
    with pytest.raises(ModelError, match="'kk'.*did you mean 'k'"):
        sweep(m, {"kk": [1.0]}, delays="pade:2")
    with pytest.raises(ModelError, match="'x'"):  # a state is not sweepable
        sweep(m, {"x": [1.0]}, delays="pade:2")
    with pytest.raises(ModelError, match="no values given for 'k'"):
        sweep(m, {"k": []}, delays="pade:2")
    with pytest.raises(ModelError, match="'k' include nan"):
        sweep(m, {"k": [1.0, np.nan]}, delays="pade:2")
    with pytest.raises(ModelError, match=r"shape \(3, 1\).*\(npoints, 2\)"):
        sweep(m, points=np.ones((3, 1)), names=["k", "tau"], delays="pade:2")
    with pytest.raises(ModelError, match="equal lengths"):
        sweep(m, points={"k": [1.0, 2.0], "tau": [0.1]}, delays="pade:2")
    with pytest.raises(ModelError, match="same parameters"):
        sweep(m, points=[{"k": 1.0}, {"tau": 0.1}], delays="pade:2")
    with pytest.raises(TypeError, match="not both"):
        sweep(m, {"k": [1.0]}, points=[[1.0]], names=["k"], delays="pade:2")
    with pytest.raises(DelayError, match="delays="):
        sweep(m, {"k": [1.0]})
    with pytest.raises(DelayError, match="delay 'd' has tau = -0.1"):
        sweep(m, {"tau": [0.1, -0.1]}, delays="pade:2")
    with pytest.raises(ModelError, match="not an input"):
        sweep(m, {"k": [1.0]}, delays="pade:2", inputs={"uu": 1.0})
    with pytest.raises(TypeError):
        sweep(m, {"k": [1.0]}, delays="pade:2", bogus=1)


def test_failed_points_are_reported_or_masked():
    m = ls.Model("fold")
    c = m.parameter("c", 1.0)
    x = m.state("x", 1.0)
    m.ode(x, c - x ** 2)  # no steady state for c < 0
    with pytest.raises(ConvergenceError, match=r"2 of 4 point\(s\) failed.*point 0 \(c=-1\).*on_error='mask'"):
        sweep(m, {"c": [-1.0, -0.5, 1.0, 4.0]})
    sw = sweep(m, {"c": [-1.0, -0.5, 1.0, 4.0]}, on_error="mask")
    assert sw.converged.tolist() == [False, False, True, True]
    assert sw.stable.tolist() == [False, False, True, True]
    assert np.isnan(sw.eigenvalues[:2]).all() and sw.reason(0) != "ok" and sw.reason(2) == "ok"
    np.testing.assert_allclose(sw.eigenvalues[2:, 0], [-2.0, -4.0], rtol=1e-12)  # -2 sqrt(c)


def test_no_neighbour_rescues_a_point_steady_state_cannot_solve():
    # the equation is not finite at the start x = 0 when c > 1.5: steady_state fails there, and so does the
    # sweep, whatever its solved neighbours (it once warm-started such points from them)
    m = ls.Model("warm")
    c = m.parameter("c", 1.0)
    x = m.state("x", 0.0)
    m.ode(x, (c - x) * (1 + 0.1 * ca.log(x - c + 1.5)))
    with pytest.raises(ConvergenceError, match="not finite at the start"):
        ls.steady_state(m.with_parameters(c=3.0))
    cs = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    sw = sweep(m, {"c": cs}, on_error="mask")
    assert sw.converged.tolist() == [True, True, False, False, False]
    assert sw.verdict.tolist() == ["stable", "stable", "failed", "failed", "failed"]
    assert all(sw.reason(i) == "failed: the equations are not finite at the start values" for i in (2, 3, 4))
    np.testing.assert_allclose(sw.steady[:2, 0], cs[:2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sw.eigenvalues[:2, 0], -(1 + 0.1 * np.log(1.5)), rtol=1e-12)
    with pytest.raises(ConvergenceError, match="3 of 5 point"):
        sweep(m, {"c": cs})


def test_save_npz_csv_json_and_plot(tmp_path):
    m = scalar_delay_model()
    sw = sweep(m, {"a": np.linspace(-2, 1.5, 5), "b": np.linspace(-2, 2, 4)}, delays="pade:4")
    p = sw.save(tmp_path / "map.npz")
    z = np.load(p)
    np.testing.assert_array_equal(z["eigenvalues"], sw.eigenvalues)
    np.testing.assert_array_equal(z["axis:a"], sw.axes["a"])
    sw.save(tmp_path / "map.csv")
    rows = (tmp_path / "map.csv").read_text().splitlines()
    assert rows[0].split(",")[:6] == ["a", "b", "converged", "stable", "rightmost", "margin"]
    assert len(rows) == 1 + sw.npoints
    first = rows[1].split(",")
    assert float(first[0]) == sw.points[0, 0] and float(first[6]) == sw.eigenvalues[0, 0].real
    sw.save(tmp_path / "map.json")
    d = json.loads((tmp_path / "map.json").read_text())
    assert d["names"] == ["a", "b"] and d["stable"] == sw.stable.tolist()
    assert d["eigenvalues"][0][0] == pytest.approx([sw.eigenvalues[0, 0].real, sw.eigenvalues[0, 0].imag])
    import pickle
    back = pickle.loads(pickle.dumps(sw))
    np.testing.assert_array_equal(back.eigenvalues, sw.eigenvalues)
    with pytest.raises(ValueError, match="no model attached"):
        back.boundary("a", "b")
    with pytest.raises(SpecError, match=r"\.npz, \.csv or \.json"):
        sw.save(tmp_path / "map.xlsx")
    assert sorted(f.name for f in tmp_path.iterdir()) == ["map.csv", "map.json", "map.npz"]  # no temp files left
    # a file that exists is the user's: kept unless overwrite=True
    (tmp_path / "mine.csv").write_text("my notes\n")
    with pytest.raises(ls.OutputExistsError, match="overwrite=True") as ei:
        sw.save(tmp_path / "mine.csv")
    assert isinstance(ei.value, FileExistsError) and (tmp_path / "mine.csv").read_text() == "my notes\n"
    before = (tmp_path / "map.npz").read_bytes()
    with pytest.raises(ls.OutputExistsError):
        sw.save(tmp_path / "map.npz")
    assert (tmp_path / "map.npz").read_bytes() == before
    sw.save(tmp_path / "mine.csv", overwrite=True)
    assert (tmp_path / "mine.csv").read_text().startswith("a,b,converged")
    import matplotlib
    matplotlib.use("Agg")
    ax = sw.plot(path=str(tmp_path / "map.png"))
    assert ax.get_xlabel() == "a" and ax.get_ylabel() == "b"
    assert (tmp_path / "map.png").stat().st_size > 1000
    line = sweep(m, {"a": np.linspace(-2, 1.5, 6), "b": [0.5]}, delays="pade:2").plot()
    assert line.get_xlabel() == "a"
    cloud = sweep(m, points={"a": [-1.0, 0.5], "b": [0.2, 0.1]}, delays="pade:2").plot()
    assert cloud.get_ylabel() == "b"
    with pytest.raises(ModelError, match="not points="):
        sweep(m, points={"a": [-1.0, 0.5], "b": [0.2, 0.1]}, delays="pade:2").boundary("a", "b")
    with pytest.raises(ModelError, match="'c' is not an axis"):
        sw.boundary("a", "c")


def test_progress_bar_when_asked(capsys):
    m = scalar_delay_model()
    sweep(m, {"a": [-1.0, -0.5], "b": [0.1]}, delays="pade:1", progress=True, chunk_size=1)
    assert "sweep hayes" in capsys.readouterr().err
    sweep(m, {"a": [-1.0, -0.5], "b": [0.1]}, delays="pade:1")
    assert capsys.readouterr().err == ""


def test_exact_spectrum_per_point():
    spectrum = pytest.importorskip("lpre_sym.analysis.spectrum", reason="lpre_sym.analysis.spectrum (exact_spectrum) not built yet")
    from scipy.special import lambertw
    m = ls.Model("lag")
    k = m.parameter("k", 1.0)
    T = m.parameter("T", 0.5)
    x = m.state("x", 0.0)
    m.ode(x, -k * m.delay(x, T, name="d"))
    opts = {"re_min": -30.0}
    sw = sweep(m, {"k": [1.0, 4.0], "T": [0.1, 0.5]}, delays="pade:4", exact=True, f_max=2.0, exact_options=opts)
    for i, (kk, TT) in enumerate(sw.points):
        roots = sw.exact_roots(i)
        lam0 = lambertw(-kk * TT, 0) / TT  # the rightmost root of s = -k e^{-s T}
        assert np.min(np.abs(roots - lam0)) < 1e-8
    only = sweep(m, {"k": [1.0, 4.0], "T": [0.1, 0.5]}, exact=True, f_max=2.0, exact_options=opts)
    assert only.stable.tolist() == (sw.points[:, 0] * sw.points[:, 1] < np.pi / 2).tolist()


def test_cli_args():
    g = sweep_cli_args(["k=0:1:3", "tau=0.1,0.2", "V=2"])
    assert list(g) == ["k", "tau", "V"]
    np.testing.assert_array_equal(g["k"], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(g["V"], [2.0])
    for bad, msg in (("k", "NAME=START:STOP:N"), ("k=0:1", "cannot read"), ("k=0:1:2.5", "positive integer"),
                     ("k=0:1:0", "positive integer"), ("k=a:b:3", "cannot read"), ("k=0:inf:3", "finite")):
        with pytest.raises(SpecError, match=msg):
            sweep_cli_args([bad])
    with pytest.raises(SpecError, match="twice"):
        sweep_cli_args(["k=1", "k=2"])


def test_exact_sweep_reports_confirmed_modes_and_artefacts():
    # x'' + 4 x' + k x = -150 x(t - 0.03): its pade:4 model has, besides the (growing) 3.3 Hz mode,
    # a heavily damped 12 Hz mode that no exact root has
    m = ls.Model("dosc")
    x = m.state("x", 0.0)
    v = m.state("v", 0.0)
    k = m.parameter("k", 400.0)
    m.ode(x, v)
    m.ode(v, -k * x - 4.0 * v - 150.0 * m.delay(x, 0.03, name="lag"))
    sw = sweep(m, {"k": [300.0, 400.0]}, delays="pade:4", f_max=20.0, exact=True)
    assert sw.artefacts.tolist() == [1, 1]
    for i in range(2):
        table = sw.modes(i)
        (low,) = [mo for mo in table.confirmed if mo.freq > 0]
        assert np.min(np.abs(sw.exact_roots(i) - low.match)) == 0 and low.decrement < 0   # growing
        (art,) = [mo for mo in table.artefacts if mo.freq > 0]
        assert 10 < art.freq < 15 and np.min(np.abs(sw.exact_roots(i) - art.eigenvalue)) > 0.1 * abs(art.eigenvalue)
    plain = sweep(m, {"k": [300.0]}, delays="pade:4", f_max=20.0)
    assert plain.artefacts is None and plain.modes(0).exact is None
