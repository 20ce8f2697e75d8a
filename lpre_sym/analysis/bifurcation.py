"""Defining systems of equilibria, Hopf and fold points, as CasADi Functions of the model's own graph.

Every function here is built once per frozen :class:`~lpre_sym.model.System` (memoised on it) from
the model's expressions with the parameter vector ``p`` an explicit symbol, so each Jacobian is exact
(automatic differentiation through the graph, delays that depend on parameters included).

With w = [x; z] the steady unknowns (delays are identities at a steady state) and n = n_x + n_z + n_d
the size of the augmented characteristic matrix of :class:`lpre_sym.DelayedLinearization`,

* **equilibrium**: F(w, p) = [f; g] (delays undelayed) with F_w and F_p;
* **characteristic matrix**: M(λ; w, p) = λ·[I_x] − J_0 − Σ_k J_k e^{−λτ_k(p)}, split into real and
  imaginary parts at λ = α + iβ, the blocks evaluated at the equilibrium w;
* **Hopf**: F = 0, M(iω) v = 0, c^H v = 1 (v = v_r + i v_i, c fixed), unknowns (w, p, ω, v_r, v_i):
  N + 2n + 2 equations;
* **fold / zero root**: F = 0, F_w v = 0, c·v = 1, unknowns (w, p, v): 2N + 1 equations;
* **zero root of a frozen equilibrium**: F_w v = 0, c·v = 1, unknowns (p, v) — for a trivial branch
  (the equilibrium does not move with the parameters, F_p = 0, as in a linear model), where the
  full fold system is singular because the equilibria are not isolated at the crossing;
* **sensitivity**: q = u^H M(λ) v for fixed left/right vectors u, v, and its gradient in (w, p, Re λ).

The Jacobians are returned with respect to the *whole* parameter vector; the callers select the
columns of the free parameters.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

__all__ = ["defining"]


def _dense(v):
    return np.asarray(ca.DM(v).full())


class Defining:
    """The defining Functions of one frozen system (get them with :func:`defining`)."""

    def __init__(self, s):
        self.system = s
        self.N = s.nx + s.nz
        self.n = s.nx + s.nz + s.nd

    # -- the graph pieces ------------------------------------------------------------------------
    @cached_property
    def _graph(self):
        s = self.system
        w = ca.vertcat(s.x, s.z)
        f, g, _ = s.undelayed()
        r = ca.vertcat(f, g)
        dsub = s.undelayed_e()

        def at_rest(ex):
            return ca.substitute(ex, s.d, dsub) if s.nd else ex
        blocks = {}
        for a, ex in (("f", s.f), ("g", s.g), ("e", s.e)):
            for b, v in (("x", s.x), ("z", s.z), ("d", s.d)):
                blocks[a + b] = at_rest(ca.jacobian(ex, v)) if ex.numel() and v.numel() else ca.SX(ex.numel(),
                                                                                                    v.numel())
        return w, r, blocks

    def _char(self, lr, li):
        """(M_r, M_i) at λ = lr + i·li as SX expressions of (w, u, p)."""
        s = self.system
        _, _, B = self._graph
        nx, nz, nd = s.nx, s.nz, s.nd
        n = self.n
        top = -ca.horzcat(ca.vertcat(B["fx"], B["gx"]), ca.vertcat(B["fz"], B["gz"]),
                          ca.vertcat(B["fd"], B["gd"]))
        Mr = ca.SX.zeros(n, n)
        Mi = ca.SX.zeros(n, n)
        if nx + nz:
            Mr[:nx + nz, :] = top
        for i in range(nx):
            Mr[i, i] += lr
            Mi[i, i] += li
        if nd:
            E = ca.horzcat(B["ex"], B["ez"], B["ed"])
            tau = s.tau
            for k in range(nd):
                mag = ca.exp(-lr * tau[k])
                cr, ci = mag * ca.cos(li * tau[k]), -mag * ca.sin(li * tau[k])   # e^{−λτ}
                Mr[nx + nz + k, :] = -cr * E[k, :]
                Mi[nx + nz + k, :] = -ci * E[k, :]
                Mr[nx + nz + k, nx + nz + k] += 1.0
        return Mr, Mi

    # -- Functions -------------------------------------------------------------------------------
    @cached_property
    def equilibrium(self) -> ca.Function:
        """(w, u, p) -> (F, F_w, F_p)."""
        s = self.system
        w, r, _ = self._graph
        return ca.Function("bif_eq", [w, s.u, s.p], [r, ca.jacobian(r, w), ca.jacobian(r, s.p)])

    @cached_property
    def char_matrix(self) -> ca.Function:
        """(w, u, p, Re λ, Im λ) -> (M_r, M_i)."""
        s = self.system
        w, _, _ = self._graph
        lr, li = ca.SX.sym("lr"), ca.SX.sym("li")
        Mr, Mi = self._char(lr, li)
        return ca.Function("bif_M", [w, s.u, s.p, lr, li], [Mr, Mi])

    @cached_property
    def hopf(self) -> ca.Function:
        """(w, u, p, ω, v_r, v_i, c_r, c_i) -> (G, dG/d[w; p; ω; v_r; v_i])."""
        s = self.system
        w, r, _ = self._graph
        n = self.n
        om = ca.SX.sym("omega")
        vr, vi, cr, ci = (ca.SX.sym(k, n) for k in ("vr", "vi", "cr", "ci"))
        Mr, Mi = self._char(ca.SX(0.0), om)
        G = ca.vertcat(r, ca.mtimes(Mr, vr) - ca.mtimes(Mi, vi), ca.mtimes(Mr, vi) + ca.mtimes(Mi, vr),
                       ca.dot(cr, vr) + ca.dot(ci, vi) - 1.0, ca.dot(cr, vi) - ca.dot(ci, vr))
        Y = ca.vertcat(w, s.p, om, vr, vi)
        return ca.Function("bif_hopf", [w, s.u, s.p, om, vr, vi, cr, ci], [G, ca.jacobian(G, Y)])

    @cached_property
    def fold(self) -> ca.Function:
        """(w, u, p, v, c) -> (G, dG/d[w; p; v]) of F = 0, F_w v = 0, c·v = 1."""
        s = self.system
        w, r, _ = self._graph
        v, c = ca.SX.sym("v", self.N), ca.SX.sym("c", self.N)
        G = ca.vertcat(r, ca.mtimes(ca.jacobian(r, w), v), ca.dot(c, v) - 1.0)
        Y = ca.vertcat(w, s.p, v)
        return ca.Function("bif_fold", [w, s.u, s.p, v, c], [G, ca.jacobian(G, Y)])

    @cached_property
    def frozen_zero(self) -> ca.Function:
        """(w, u, p, v, c) -> (G, dG/d[p; v]) of F_w v = 0, c·v = 1 at a frozen equilibrium w."""
        s = self.system
        w, r, _ = self._graph
        v, c = ca.SX.sym("v", self.N), ca.SX.sym("c", self.N)
        G = ca.vertcat(ca.mtimes(ca.jacobian(r, w), v), ca.dot(c, v) - 1.0)
        return ca.Function("bif_zero", [w, s.u, s.p, v, c], [G, ca.jacobian(G, ca.vertcat(s.p, v))])

    @cached_property
    def bilinear(self) -> ca.Function:
        """(w, u, p, Re λ, Im λ, u_r, u_i, v_r, v_i) -> (q_r, q_i, d[q_r; q_i]/d[w; p; Re λ]),
        q = u^H M(λ) v."""
        s = self.system
        w, _, _ = self._graph
        n = self.n
        lr, li = ca.SX.sym("lr"), ca.SX.sym("li")
        ur, ui, vr, vi = (ca.SX.sym(k, n) for k in ("ur", "ui", "vr", "vi"))
        Mr, Mi = self._char(lr, li)
        mvr = ca.mtimes(Mr, vr) - ca.mtimes(Mi, vi)
        mvi = ca.mtimes(Mr, vi) + ca.mtimes(Mi, vr)
        q = ca.vertcat(ca.dot(ur, mvr) + ca.dot(ui, mvi), ca.dot(ur, mvi) - ca.dot(ui, mvr))
        return ca.Function("bif_q", [w, s.u, s.p, lr, li, ur, ui, vr, vi],
                           [q, ca.jacobian(q, ca.vertcat(w, s.p, lr))])

    # -- numeric helpers -------------------------------------------------------------------------
    def F(self, w, u, p):
        """(F, F_w, F_p) as dense arrays."""
        r, Jw, Jp = self.equilibrium(w, u, p)
        return _dense(r).ravel(), _dense(Jw), _dense(Jp)

    def M(self, w, u, p, lam):
        """M(λ) as a complex array."""
        Mr, Mi = self.char_matrix(w, u, p, float(np.real(lam)), float(np.imag(lam)))
        return _dense(Mr) + 1j * _dense(Mi)


def defining(s) -> Defining:
    """The :class:`Defining` Functions of a frozen system, built once (memoised on the system)."""
    return s.cached("analysis.bifurcation", lambda: Defining(s))


def null_vectors(M):
    """(right, left, σ_min/σ_max): the singular vectors of the smallest singular value of M
    (M v ≈ 0, u^H M ≈ 0), each of unit norm."""
    U, S, Vh = np.linalg.svd(M)
    return Vh[-1].conj(), U[:, -1], float(S[-1] / S[0]) if S[0] > 0 else 0.0


# ---------------------------------------------------------------------------------------------------
# point types: unknown vectors packed for Newton and for the continuation driver
# ---------------------------------------------------------------------------------------------------

def newton_solve(fun, y, *, tol: float = 1e-12, max_iter: int = 40):
    """Newton on a square system ``fun(y) -> (G, J)``; (y, converged, |G|, iterations).

    Stops at a step ``|Δy|∞ ≤ tol·max(1, |y|∞)``; a singular Jacobian takes the least-squares
    (minimum-norm) step."""
    y = np.asarray(y, dtype=float).copy()
    res = np.inf
    for it in range(1, max_iter + 1):
        G, J = fun(y)
        res = float(np.linalg.norm(G))
        if not np.all(np.isfinite(G)) or not np.all(np.isfinite(J)):
            return y, False, np.inf, it
        try:
            dy = np.linalg.solve(J, -G)
        except np.linalg.LinAlgError:
            dy = np.linalg.lstsq(J, -G, rcond=None)[0]
        y = y + dy
        if np.max(np.abs(dy)) <= tol * max(1.0, float(np.max(np.abs(y)))):
            G, _ = fun(y)
            return y, True, float(np.linalg.norm(G)), it
    return y, False, res, max_iter


class EquilibriumSystem:
    """F(w, p) = 0 in the unknowns y = [w; p_free] (the other parameters fixed at ``p``)."""

    def __init__(self, D, u, p, free):
        self.D, self.u, self.p, self.free = D, np.asarray(u, float), np.asarray(p, float).copy(), list(free)
        self.N = D.N

    def params(self, y):
        p = self.p.copy()
        p[self.free] = y[self.N:self.N + len(self.free)]
        return p

    def state(self, y):
        return y[:self.N]

    def __call__(self, y):
        r, Jw, Jp = self.D.F(y[:self.N], self.u, self.params(y))
        return r, np.hstack([Jw, Jp[:, self.free]])


class HopfSystem:
    """The Hopf defining system in y = [w; p_free; ω; v_r; v_i], the normalisation c^H v = 1."""

    def __init__(self, D, u, p, free, c):
        self.D, self.u, self.p, self.free = D, np.asarray(u, float), np.asarray(p, float).copy(), list(free)
        self.N, self.n, self.k = D.N, D.n, len(self.free)
        c = np.asarray(c, complex)
        self.cr, self.ci = c.real.copy(), c.imag.copy()
        npar = D.system.np_
        N = self.N
        self.cols = (list(range(N)) + [N + i for i in self.free]
                     + list(range(N + npar, N + npar + 1 + 2 * self.n)))

    def pack(self, w, p, omega, v):
        v = np.asarray(v, complex)
        return np.concatenate([w, np.asarray(p, float)[self.free], [omega], v.real, v.imag])

    def params(self, y):
        p = self.p.copy()
        p[self.free] = y[self.N:self.N + self.k]
        return p

    def state(self, y):
        return y[:self.N]

    def omega(self, y):
        return float(y[self.N + self.k])

    def vector(self, y):
        o = self.N + self.k + 1
        return y[o:o + self.n] + 1j * y[o + self.n:o + 2 * self.n]

    def __call__(self, y):
        w, p, om, v = self.state(y), self.params(y), self.omega(y), self.vector(y)
        G, J = self.D.hopf(w, self.u, p, om, v.real, v.imag, self.cr, self.ci)
        return _dense(G).ravel(), _dense(J)[:, self.cols]


class ZeroSystem:
    """F = 0, F_w v = 0, c·v = 1 in y = [w; p_free; v] (a fold or a zero root); ``frozen=True``:
    F_w v = 0, c·v = 1 in y = [p_free; v] at the fixed equilibrium ``w`` (a trivial branch)."""

    def __init__(self, D, u, p, free, c, *, w=None):
        self.D, self.u, self.p, self.free = D, np.asarray(u, float), np.asarray(p, float).copy(), list(free)
        self.N, self.k = D.N, len(self.free)
        self.c = np.asarray(c, float)
        self.w = None if w is None else np.asarray(w, float).copy()
        npar = D.system.np_
        N = self.N
        if self.w is None:
            self.cols = list(range(N)) + [N + i for i in self.free] + list(range(N + npar, 2 * N + npar))
        else:
            self.cols = list(self.free) + list(range(npar, npar + N))

    @property
    def frozen(self):
        return self.w is not None

    def pack(self, w, p, v):
        head = [] if self.frozen else [w]
        return np.concatenate(head + [np.asarray(p, float)[self.free], np.asarray(v, float)])

    def _o(self):
        return 0 if self.frozen else self.N

    def params(self, y):
        p = self.p.copy()
        p[self.free] = y[self._o():self._o() + self.k]
        return p

    def state(self, y):
        return self.w if self.frozen else y[:self.N]

    def vector(self, y):
        return y[self._o() + self.k:]

    def __call__(self, y):
        w, p, v = self.state(y), self.params(y), self.vector(y)
        fn = self.D.frozen_zero if self.frozen else self.D.fold
        G, J = fn(w, self.u, p, v, self.c)
        return _dense(G).ravel(), _dense(J)[:, self.cols]


def trivial(D, w, u, p, free, tol: float = 1e-12) -> bool:
    """Whether the equilibrium w is one for every value of the free parameters nearby: F(w, p) = 0
    and F_p = 0 there (a linear model's origin), so a zero root is a branch of non-isolated equilibria."""
    r, Jw, Jp = D.F(w, u, p)
    scale = max(1.0, float(np.max(np.abs(Jw))) if Jw.size else 1.0)
    return bool(np.max(np.abs(r), initial=0.0) <= tol * scale and
                np.max(np.abs(Jp[:, list(free)]), initial=0.0) <= tol * scale)


def hopf_start(D, w, u, p, free, omega):
    """A Hopf system and its start vector at (w, p) from a guess of ω > 0."""
    v, _, _ = null_vectors(D.M(w, u, p, 1j * omega))
    H = HopfSystem(D, u, p, free, v)           # c = v: c^H v = 1 for the unit v
    return H, H.pack(w, p, omega, v)


def zero_start(D, w, u, p, free, *, frozen: bool):
    """A fold/zero system and its start vector at (w, p): v the null vector of F_w."""
    _, Jw, _ = D.F(w, u, p)
    v, _, _ = null_vectors(Jw)
    v = np.real(v * np.exp(-1j * np.angle(v[np.argmax(np.abs(v))])))
    v /= np.linalg.norm(v)
    Z = ZeroSystem(D, u, p, free, v, w=w if frozen else None)
    return Z, Z.pack(w, p, v)
