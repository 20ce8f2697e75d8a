"""The numerical core (lpre_sym.core) and the pieces the layers above share from it.

References: closed-form roots (2^(1/3), √k), a hand-solved hydraulic line, the
elimination written out with numpy.linalg.inv, python's own import system in a
fresh interpreter.
"""

import os
from pathlib import Path

import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.core.newton as core_newton
from lpre_sym.core.kernels import consistent_z, kernels
from lpre_sym.core.linalg import schur
from lpre_sym.core.modal import band_metrics
from lpre_sym.core.newton import NEWTON_FAILED, NOT_CONVERGED, OK, newton
from lpre_sym.integrate.step_check import _jacobian_eigs
from lpre_sym.core.io import atomic_write, default_mode
from lpre_sym.errors import ConvergenceError, ModelError

ROOT = Path(__file__).resolve().parents[1]


# -- singular starts ------------------------------------------------------------------------

def cubic(start=0.0):
    """x' = k u − x³: at x = 0 the Jacobian is exactly 0 (and so is the gradient of ‖r‖)."""
    m = ls.Model("cubic")
    k = m.parameter("k", 1.0)
    x = m.state("x", start)
    u = m.input("u", 2.0)
    m.ode(x, k * u - x ** 3)
    return m


def dae_singular():
    """x' = −x + z, 0 = z² − k: from z = 0, dg/dz = 2z = 0 and the full Jacobian is singular."""
    m = ls.Model("dae_sing")
    k = m.parameter("k", 1.0)
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -x + z)
    m.alg(z ** 2 - k, name="zdef")
    return m


def test_steady_state_from_a_singular_jacobian():
    assert ls.steady_state(cubic())["x"] == pytest.approx(2 ** (1 / 3), rel=1e-14)
    op = ls.steady_state(dae_singular())
    assert abs(op["z"]) == pytest.approx(1.0, rel=1e-14) and op["x"] == pytest.approx(op["z"], rel=1e-14)


def test_sweep_from_a_singular_jacobian():
    ks = np.array([0.5, 1.0, 4.0])
    sw = ls.sweep(cubic(), {"k": ks})
    assert sw.converged.all()
    np.testing.assert_allclose(sw.steady[:, 0], (2 * ks) ** (1 / 3), rtol=1e-14)
    np.testing.assert_allclose(sw.eigenvalues[:, 0].real, -3 * (2 * ks) ** (2 / 3), rtol=1e-12)
    sw = ls.sweep(dae_singular(), {"k": ks})
    assert sw.converged.all()
    np.testing.assert_allclose(np.abs(sw.steady[:, 1]), np.sqrt(ks), rtol=1e-14)


def chamber(start):
    """The README's chamber model (equilibrium p = 0) with a non-zero start."""
    m = ls.Model("chamber")
    tau = m.parameter("tau", 0.0023)
    p = m.state("p", start=start)
    u = m.input("G", 0.0)
    m.ode(p, (-p - 1.8 * m.delay(p, tau, name="lag") + u) / 0.004)
    m.output("p_c", p)
    return m


def test_sweep_zero_equilibrium_from_a_non_zero_start():
    taus = [0.001, 0.0023, 0.004]
    sw = ls.sweep(chamber(0.1), {"tau": taus}, delays="pade:4")
    assert sw.converged.all()
    assert np.max(np.abs(sw.steady)) <= 1e-12
    for i, t in enumerate(taus):  # the same eigenvalues as one linearisation per point
        lin = ls.linearize(ls.approximate(chamber(0.1).with_parameters(tau=t), "pade:4"))
        np.testing.assert_allclose(np.sort_complex(sw.eigenvalues[i]), np.sort_complex(lin.eigenvalues()),
                                   rtol=1e-9)
    op = ls.steady_state(chamber(0.1))
    assert abs(op["p"]) <= 1e-12


# -- arguments ------------------------------------------------------------------------------

BAD_TOL = [float("inf"), float("nan"), 0.0, -1e-3, "1e-6", None, True]


@pytest.mark.parametrize("tol", BAD_TOL, ids=repr)
def test_bad_tolerance_is_refused(tol):
    with pytest.raises(ModelError, match="tol"):
        ls.steady_state(cubic(1.0), tol=tol)
    with pytest.raises(ModelError, match="tol"):
        ls.sweep(cubic(1.0), {"k": [1.0]}, tol=tol)


