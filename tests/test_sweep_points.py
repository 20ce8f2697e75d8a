"""A sweep point's answer is steady_state's there, whatever the grid around it.

The rule (lpre_sym.run.sweep_kernel): every point is solved by the core's steady-state procedure
(lpre_sym.core.newton.steady: Newton from the model's start values, the pseudo-transient fallback where
it fails, steady_state's tolerance and budget), never from a neighbour's solution and under no
evaluation cap shared with the batch. The cases are points of the bundled LPRE model where the sweep
used to depend on its neighbours:

* xi_gi = 0.025: Newton converges from the start values in 10 iterations, more evaluations than the cap
  the sweep once derived from the nominal point (16), so alone it failed (status 3) and in a grid it
  converged from a neighbour;
* P1 = 2.7: only the pseudo-transient fallback of steady_state finds it (once: status 3 alone, converged
  in a grid warm-started along the P1 axis);
* P1 = 2.9: steady_state finds no steady state (once: converged in a grid, from a neighbour).
"""

import matplotlib
import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.errors import ConvergenceError

matplotlib.use("Agg")

ENGINE = ls.load_model("lpre_engine")
S0 = ENGINE.system()
MODEL_UNKNOWNS = list(S0.x_names) + list(S0.z_names)
XI0 = float(S0.p0[S0.p_names.index("xi_gi")])
CASES = [(0.025, 0.5), (XI0, 2.7), (XI0, 2.9), (XI0, 0.5)]   # (xi_gi, P1)


def _sweep(points, **kw):
    pts = np.asarray(points, dtype=float)
    return ls.sweep(ENGINE, points={"xi_gi": pts[:, 0], "P1": pts[:, 1]}, on_error="mask", **kw)


def _row(sw, point):
    i = int(np.flatnonzero(np.all(sw.points == np.asarray(point), axis=1))[0])
    return sw.status[i], sw.steady[i], sw.eigenvalues[i]


def _same(a, b):
    assert a[0] == b[0]
    np.testing.assert_allclose(a[1], b[1], rtol=1e-12, atol=0, equal_nan=True)
    np.testing.assert_allclose(a[2], b[2], rtol=1e-9, atol=1e-9, equal_nan=True)


def test_a_point_answers_the_same_alone_with_near_and_with_far_neighbours():
    near = [(xi * f, p1 * g) for xi, p1 in CASES for f in (0.999, 1.0, 1.001) for g in (0.999, 1.0, 1.001)]
    far = CASES + [(XI0, 0.05), (XI0, 1.5), (0.2, 0.5), (0.01, 3.0), (XI0, 2.0)]
    grids = {"near": _sweep(near, delays="pade:2"), "far": _sweep(far, delays="pade:2"),
             "far, chunks of 2": _sweep(far[::-1], delays="pade:2", chunk_size=2)}
    for point in CASES:
        alone = _sweep([point], delays="pade:2")
        for sw in grids.values():
            _same(_row(alone, point), _row(sw, point))
    status = [int(_row(grids["near"], p)[0]) for p in CASES]
    assert status[:2] == [0, 0] and status[2] != 0 and status[3] == 0


def _steady_state_or_none(point):
    mi = ENGINE.with_parameters(xi_gi=point[0])
    try:
        return mi, ls.steady_state(mi, inputs={"P1": point[1]})
    except ConvergenceError:
        return mi, None


def test_every_point_is_steady_state_s_and_the_exact_verdict_is_stability_s():
    sw = _sweep(CASES, exact=True)
    approx = _sweep(CASES, delays="pade:4")
    idx = [sw.steady_names.index(n) for n in MODEL_UNKNOWNS]
    jdx = [approx.steady_names.index(n) for n in MODEL_UNKNOWNS]
    for i, point in enumerate(CASES):
        mi, op = _steady_state_or_none(point)
        if op is None:
            assert not sw.converged[i] and not approx.converged[i] and sw.verdict[i] == "failed"
            continue
        ref = np.concatenate([op.x, op.z])
        assert sw.converged[i] and approx.converged[i]
        np.testing.assert_allclose(sw.steady[i, idx], ref, rtol=1e-12, atol=0)
        np.testing.assert_allclose(approx.steady[i, jdx], ref, rtol=1e-12, atol=0)
        assert bool(sw.stable[i]) == ls.stability(mi, op=op).stable
        assert sw.verdict[i] == ("stable" if sw.stable[i] else "unstable")
    assert sw.verdict.tolist().count("failed") == 1 and sw.stable[0]   # xi_gi = 0.025: certified stable


