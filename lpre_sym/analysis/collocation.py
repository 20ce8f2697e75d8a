"""Orthogonal collocation of periodic orbits of delay models (the discretisation of DDE-BIFTOOL's ``psol``).

One period is scaled to s = t/T in [0, 1) and cut into ``N`` mesh intervals. On each interval:

* the states are a polynomial of degree ``m`` through ``m + 1`` equidistant nodes (continuous across the
  mesh, periodic: node ``N·m`` is node 0);
* the algebraic variables are a polynomial of degree ``m − 1`` through the ``m`` Gauss–Legendre points
  (discontinuous across the mesh: a continuous algebraic profile with Gauss collocation propagates its
  error by the factor R(∞) = (−1)^m and makes the periodic problem singular for even m·N);
* the equations hold at the ``m`` Gauss–Legendre points: x'(s) = T f(x, z, u, p, d), 0 = g(x, z, u, p, d),
  with every delay d_k(s) = e_k(·)(s − τ_k/T) evaluated on the orbit itself, wrapped by periodicity.

The delayed point s − τ/T moves with T (and with τ(p)): its mesh interval is chosen from the current
numeric values and the Lagrange basis there is a CasADi expression of T and p, exact while the point stays
in its interval. The residual is one CasADi graph per choice of intervals (memoised on the frozen system),
its Jacobian exact and sparse. The same graph with the past (s < 0) as independent unknowns gives the
discretised monodromy of the linearised problem (:mod:`lpre_sym.analysis.floquet`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..core.kernels import kernels
from ..errors import ConvergenceError
from ..results.orbit import evaluate_profile, lagrange

__all__ = ["Mesh", "Collocation", "lagrange"]


def lagrange_derivative(nodes, xi):
    """d/dxi of the Lagrange basis through ``nodes`` at the numeric points ``xi`` (list of arrays)."""
    xi = np.asarray(xi, dtype=float)
    out = []
    for a, na in enumerate(nodes):
        total = np.zeros_like(xi)
        for c, nc in enumerate(nodes):
            if c == a:
                continue
            term = np.full_like(xi, 1.0 / (na - nc))
            for b, nb in enumerate(nodes):
                if b not in (a, c):
                    term = term * (xi - nb) / (na - nb)
            total = total + term
        out.append(total)
    return out


@dataclass(frozen=True)
class Mesh:
    """The mesh of one period: ``N`` intervals on [0, 1] (``nodes``, N + 1 values) and the degree ``m``."""

    nodes: np.ndarray
    m: int

    @property
    def N(self) -> int:
        return len(self.nodes) - 1

    @property
    def h(self) -> np.ndarray:
        return np.diff(self.nodes)

    @property
    def xi(self) -> np.ndarray:
        """The representation nodes on [0, 1] (equidistant)."""
        return np.linspace(0.0, 1.0, self.m + 1)

    @property
    def gauss(self):
        """(points, weights) of Gauss–Legendre on [0, 1]."""
        c, w = np.polynomial.legendre.leggauss(self.m)
        return (c + 1) / 2, w / 2

    @property
    def n_points(self) -> int:
        """Collocation points (= distinct state nodes of one period)."""
        return self.N * self.m

    def node_times(self) -> np.ndarray:
        """s of the state nodes j = 0 .. N·m (the last is 1)."""
        s = (self.nodes[:-1, None] + self.xi[None, :-1] * self.h[:, None]).ravel()
        return np.append(s, 1.0)

    def colloc_times(self) -> np.ndarray:
        c, _ = self.gauss
        return (self.nodes[:-1, None] + c[None, :] * self.h[:, None]).ravel()

    def locate(self, s):
        """(interval I (any integer, periodic), ξ in [0, 1]) of the points s."""
        s = np.asarray(s, dtype=float)
        fl = np.floor(s)
        i = np.clip(np.searchsorted(self.nodes, s - fl, side="right") - 1, 0, self.N - 1)
        base = fl + self.nodes[i]
        return (fl.astype(int) * self.N + i), base, i

    def evaluate(self, Y, Z, s):
        """States (nx, len(s)) and algebraic variables (nz, len(s)) of a profile at the points s (periodic)."""
        return evaluate_profile(self.nodes, self.m, Y, Z, s)

    def adapted(self, Y, N=None):
        """A mesh with the same degree whose intervals equidistribute the m-th derivative of the states
        (the monitor h·|x^(m)|^(1/m) of DDE-BIFTOOL's ``auto_mesh``)."""
        N = self.N if N is None else int(N)
        m = self.m
        # the m-th derivative of the degree-m polynomial on each interval: a constant per interval
        w = np.array([math.factorial(m) / np.prod([(l - q) / m for q in range(m + 1) if q != l])
                      for l in range(m + 1)])
        cols = np.arange(self.N)[:, None] * m + np.arange(m + 1)[None, :]
        dm = np.abs(np.einsum("nil,l->ni", Y[:, cols % self.n_points], w)).max(axis=0) / self.h ** m
        dm = np.maximum(dm, 1e-3 * dm.max() + 1e-300)
        dens = dm ** (1.0 / m)
        cum = np.concatenate([[0.0], np.cumsum(dens * self.h)])
        cum /= cum[-1]
        new = np.interp(np.linspace(0, 1, N + 1), cum, self.nodes)
        new[0], new[-1] = 0.0, 1.0
        return Mesh(new, m)


def uniform_mesh(N: int, m: int) -> Mesh:
    return Mesh(np.linspace(0.0, 1.0, int(N) + 1), int(m))


class Collocation:
    """The collocation equations of one frozen system on one mesh (inputs held at ``u``).

    Unknowns of one orbit: ``v = [vec(Y); vec(Z); T]`` with Y (nx, N·m) the state nodes and Z (nz, N·m)
    the algebraic values at the collocation points (column-major vec).
    """

    def __init__(self, s, mesh: Mesh, u=None):
        self.s = s
        self.mesh = mesh
        self.u = np.asarray(s.u0 if u is None else u, dtype=float)
        self.nx, self.nz, self.nd = s.nx, s.nz, s.nd
        m = mesh.m
        c, _ = mesh.gauss
        Lc = np.array(lagrange(mesh.xi, c)).T            # (m, m+1)
        Dc = np.array(lagrange_derivative(mesh.xi, c)).T  # (m, m+1)
        self._Lc, self._Dc = Lc, Dc
        self._deps = [[j for j in range(k) if ca.depends_on(s.e[k], s.d[j])] for k in range(s.nd)]
        self._cache: dict = {}
        self._taus_fn = kernels(s).taus
        N, Nc = mesh.N, mesh.n_points
        # collocation values and derivatives from the state nodes j = 0 .. Nc (extended index j - jlo later)
        rows, cols, vals, dvals = [], [], [], []
        for i in range(N):
            for a in range(m):
                for l in range(m + 1):
                    rows.append(i * m + a)
                    cols.append(i * m + l)
                    vals.append(Lc[a, l])
                    dvals.append(Dc[a, l] / mesh.h[i])
        self._P = (np.array(rows), np.array(cols), np.array(vals), np.array(dvals))
        self.n_unknowns = (self.nx + self.nz) * Nc + 1

    # -- layout ----------------------------------------------------------------
    def split(self, v):
        nx, nz, Nc = self.nx, self.nz, self.mesh.n_points
        Y = np.asarray(v[:nx * Nc]).reshape(Nc, nx).T
        Z = np.asarray(v[nx * Nc:(nx + nz) * Nc]).reshape(Nc, nz).T
        return Y, Z, float(v[-1])

    @staticmethod
    def join(Y, Z, T):
        return np.concatenate([Y.T.ravel(), Z.T.ravel(), [T]])

    def taus(self, p):
        if not self.nd:
            return np.zeros(0)
        return np.asarray(self._taus_fn(p).full()).ravel()

    # -- the delayed points ----------------------------------------------------
    def _pattern(self, T, p):
        """The intervals of every delayed point (recursively for delays of delays): a hashable key and the
        earliest interval reached."""
        taus = self.taus(p)
        found = []

        def walk(k, S):
            Sd = S - taus[k] / T
            I, _, _ = self.mesh.locate(Sd)
            found.append(I)
            for j in self._deps[k]:
                walk(j, Sd)
        S = self.mesh.colloc_times()
        for k in range(self.nd):
            walk(k, S)
        Imin = min(0, min((int(I.min()) for I in found), default=0))
        key = (Imin,) + tuple(I.tobytes() for I in found)
        return key, Imin

    def _graph(self, T, p):
        """The residual Function of the extended problem for the intervals at (T, p), memoised."""
        key, Imin = self._pattern(T, p)
        g = self._cache.get(key)
        if g is None:
            if len(self._cache) > 64:
                self._cache.clear()
            g = self._build(T, p, Imin)
            self._cache[key] = g
        return g

    def _build(self, T0, p0, Imin):
        s, mesh = self.s, self.mesh
        nx, nz, nd, m, N, Nc = self.nx, self.nz, self.nd, mesh.m, mesh.N, mesh.n_points
        jlo = Imin * m
        nX = Nc - jlo + 1          # state nodes jlo .. Nc
        nZ = (N - Imin) * m        # algebraic values of intervals Imin .. N-1
        Xe = ca.SX.sym("Xe", nx, nX)
        Ze = ca.SX.sym("Ze", nz, nZ)
        T = ca.SX.sym("T")
        P = ca.SX.sym("p", s.np_)
        U = ca.DM(self.u)
        tau_sym = ca.substitute(s.tau, s.p, P) if s.nd else ca.SX(0, 1)
        taus0 = self.taus(p0)
        c, _ = mesh.gauss
        E = ca.Function("e", [s.x, s.z, s.u, s.p, s.d], [s.e]) if nd else None

        def interp(Snum, Ssym):
            I, base, i = mesh.locate(Snum)
            xi = (Ssym - ca.DM(base).T) / ca.DM(mesh.h[i]).T
            X = 0
            for l, L in enumerate(lagrange(mesh.xi, xi)):
                X = X + Xe[:, (I * m + l - jlo).tolist()] * ca.repmat(L, nx, 1)
            Zv = ca.SX(nz, len(Snum))
            if nz:
                Zv = 0
                for l, L in enumerate(lagrange(c, xi)):
                    Zv = Zv + Ze[:, ((I - Imin) * m + l).tolist()] * ca.repmat(L, nz, 1)
            return X, Zv

        def delayed(k, Snum, Ssym):
            Sd_num = Snum - taus0[k] / T0
            Sd_sym = Ssym - tau_sym[k] / T
            X, Zv = interp(Sd_num, Sd_sym)
            L = len(Snum)
            D = ca.SX(nd, L)
            for j in self._deps[k]:
                D[j, :] = delayed(j, Sd_num, Sd_sym)
            return E.map(L)(X, Zv, ca.repmat(U, 1, L), ca.repmat(P, 1, L), D)[k, :]

        rows, cols, vals, dvals = self._P
        Pv = ca.DM(sp.csc_matrix((vals, (cols - jlo, rows)), shape=(nX, Nc)))
        Pd = ca.DM(sp.csc_matrix((dvals, (cols - jlo, rows)), shape=(nX, Nc)))
        Xc = ca.mtimes(Xe, Pv)
        Xdot = ca.mtimes(Xe, Pd)
        Zc = Ze[:, list(range(-Imin * m, -Imin * m + Nc))] if nz else ca.SX(0, Nc)
        Sc = mesh.colloc_times()
        D = ca.SX(nd, Nc)
        for k in range(nd):
            D[k, :] = delayed(k, Sc, ca.DM(Sc).T)
        FG = ca.Function("fg", [s.x, s.z, s.u, s.p, s.d], [s.f, s.g]).map(Nc)
        Fv, Gv = FG(Xc, Zc, ca.repmat(U, 1, Nc), ca.repmat(P, 1, Nc), D)
        R = ca.vertcat(ca.vec(Xdot - T * Fv), ca.vec(Gv)) if nz else ca.vec(Xdot - T * Fv)
        # R ordered: all state equations (column-major over points), then all algebraic equations
        ext = ca.Function("colloc_ext", [Xe, Ze, T, P], [R])
        # the periodic problem: the extended columns are the period's own, wrapped
        Y = ca.SX.sym("Y", nx, Nc)
        Zp = ca.SX.sym("Z", nz, Nc)
        Xw = Y[:, [(j % Nc) for j in range(jlo, Nc + 1)]]
        Zw = Zp[:, [((I % N) * m + l) for I in range(Imin, N) for l in range(m)]] if nz else ca.SX(0, 0)
        Rp = ext(Xw, Zw if nz else ca.SX(0, nZ), T, P)
        # the phase row (linear in the profile) is added in Python: a dense row and the dense T column
        # would spoil the colouring of the sparse Jacobian
        yz = ca.vertcat(ca.vec(Y), ca.vec(Zp))
        periodic = ca.Function("colloc_periodic", [yz, T, P],
                               [Rp, ca.jacobian(Rp, yz), ca.jacobian(Rp, T), ca.jacobian(Rp, P)])
        value = ca.Function("colloc_value", [yz, T, P], [Rp])
        return {"periodic": periodic, "value": value, "ext": ext, "Imin": Imin, "jlo": jlo, "nX": nX, "nZ": nZ,
                "Pv": Pv, "Pd": Pd}

    # -- evaluation ------------------------------------------------------------
    def phase_data(self, Yref, Tref=None):
        """(ref, dref) of the integral phase condition ∫ <x(s) − x_ref(s), x_ref'(s)> ds = 0 against ``Yref``."""
        mesh = self.mesh
        rows, cols, vals, dvals = self._P
        Nc = mesh.n_points
        Pv = sp.csc_matrix((vals, (cols % Nc, rows)), shape=(Nc, Nc))
        Pd = sp.csc_matrix((dvals, (cols % Nc, rows)), shape=(Nc, Nc))
        _, w = mesh.gauss
        wq = (w[None, :] * mesh.h[:, None]).ravel()
        ref = np.asarray(Yref @ Pv)
        dref = np.asarray(Yref @ Pd) * wq[None, :]
        scale = max(float(np.sum(dref * np.asarray(Yref @ Pd))), 1e-300)
        return ref, dref / np.sqrt(scale)

    def residual(self, v, p, ref, dref, value_only: bool = False):
        """(r, J_v scipy CSC, J_p dense) of the periodic problem at v (``dref`` from :meth:`phase_data`);
        only r with ``value_only``."""
        Y, _, T = self.split(v)
        g = self._graph(T, p)
        phase = float(np.sum((np.asarray(Y @ self._periodic_values()) - ref) * dref))
        if value_only:
            return np.append(np.asarray(g["value"](v[:-1], T, p).full()).ravel(), phase)
        R, Jyz, JT, Jp = g["periodic"](v[:-1], T, p)
        row = self._phase_row(dref)
        nyz = len(v) - 1
        r = np.append(np.asarray(R.full()).ravel(), phase)
        J = sp.bmat([[Jyz.sparse(), sp.csc_matrix(np.asarray(JT.full()))],
                     [sp.csr_matrix((row, (np.zeros(len(row), int), np.arange(len(row)))), shape=(1, nyz)), None]],
                    format="csc")
        Jp = np.vstack([np.asarray(Jp.full()).reshape(len(r) - 1, -1), np.zeros((1, self.s.np_))])
        return r, J, Jp

    def _periodic_values(self):
        """The (Nc, Nc) matrix taking the state nodes of one period to the values at the collocation points."""
        if not hasattr(self, "_Pv_per"):
            rows, cols, vals, _ = self._P
            Nc = self.mesh.n_points
            self._Pv_per = sp.csc_matrix((vals, (cols % Nc, rows)), shape=(Nc, Nc))
        return self._Pv_per

    def _phase_row(self, dref):
        """d phase / d[vec(Y); vec(Z)]: the phase condition is linear in the state nodes."""
        G = np.asarray(dref @ self._periodic_values().T)       # (nx, Nc)
        return np.concatenate([G.T.ravel(), np.zeros(self.nz * self.mesh.n_points)])

    def newton(self, v, p, ref, dref, *, param=None, constraint=None, tol=1e-10, max_iter=30, who="periodic_orbit"):
        """Newton's method on the periodic problem.

        ``param``: index of a parameter solved for too, with the extra equation
        ``constraint = (cv, cq, rhs)``: ``cv·v + cq·p[param] = rhs``.
        Returns (v, p, iterations, residual).
        """
        v = np.asarray(v, dtype=float).copy()
        p = np.asarray(p, dtype=float).copy()
        last = np.inf
        for it in range(1, max_iter + 1):
            r, J, _ = self._system(v, p, ref, dref, param, constraint)
            if not np.all(np.isfinite(r)):
                raise ConvergenceError(f"{who}: the collocation equations of model {self.s.name!r} are not finite "
                                       "at the current orbit; give a better start (guess, period) or a finer mesh")
            try:
                step = spla.spsolve(J, -r) if sp.issparse(J) else np.linalg.solve(J, -r)
            except (RuntimeError, np.linalg.LinAlgError):
                step = np.full(len(r), np.nan)
            if not np.all(np.isfinite(step)):
                raise ConvergenceError(f"{who}: the collocation Jacobian of model {self.s.name!r} is singular "
                                       f"(iteration {it}); the start may be an equilibrium (amplitude zero) or "
                                       "at a fold of orbits: give a larger-amplitude guess or another parameter value")
            if np.max(np.abs(step)) <= tol * (1 + np.max(np.abs(v))):   # converged: the last, tiny step
                v, p = self._apply(v, p, step, param)
                return v, p, it, float(np.max(np.abs(r)))
            lam = 1.0
            nr = np.linalg.norm(r)
            for _ in range(8):
                v_new, p_new = self._apply(v, p, step * lam, param)
                if v_new[-1] <= 0.05 * v[-1]:
                    lam /= 2
                    continue
                r_new = self._system(v_new, p_new, ref, dref, param, constraint, value_only=True)
                if np.all(np.isfinite(r_new)) and (np.linalg.norm(r_new) <= (1 - 1e-4 * lam) * nr or nr < 1e-12):
                    break
                lam /= 2
            v, p = v_new, p_new
            size = np.max(np.abs(step)) * lam
            Y = self.split(v)[0]
            if np.max(Y.max(axis=1) - Y.min(axis=1)) <= 1e-7 * (1 + np.max(np.abs(Y))):
                raise ConvergenceError(f"{who}: Newton's method on model {self.s.name!r} went to the equilibrium "
                                       "(an orbit of zero amplitude), not to a periodic orbit; start nearer the orbit "
                                       "(a larger amplitude, another period or parameter value)")
            if v[-1] <= 0:
                raise ConvergenceError(f"{who}: the period of the orbit of model {self.s.name!r} went to "
                                       f"{v[-1]:.3g} during Newton's method; give a better period or guess")
            if size <= tol * (1 + np.max(np.abs(v))) and lam == 1.0:
                rr = np.max(np.abs(r_new)) if np.all(np.isfinite(r_new)) else np.inf
                return v, p, it, float(rr)
            last = size
        raise ConvergenceError(f"{who}: Newton's method on the collocation equations of model {self.s.name!r} did "
                               f"not converge in {max_iter} iterations (last step {last:.2e}); give a better "
                               "guess or period, a parameter value nearer a known orbit, or a finer mesh")

    def settle_algebraics(self, v, p, ref, dref, *, iters: int = 20, tol: float = 1e-12):
        """The algebraic values made consistent with the states of ``v`` (Newton on the algebraic
        collocation equations alone, states and period held): a start whose algebraic part is a guess."""
        if not self.nz:
            return v
        nx, Nc = self.nx, self.mesh.n_points
        rows = slice(nx * Nc, (nx + self.nz) * Nc)
        v = np.asarray(v, dtype=float).copy()
        for _ in range(iters):
            r, J, _ = self.residual(v, p, ref, dref)
            rz = r[rows]
            if not np.all(np.isfinite(rz)):
                break
            try:
                step = spla.spsolve(J[rows, rows].tocsc(), -rz)
            except RuntimeError:
                break
            if not np.all(np.isfinite(step)):
                break
            v[rows] += step
            if np.max(np.abs(step)) <= tol * (1 + np.max(np.abs(v[rows]))):
                break
        return v

    def _apply(self, v, p, step, param):
        n = len(v)
        v2 = v + step[:n]
        p2 = p.copy()
        if param is not None:
            p2[param] += step[n]
        return v2, p2

    def _system(self, v, p, ref, dref, param, constraint, value_only=False):
        if value_only:
            r = self.residual(v, p, ref, dref, value_only=True)
            if param is None:
                return r
            cv, cq, rhs = constraint
            return np.append(r, float(cv @ v + cq * p[param] - rhs))
        r, Jv, Jp = self.residual(v, p, ref, dref)
        if param is None:
            return r, Jv, Jp
        cv, cq, rhs = constraint
        r = np.append(r, float(cv @ v + cq * p[param] - rhs))
        J = sp.bmat([[Jv, sp.csc_matrix(Jp[:, [param]])], [sp.csr_matrix(cv[None, :]), sp.csc_matrix([[cq]])]], format="csc")
        return r, J, Jp

    def extended_jacobian(self, v, p):
        """(J, graph) of the collocation residual with respect to the extended columns [vec(Xe); vec(Ze)]
        at the periodic profile v (the past wrapped from the period)."""
        Y, Z, T = self.split(v)
        g = self._graph(T, p)
        m, N, Nc, Imin = self.mesh.m, self.mesh.N, self.mesh.n_points, g["Imin"]
        Xw = Y[:, [(j % Nc) for j in range(g["jlo"], Nc + 1)]]
        Zw = Z[:, [((I % N) * m + l) for I in range(Imin, N) for l in range(m)]] if self.nz else np.zeros((0, g["nZ"]))
        Jf = g.get("ext_jac")
        if Jf is None:
            Xs = ca.SX.sym("X", self.nx, g["nX"])
            Zs = ca.SX.sym("Z", self.nz, g["nZ"])
            Tsym = ca.SX.sym("T")
            Psym = ca.SX.sym("P", self.s.np_)
            R = g["ext"](Xs, Zs, Tsym, Psym)
            Jf = ca.Function("colloc_ext_jac", [Xs, Zs, Tsym, Psym],
                             [ca.jacobian(R, ca.vertcat(ca.vec(Xs), ca.vec(Zs)))])
            g["ext_jac"] = Jf
        return Jf(Xw, Zw, T, p).sparse().tocsc(), g