@pytest.mark.parametrize("max_iter", [0, -3, 2.5, float("inf"), "10", None], ids=repr)
def test_bad_iteration_budget_is_refused(max_iter):
    with pytest.raises(ModelError, match="max_iter"):
        ls.steady_state(cubic(1.0), max_iter=max_iter)
    with pytest.raises(ModelError, match="max_iter"):
        ls.sweep(cubic(1.0), {"k": [1.0]}, max_iter=max_iter)


def test_tol_inf_used_to_return_a_wrong_answer():
    # the bug: tol=inf returned x = 4.46 for x' = 2 − x³ (residual −87); now it is refused, and a
    # loose finite tolerance still gives a point whose residual meets it
    with pytest.raises(ModelError, match="tol"):
        ls.steady_state(cubic(0.0), tol=float("inf"))
    op = ls.steady_state(cubic(0.0), tol=1e-3)
    assert abs(2 - op["x"] ** 3) <= 1e-3 * 3 * max(1.0, op["x"]) ** 3


# -- the Newton iteration itself ------------------------------------------------------------

def _counting(fun, jac):
    calls = []

    def evaluate(W, rows):
        calls.append(len(W))
        return fun(W), jac(W)
    return evaluate, calls


def test_newton_batch_equals_single_points():
    # the same iteration for N = 1 and N points: per-point results do not depend on the batch
    jac = lambda W: (3 * W ** 2)[:, :, None]  # noqa: E731
    W0 = np.array([[1.0], [3.0], [-1.0]])
    batch = newton(lambda W, rows: (W ** 3 - np.array([2.0, 5.0, -7.0])[rows, None], jac(W)), W0,
                        tol=1e-12, max_iter=50)
    assert (batch.status == OK).all()
    np.testing.assert_allclose(batch.W[:, 0], np.cbrt([2.0, 5.0, -7.0]), rtol=1e-15)
    for i, c in enumerate([2.0, 5.0, -7.0]):
        one = newton(lambda W, rows: (W ** 3 - c, jac(W)), W0[i:i + 1], tol=1e-12, max_iter=50)
        assert one.W[0, 0] == batch.W[i, 0] and one.iterations[0] == batch.iterations[i]


@pytest.mark.parametrize("fun, jac, w0", [
    (lambda W: W ** 2 + 1.0, lambda W: (2 * W)[:, :, None], 3.0),                  # no real root
    (lambda W: np.arctan(W) + 2.0, lambda W: (1 / (1 + W ** 2))[:, :, None], 0.0),  # runs off to −inf
    (lambda W: np.exp(np.minimum(W, 50)) + 1.0, lambda W: np.exp(np.minimum(W, 50))[:, :, None], 1.0),
])
def test_a_failing_point_costs_no_more_than_the_budget(fun, jac, w0):
    ev, calls = _counting(fun, jac)
    res = newton(ev, np.array([[w0]]), tol=1e-10, max_iter=100)
    assert res.status[0] in (NEWTON_FAILED, NOT_CONVERGED)
    # a converging Newton from a poor start takes ~10–30 evaluations; a failure must not take
    # the worst case of max_iter × step halvings (100 × 10 = 1000)
    ev2, calls2 = _counting(lambda W: W ** 2 - 4.0, lambda W: (2 * W)[:, :, None])
    ok = newton(ev2, np.array([[1e4]]), tol=1e-10, max_iter=100)
    assert ok.status[0] == OK
    assert sum(calls) <= 200, sum(calls)
    assert sum(calls2) <= 60


def test_failure_report_names_the_worst_equations():
    m = ls.Model("nosol")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 1.0)
    m.ode(x, x ** 2 + 1.0)
    m.alg(z - x, name="zdef")
    with pytest.raises(ConvergenceError, match="ODE of x") as info:
        ls.steady_state(m)
    assert "scaled residual" in str(info.value)
    mp = ls.Model("nosol_p")
    c = mp.parameter("c", 1.0)
    xp = mp.state("x", 1.0)
    mp.ode(xp, xp ** 2 + c)
    with pytest.raises(ConvergenceError, match="worst: ODE of x"):
        ls.sweep(mp, {"c": [1.0, 2.0]})


# -- sparse and dense agree; the line model has a closed-form steady state -----------------------