def test_the_approximants_rest_where_their_delays_do():
    """The approximated model's unknowns: the model's steady state and each link at rest (its state
    derivative zero), so the approximated residual vanishes there and the eigenvalues are those of
    linearize at steady_state of the approximated model."""
    point = CASES[0]
    sw = _sweep([point], delays="pade:3")
    mi = ls.approximate(ENGINE.with_parameters(xi_gi=point[0]), "pade:3")
    op = ls.steady_state(mi, inputs={"P1": point[1]})
    names = list(mi.system().x_names) + list(mi.system().z_names)
    ref = np.array([op[n] for n in names])
    np.testing.assert_allclose(sw.steady[0, [sw.steady_names.index(n) for n in names]], ref, rtol=1e-10,
                               atol=1e-12 * np.abs(ref).max())
    ev = ls.linearize(mi, inputs={"P1": point[1]}).eigenvalues()
    np.testing.assert_allclose(np.sort_complex(sw.eigenvalues[0]), np.sort_complex(ev), rtol=1e-8)


def test_a_failed_point_says_failed_and_is_never_a_certified_unstable_one(tmp_path):
    sw = _sweep(CASES, exact=True)
    bad = 2                                              # P1 = 2.9: no steady state
    assert not sw.converged[bad] and not sw.stable[bad] and sw.verdict[bad] == "failed"
    assert sw.reason(bad).startswith("failed: ") and sw.reason(0) == "ok"
    assert isinstance(sw.exact_stable, np.ma.MaskedArray)
    assert sw.exact_stable.mask.tolist() == (~sw.converged).tolist()
    assert bool(sw.exact_stable[0]) and sw.exact_stable[bad] is np.ma.masked
    assert np.isnan(sw.exact_eigenvalues[bad]).all() and np.isnan(sw.steady[bad]).all()
    # the files and the figure say it too
    sw.save(tmp_path / "map.csv")
    rows = [r.split(",") for r in (tmp_path / "map.csv").read_text().splitlines()]
    assert rows[0][-1] == "verdict" and [r[-1] for r in rows[1:]] == sw.verdict.tolist()
    back = ls.SweepResult.load(sw.save(tmp_path / "map.npz"))
    assert back.verdict.tolist() == sw.verdict.tolist() and back.stable.tolist() == sw.stable.tolist()
    assert back.exact_stable.mask.tolist() == sw.exact_stable.mask.tolist()
    ax = sw.plot()
    assert any(t.get_text().startswith("failed (1 point") for t in ax.get_legend().texts)
    # the approximated sweep's verdicts too
    ap = _sweep(CASES, delays="pade:4")
    assert ap.verdict.tolist() == ["stable" if s else "unstable" for s in ap.stable[:2]] + ["failed"] + [
        "stable" if ap.stable[3] else "unstable"]


def test_a_sweep_of_points_without_a_steady_state_costs_a_bounded_fallback():
    """x' = c - x², c < 0: no steady state. Each point fails as steady_state does (Newton, then the
    pseudo-transient continuation, which stops when its pseudo-time stops advancing: x runs off to −∞ in
    finite time), in a bounded number of evaluations."""
    from lpre_sym.core import kernels as core_kernels
    m = ls.Model("fold")
    c = m.parameter("c", 1.0)
    x = m.state("x", 2.0)
    m.ode(x, c - x ** 2)
    rows = []
    real = core_kernels.ResidualKernel.evaluate

    def counted(self, W, U, P):
        rows.append(W.shape[0])
        return real(self, W, U, P)

    cs = np.linspace(-2.0, -0.5, 200)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(core_kernels.ResidualKernel, "evaluate", counted)
        sw = ls.sweep(m, {"c": cs}, on_error="mask", n_threads=1)
    assert not sw.converged.any() and set(sw.verdict) == {"failed"}
    with pytest.raises(ConvergenceError, match="does not settle"):
        ls.steady_state(m.with_parameters(c=-1.0))
    assert sum(rows) / cs.size <= 400, sum(rows) / cs.size      # 2000+ before the pseudo-time rule
