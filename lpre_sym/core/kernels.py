"""The CasADi Functions of a frozen system, built once and memoised on it.

* :func:`kernels` — the steady residual and its Jacobian, the linearisation
  blocks, the outputs, the delays; their ``map``\\ s are memoised on the
  kernel. :class:`ResidualKernel` is the picklable part (for executors): the
  residual Function as a ``serialize()`` string.
* :func:`consistent_z` — the algebraic variables of a point, by the core's
  Newton (:func:`lpre_sym.core.newton.newton`).
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, Dict, Tuple

import casadi as ca
import numpy as np

from ..errors import ConvergenceError
from .linalg import schur
from .memo import memo
from .newton import OK, failure_report, newton

__all__ = ["kernels", "Kernels", "ResidualKernel", "consistent_z"]


class ResidualKernel:
    """The steady residual r(w, u, p) = [f; g] (delays undelayed) and its Jacobian, picklable.

    ``evaluate(W, U, P)`` runs one mapped call over N points (zero-copy
    through ``Function.buffer()``); pickling ships ``Function.serialize()``
    and rebuilds the maps in the receiving process.
    """

    def __init__(self, F: ca.Function, nx: int, nz: int, n_threads: int = 1):
        self.F = F
        self.nx, self.nz = int(nx), int(nz)
        self.n_threads = int(n_threads)
        self._maps: Dict[Tuple[int, int], ca.Function] = {}

    @property
    def n(self) -> int:
        return self.nx + self.nz

    def __getstate__(self):
        state = {k: v for k, v in self.__dict__.items() if k not in ("F", "_maps")}
        state["F_serialized"] = self.F.serialize()
        return state

    def __setstate__(self, state):
        state = dict(state)
        self.F = ca.Function.deserialize(state.pop("F_serialized"))
        self.__dict__.update(state)
        self._maps = {}

    def evaluate(self, W, U, P):
        """Residuals (N, n) and Jacobians (N, n, n) at N points, one mapped call."""
        N, n = W.shape
        key = (N, self.n_threads)
        fm = self._maps.get(key)
        if fm is None:
            fm = self.F.map(N, "thread", self.n_threads) if self.n_threads > 1 and N > 1 else self.F.map(N)
            self._maps[key] = fm
        args = [np.ascontiguousarray(a, dtype=float) for a in (W, U, P)]
        R = np.empty((N, n))
        J = np.empty((N, n, n))
        buf, run = fm.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        buf.set_res(0, memoryview(R))
        buf.set_res(1, memoryview(J))
        run()
        return R, J.transpose(0, 2, 1)  # column-major blocks: J[k] holds J_k transposed


class Kernels:
    """The CasADi Functions of one frozen system (get them with :func:`kernels`), each built on first use."""

    def __init__(self, s):
        self.system = s
        #: the names of the residual's rows, for reports
        self.equations = [f"ODE of {n}" for n in s.x_names] + [f"equation {n}" for n in s.g_names]

    @cached_property
    def _residual(self):
        s = self.system
        f, g, y = s.undelayed()
        w = ca.vertcat(s.x, s.z)
        r = ca.vertcat(f, g)
        return w, r, ca.jacobian(r, w), y

    @cached_property
    def steady(self) -> ca.Function:
        """(w, u, p) -> (r, J sparse, y), delays at their constant-past values."""
        w, r, J, y = self._residual
        return ca.Function("steady_residual", [w, self.system.u, self.system.p], [r, J, y])

    @cached_property
    def steady_dense(self) -> ca.Function:
        """(w, u, p) -> (r, J) densified (for ``map`` and zero-copy buffers)."""
        w, r, J, _ = self._residual
        return ca.Function("steady_residual_dense", [w, self.system.u, self.system.p],
                           [ca.densify(r), ca.densify(J)])

    @cached_property
    def outputs(self) -> ca.Function:
        """(x, z, u, p, d) -> y."""
        s = self.system
        return ca.Function("y", [s.x, s.z, s.u, s.p, s.d], [s.y])

    @cached_property
    def blocks(self) -> ca.Function:
        """(x, z, u, p, d) -> the 16 blocks d{f,g,h,e}/d{x,z,u,d} (sparse)."""
        s = self.system
        return ca.Function("lin_jacobians", [s.x, s.z, s.u, s.p, s.d],
                           [ca.jacobian(ex, v) for ex in (s.f, s.g, s.y, s.e) for v in (s.x, s.z, s.u, s.d)])

    @cached_property
    def delayed(self) -> ca.Function:
        """(x, z, u, p, d) -> e, the delayed expressions."""
        s = self.system
        return ca.Function("e", [s.x, s.z, s.u, s.p, s.d], [s.e])

    @cached_property
    def delayed_at_rest(self) -> ca.Function:
        """(x, z, u, p) -> e under a constant past (each delay equal to its undelayed expression)."""
        s = self.system
        return ca.Function("e_undelayed", [s.x, s.z, s.u, s.p], [s.undelayed_e()])

    @cached_property
    def rest(self) -> ca.Function:
        """(x, z, u, p) -> the values at rest of the states that start at rest (approximant states)."""
        s = self.system
        return ca.Function("rest", [s.x, s.z, s.u, s.p], [s.rest if s.rest is not None else ca.SX(0, 1)])

    @cached_property
    def rest_uses_z(self) -> bool:
        """Whether a value at rest depends on the algebraic variables."""
        s = self.system
        return bool(s.nz and s.rest is not None and s.rest.numel() and ca.depends_on(s.rest, s.z))

    @cached_property
    def x_at_rest(self):
        """The states as an expression of (x, z, u, p) with those that start at rest (approximant states) at rest."""
        s = self.system
        x = ca.SX(s.x)
        for k, i in enumerate(s.rest_index):
            x[i] = s.rest[k]
        return x

    @cached_property
    def algebraic_at_rest(self) -> ca.Function:
        """(x, z, u, p) -> (g, dg/dz) at rest: every delay equal to its undelayed expression and the
        approximant states at rest (the start rule of :mod:`lpre_sym.core.start`)."""
        s = self.system
        g = s.undelayed()[1]
        if s.rest_index:
            g = ca.substitute(g, s.x, self.x_at_rest)
        return ca.Function("g_at_rest", [s.x, s.z, s.u, s.p], [g, ca.jacobian(g, s.z)])

    @cached_property
    def taus(self) -> ca.Function:
        """p -> tau."""
        return ca.Function("tau", [self.system.p], [self.system.tau])

    @cached_property
    def algebraic(self) -> ca.Function:
        """(x, z, u, p, d) -> (g, dg/dz) with the delays as arguments (consistent algebraic values)."""
        s = self.system
        return ca.Function("g_gz", [s.x, s.z, s.u, s.p, s.d], [s.g, ca.jacobian(s.g, s.z)])

    def state_matrix(self, x, z, u, p):
        """(A, ok): the undelayed model's state matrix f_x − f_z g_z⁻¹ g_x at one point (ok False where
        dg/dz is singular, A then NaN)."""
        s = self.system
        nx = s.nx
        _, J, _ = self.steady_sparse(np.concatenate([np.ravel(x), np.ravel(z)]), u, p)
        J = J.toarray()
        return schur(J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], J[nx:, nx:])

    def mapped(self, name: str, N: int) -> ca.Function:
        """``getattr(self, name).map(N)``, built once."""
        return memo(self, "maps", (name, int(N)), lambda: getattr(self, name).map(int(N)))

    def residual_kernel(self, n_threads: int = 1) -> ResidualKernel:
        return ResidualKernel(self.steady_dense, self.system.nx, self.system.nz, n_threads)

    def steady_sparse(self, w, u, p):
        """(r, J as scipy CSC, y) at one point."""
        r, J, y = self.steady(w, u, p)
        return np.asarray(r.full()).ravel(), J.sparse().tocsc(), np.asarray(y.full()).ravel()

    def block_values(self, x, z, u, p, d, *, sparse: bool = False) -> Dict[str, Any]:
        """The Jacobian blocks by key ``"fx"``, ``"gz"``, … (dense arrays, or scipy CSC)."""
        keys = [f"{a}{b}" for a in "fghe" for b in "xzud"]
        vals = self.blocks(x, z, u, p, d)
        if sparse:
            return {k: v.sparse().tocsc() for k, v in zip(keys, vals)}
        return {k: np.asarray(v.full()) for k, v in zip(keys, vals)}


def kernels(s) -> Kernels:
    """The :class:`Kernels` of a frozen system, built once (memoised on the system)."""
    return s.cached("core.kernels", lambda: Kernels(s))


def consistent_z(s, x, z_guess, u, p, d=None, *, at_rest: bool = False, tol: float = 1e-10,
                 max_iter: int = 50) -> np.ndarray:
    """Solve g(x, z, u, p, d) = 0 for z with :func:`newton` (the delays ``d`` given, default 0).

    ``at_rest=True``: the algebraic values of a constant past instead, every delay equal to its
    undelayed expression and the approximant states at rest (``d`` is not used): the start rule of
    :mod:`lpre_sym.core.start`.

    Raises
    ------
    ConvergenceError
        Naming the worst equations.

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> m = Model("a"); x = m.state("x", 2.0); z = m.algebraic("z", 1.0)
    >>> m.ode(x, -z); m.alg(z**2 - x)
    >>> consistent_z(m.system(), [2.0], [1.0], [], []).round(6).tolist()
    [1.414214]
    """

    z = np.asarray(z_guess, dtype=float).ravel().copy()
    if s.nz == 0:
        return z
    d = np.zeros(s.nd) if d is None else np.asarray(d, dtype=float).ravel()
    G = kernels(s).algebraic_at_rest if at_rest else kernels(s).algebraic
    extra = () if at_rest else (d,)

    def evaluate(Z, rows):
        out = [G(x, zk, u, p, *extra) for zk in Z]
        return (np.stack([np.asarray(r.full()).ravel() for r, _ in out]),
                np.stack([np.asarray(J.full()) for _, J in out]))

    res = newton(evaluate, z[None], tol=tol, max_iter=max_iter)
    if res.status[0] != OK:
        names = [f"equation {n!r}" for n in s.g_names]
        raise ConvergenceError(f"model {s.name!r}: the algebraic equations have no solution near the start values "
                               f"(worst: {failure_report(names, res.scaled[0], res.R[0], k=2)}); give better start "
                               "values of the algebraic variables")
    return res.W[0]