def line(n, *, dp=1e5, C=1e-3, L=1e3, R=2e6):
    """A hydraulic line of n segments: pressures p_i (states), flows q_i (states), an algebraic
    friction drop r_i = R q_i (1 + q_i²); steady: every q equal, p falling linearly."""
    m = ls.Model(f"line{n}")
    p_in = m.input("p_in", 1e6 + dp)
    p_out = m.parameter("p_out", 1e6)
    ps = [m.state(f"p{i}", 1e6) for i in range(n)]
    qs = [m.state(f"q{i}", 0.0) for i in range(n)]
    rs = [m.algebraic(f"r{i}", 0.0) for i in range(n)]
    for i in range(n):
        up = p_in if i == 0 else ps[i - 1]
        m.ode(qs[i], (up - ps[i] - rs[i]) / L)
        down = qs[i + 1] if i + 1 < n else (ps[i] - p_out) / 1e6
        m.ode(ps[i], (qs[i] - down) / C)
        m.alg(rs[i] - R * qs[i] * (1 + qs[i] ** 2), name=f"fric{i}")
    return m


def _line_reference(n, dp=1e5, R=2e6):
    # n friction drops R q (1 + q²) plus the outlet drop 1e6 q equal dp: one cubic for q
    roots = np.roots([n * R, 0.0, n * R + 1e6, -dp])
    return float(roots[np.argmin(np.abs(roots.imag))].real)


def test_steady_state_sparse_and_dense_agree(monkeypatch):
    n = 30
    q_ref = _line_reference(n)
    dense = ls.steady_state(line(n))
    monkeypatch.setattr(core_newton, "_DENSE_MAX", 0)   # force scipy.sparse for the same model
    sparse = ls.steady_state(line(n))
    for op in (dense, sparse):
        np.testing.assert_allclose([op[f"q{i}"] for i in range(n)], q_ref, rtol=1e-12)
    np.testing.assert_allclose(sparse.x, dense.x, rtol=1e-12, atol=1e-12)
    lin_s = ls.linearize(line(n), sparse)
    monkeypatch.setattr(core_newton, "_DENSE_MAX", 10 ** 9)
    lin_d = ls.linearize(line(n), dense)
    np.testing.assert_allclose(lin_s.A, lin_d.A, rtol=1e-10, atol=1e-12 * np.abs(lin_d.A).max())
    np.testing.assert_allclose(lin_s.B, lin_d.B, rtol=1e-10, atol=1e-15)


# -- elimination, decrements ------------------------------------------------------------------

def test_schur_matches_the_explicit_inverse_and_flags_singular_blocks():
    rng = np.random.default_rng(3)
    P, Q, R, S = (rng.normal(size=(5, a, b)) for a, b in ((3, 3), (3, 2), (2, 3), (2, 2)))
    S[2] = [[1.0, 2.0], [2.0, 4.0]]  # singular
    X, ok = schur(P, Q, R, S)
    assert ok.tolist() == [True, True, False, True, True]
    for k in np.flatnonzero(ok):
        np.testing.assert_allclose(X[k], P[k] - Q[k] @ np.linalg.inv(S[k]) @ R[k], rtol=1e-12)
    assert np.isnan(X[2]).all()
    import scipy.sparse as sp
    Xs, oks = schur(sp.csc_matrix(P[0]), sp.csc_matrix(Q[0]), sp.csc_matrix(R[0]), sp.csc_matrix(S[0]))
    assert oks and np.allclose(Xs, X[0], rtol=1e-12)


def test_band_metrics_agree_with_modes():
    eig = np.array([[-1 + 2j * np.pi * 10, -1 - 2j * np.pi * 10, -3.0, -0.5 + 2j * np.pi * 80],
                    [0.2 + 2j * np.pi * 5, -0.2 - 2j * np.pi * 5, -1.0, np.nan]])
    margin, least = band_metrics(eig, 50.0)
    for i in range(2):
        ev = eig[i][np.isfinite(eig[i])]
        ms = ls.modes(ev, 50.0)
        j = int(np.argmin([m.decrement for m in ms]))
        assert margin[i] == ms[j].decrement and least[i] == ms[j].eigenvalue


# -- files --------------------------------------------------------------------------------------

def test_atomic_write_uses_the_umask_and_keeps_a_mode(tmp_path):
    old = os.umask(0o027)
    try:
        p = atomic_write(tmp_path / "a.txt", "x")
        assert os.stat(p).st_mode & 0o777 == 0o640 == default_mode()
        os.chmod(p, 0o600)
        atomic_write(p, b"y")
        assert os.stat(p).st_mode & 0o777 == 0o600 and open(p, "rb").read() == b"y"
        sw = ls.sweep(cubic(1.0), {"k": [1.0, 2.0]})
        for ext in ("npz", "csv", "json"):
            out = sw.save(tmp_path / f"map.{ext}")
            assert os.stat(out).st_mode & 0o777 == 0o640
    finally:
        os.umask(old)
    with pytest.raises(ZeroDivisionError):
        atomic_write(tmp_path / "b.txt", lambda f: 1 / 0)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt", "map.csv", "map.json", "map.npz"]


