"""The frozen form of a model: :class:`System`, the vectors and expressions every other layer works on.

:meth:`lpre_sym.Model.system` validates a model and freezes it into a
:class:`System`. Everything derived from it (CasADi Functions, steppers,
plans, compiled libraries) is memoised on the System by the one memo rule of
:mod:`lpre_sym.core.memo`; an edited model freezes into a new System.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple

import casadi as ca
import numpy as np

from ..core.memo import memo
from ..errors import StructuralSingularityError, UnknownNameError, suggest

__all__ = ["System"]


def _vec(syms):
    return ca.vertcat(*syms) if syms else ca.SX(0, 1)


@dataclass(frozen=True)
class System:
    """A validated model in vector form (internal representation).

    The equations are

        dx/dt = f(x, z, u, p, d),   0 = g(x, z, u, p, d),   y = h(x, z, u, p, d),
        d_k(t) = e_k(x, z, u, p, d)(t − tau_k(p)),

    with ``d`` the delay symbols (e_k may use only earlier delays).
    """

    name: str
    x: Any
    z: Any
    u: Any
    p: Any
    d: Any
    f: Any
    g: Any
    y: Any
    e: Any
    tau: Any
    x_names: Tuple[str, ...]
    z_names: Tuple[str, ...]
    u_names: Tuple[str, ...]
    p_names: Tuple[str, ...]
    d_names: Tuple[str, ...]
    y_names: Tuple[str, ...]
    g_names: Tuple[str, ...]
    x0: np.ndarray
    z0: np.ndarray
    u0: np.ndarray
    p0: np.ndarray
    tau0: np.ndarray
    limits: Tuple[Tuple[int, float, float], ...]
    units: Dict[str, Optional[str]] = field(default_factory=dict)
    #: indices of the states that start at rest (approximant states) and their rest values, an
    #: expression of (x, z, u, p) (see :func:`lpre_sym.core.start.start_at_rest`)
    rest_index: Tuple[int, ...] = ()
    rest: Any = None

    @staticmethod
    def _build(m: Any) -> "System":
        V = m._vars
        xs = m.states
        zs = m.algebraics
        us = m.inputs
        ps = [n for n, v in V.items() if v.kind == "parameter"]
        ds = [d["name"] for d in m._delays]
        p = _vec([V[n].sym for n in ps])
        tau = _vec([d["tau"] for d in m._delays])
        p0 = np.array([V[n].value for n in ps], dtype=float)
        if ds:
            tau0 = np.array(ca.Function("tau", [p], [tau])(p0)).ravel() if ps else np.array(ca.DM(tau)).ravel()
        else:
            tau0 = np.zeros(0)
        idx = {n: i for i, n in enumerate(xs)}
        return System(
            name=m.name,
            x=_vec([V[n].sym for n in xs]), z=_vec([V[n].sym for n in zs]),
            u=_vec([V[n].sym for n in us]), p=p, d=_vec([V[n].sym for n in ds]),
            f=_vec([m._odes[n] for n in xs]), g=_vec([r for _, r in m._algs]),
            y=_vec(list(m._outputs.values())), e=_vec([d["expr"] for d in m._delays]), tau=tau,
            x_names=tuple(xs), z_names=tuple(zs), u_names=tuple(us), p_names=tuple(ps),
            d_names=tuple(ds), y_names=tuple(m._outputs), g_names=tuple(n for n, _ in m._algs),
            x0=np.array([V[n].value for n in xs], dtype=float),
            z0=np.array([V[n].value for n in zs], dtype=float),
            u0=np.array([V[n].value for n in us], dtype=float),
            p0=p0, tau0=tau0,
            limits=tuple((idx[n], lo, hi) for n, (lo, hi) in m._limits.items()),
            units={n: v.unit for n, v in V.items()},
            rest_index=tuple(idx[n] for n in m._rest if n in idx),
            rest=_vec([r for n, r in m._rest.items() if n in idx]),
        )

    # sizes
    @property
    def nx(self): return len(self.x_names)
    @property
    def nz(self): return len(self.z_names)
    @property
    def nu(self): return len(self.u_names)
    @property
    def np_(self): return len(self.p_names)
    @property
    def nd(self): return len(self.d_names)
    @property
    def ny(self): return len(self.y_names)

    def function(self, name: str = "F") -> ca.Function:
        """``F(x, z, u, p, d) -> (f, g, y, e)`` as a CasADi Function.

        Parameters
        ----------
        name : str, optional
            Name of the CasADi Function (default ``"F"``).
        """
        return ca.Function(name, [self.x, self.z, self.u, self.p, self.d], [self.f, self.g, self.y, self.e],
                           ["x", "z", "u", "p", "d"], ["f", "g", "y", "e"])

    def cached(self, key, build):
        """``build()`` once per System and ``key``: the one memo rule (:func:`lpre_sym.core.memo.memo`)
        with a table of its own for each key.

        Parameters
        ----------
        key : hashable
            The kind of value; it names the memo table.
        build : callable
            ``build()`` computes the value on the first call.
        """
        return memo(self, key, None, build)

    def delay_parameters(self):
        """For each delay k, the indices of the parameters its time τ_k depends on (frozensets,
        from the structure of τ(p); memoised)."""
        def build():
            out = [set() for _ in range(self.nd)]
            if self.nd and self.np_:
                S = ca.jacobian_sparsity(self.tau, self.p)
                for k, i in zip(S.row(), S.get_col()):
                    out[k].add(int(i))
            return tuple(frozenset(v) for v in out)
        return self.cached("delay_parameters", build)

    def undelayed_e(self):
        """The delayed expressions with earlier delays replaced by theirs: the value of each
        delay under a constant past, as an expression of (x, z, u, p)."""
        def build():
            e_sub = []
            for k in range(self.nd):  # e_k may use earlier delays only
                ek = self.e[k]
                if e_sub:
                    ek = ca.substitute(ek, self.d[:k], ca.vertcat(*e_sub))
                e_sub.append(ek)
            return ca.vertcat(*e_sub) if e_sub else ca.SX(0, 1)
        return self.cached("undelayed_e", build)

    def delay_values(self, x, z, u, p) -> np.ndarray:
        """Numeric value of every delay under a constant past at (x, z, u, p).

        Parameters
        ----------
        x, z, u, p : array_like
            Values of the states, algebraic variables, inputs and parameters, in declaration order.

        Returns
        -------
        numpy.ndarray
            One value per delay (empty when the model has none).
        """
        fn = self.cached("delay_values", lambda: ca.Function(
            "delay_values", [self.x, self.z, self.u, self.p], [self.undelayed_e()]))
        return np.array(fn(x, z, u, p)).ravel() if self.nd else np.zeros(0)

    def undelayed(self):
        """(f, g, y) with every delay symbol replaced by its expression (the steady-state identity)."""
        def build():
            exprs = [self.f, self.g, self.y]
            if self.nd:
                exprs = [ca.substitute(ex, self.d, self.undelayed_e()) for ex in exprs]
            return tuple(exprs)
        return self.cached("undelayed", build)

    def by_name(self, X, Z, Y, U, upto=None) -> Dict[str, np.ndarray]:
        """name -> trajectory from the (n, N) arrays of states, algebraic variables, outputs and
        inputs (rows in declaration order), the first ``upto`` columns.

        Parameters
        ----------
        X, Z, Y, U : numpy.ndarray
            Trajectories of the states, algebraic variables, outputs and inputs, one row per name.
        upto : int, optional
            Number of columns kept (default: all).
        """
        out = {}
        for names, arr in ((self.x_names, X), (self.z_names, Z), (self.y_names, Y), (self.u_names, U)):
            for i, n in enumerate(names):
                out[n] = arr[i, :upto]
        return out

    def index(self, name: str) -> Tuple[str, int]:
        """(kind, position) of a name among x, z, u, p, d, y.

        Parameters
        ----------
        name : str
            A variable, delay or output name of the model.

        Raises
        ------
        UnknownNameError
            If ``name`` is none of them.
        """
        for kind, names in (("x", self.x_names), ("z", self.z_names), ("u", self.u_names),
                            ("p", self.p_names), ("d", self.d_names), ("y", self.y_names)):
            if name in names:
                return kind, names.index(name)
        pool = self.x_names + self.z_names + self.u_names + self.p_names + self.y_names
        raise UnknownNameError(f"{name!r} is not a variable of model {self.name!r}" + suggest(name, pool))

    def fingerprint(self, *extra) -> str:
        """A hash of the equations, names and values (for caches of generated code).

        Parameters
        ----------
        *extra
            Further values (with a stable ``repr``) to include in the hash.

        Returns
        -------
        str
            The SHA-256 hex digest.
        """
        h = hashlib.sha256()
        fn = ca.Function("fp", [self.x, self.z, self.u, self.p, self.d], [self.f, self.g, self.y, self.e, ])
        h.update(fn.serialize().encode())
        h.update(ca.Function("fp_tau", [self.p], [self.tau]).serialize().encode())
        for arr in (self.x0, self.z0, self.u0, self.p0):
            h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
        h.update(repr((self.name, self.x_names, self.z_names, self.u_names, self.p_names, self.d_names,
                       self.y_names, self.limits, extra)).encode())
        return h.hexdigest()


def _check_structure(s: System):
    """Index-1 check: a perfect matching between algebraic equations and variables."""
    if s.nz == 0:
        return
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    sp = ca.jacobian_sparsity(s.g, s.z) if hasattr(ca, "jacobian_sparsity") else ca.jacobian(s.g, s.z).sparsity()
    rows, cols = sp.get_triplet()
    mat = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(s.nz, s.nz))
    match = maximum_bipartite_matching(mat, perm_type="column")  # match[eq] = var or -1
    if np.all(match >= 0):
        return
    eqs = [s.g_names[i] for i in np.flatnonzero(match < 0)]
    used = set(int(j) for j in match if j >= 0)
    var = [s.z_names[j] for j in range(s.nz) if j not in used]
    raise StructuralSingularityError(
        f"model {s.name!r}: the algebraic block is structurally singular (index above 1): "
        f"no equation determines {', '.join(repr(v) for v in var)}; equation(s) "
        f"{', '.join(repr(e) for e in eqs)} do not involve the remaining algebraic variables. "
        "Make each algebraic variable appear in its own equation, or turn a variable into a state")