# -- the core pieces the modules above switch to give what their own copies give ----------------

def _dae_with_delay():
    m = ls.Model("dd")
    x1, x2 = m.state("x1", 1.0), m.state("x2", 0.5)
    z = m.algebraic("z", 0.3)
    u = m.input("u", 0.2)
    d = m.delay(x1 + z, 0.05, name="lag")
    m.ode(x1, -2 * x1 + z + 0.5 * d + u)
    m.ode(x2, x1 - x2 - 0.3 * d)
    m.alg(z + 0.2 * z ** 3 - x2 - 0.1 * d, name="zeq")
    m.output("y", x2 + z)
    return m


def test_reduced_form_against_explicit_inverses_and_the_spectrum_module_uses_it():
    spectrum = pytest.importorskip("lpre_sym.analysis.determinant")
    dl = ls.delayed_linearization(_dae_with_delay())
    B = dl.blocks
    Kx = np.linalg.inv(B["gz"]) @ B["gx"]
    Kd = np.linalg.inv(B["gz"]) @ B["gd"]
    ref = (B["fx"] - B["fz"] @ Kx, B["fd"] - B["fz"] @ Kd, B["ex"] - B["ez"] @ Kx, B["ed"] - B["ez"] @ Kd)
    for mine, theirs in zip(dl.reduced(), ref):
        np.testing.assert_allclose(mine, theirs, rtol=1e-13, atol=1e-15)
    assert not hasattr(spectrum, "_reduced")          # one elimination: the spectrum calls dl.reduced()
    assert "dl.reduced()" in Path(spectrum.__file__).read_text()


def test_state_matrix_and_consistent_z_match_simulate_and_stepper():
    m = _dae_with_delay()
    s = m.system()
    x, z, u, p = s.x0, s.z0, s.u0, s.p0
    A, ok = kernels(s).state_matrix(x, z, u, p)
    assert ok
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)),
                               np.sort_complex(_jacobian_eigs(s, x, z, u, p)), rtol=1e-12)
    d = np.array([0.7])
    # one Newton for the algebraic variables: against scipy's root of g(x, z, u, p, d) = 0 in z
    from scipy.optimize import brentq
    import casadi as ca
    g = ca.Function("g", [s.x, s.z, s.u, s.p, s.d], [s.g])
    ref = brentq(lambda zz: float(g(x, zz, u, p, d)), -10.0, 10.0, xtol=1e-15)
    np.testing.assert_allclose(consistent_z(s, x, z, u, p, d), [ref], rtol=1e-13)
    with pytest.raises(ConvergenceError, match="zeq"):
        mm = ls.Model("nosol")
        xx = mm.state("x", 1.0)
        zz = mm.algebraic("z", 1.0)
        mm.ode(xx, -xx)
        mm.alg(zz ** 2 + xx, name="zeq")
        consistent_z(mm.system(), [1.0], [1.0], [], [])


def test_atomic_write_no_clobber_and_path_writers(tmp_path):
    p = tmp_path / "fig.txt"
    atomic_write(p, lambda path: Path(path).write_text("one"), to_path=True, overwrite=False)
    assert p.read_text() == "one"
    with pytest.raises(FileExistsError, match="overwrite=True"):
        atomic_write(p, "two", overwrite=False)
    atomic_write(p, "two")
    assert p.read_text() == "two" and [q.name for q in tmp_path.iterdir()] == ["fig.txt"]


def test_dense_newton_singular_row_after_condition_screen(monkeypatch):
    """A matrix whose condition estimate passes the screen but whose LU meets an exact zero pivot gives a
    NaN row, not a LinAlgError; the other rows keep their exact Newton step."""
    monkeypatch.setattr(core_newton, "_nonsingular", lambda J: np.ones(len(J), bool))
    J = np.array([[[2.0, 0.0], [0.0, 4.0]], [[0.0, 0.0], [0.0, 0.0]], [[1.0, 1.0], [0.0, 1.0]]])
    R = np.array([[2.0, 4.0], [1.0, 1.0], [3.0, 1.0]])
    step = core_newton._Dense(J).newton(R)
    np.testing.assert_array_equal(step[0], [-1.0, -1.0])
    assert np.isnan(step[1]).all()
    np.testing.assert_array_equal(step[2], [-2.0, -1.0])
