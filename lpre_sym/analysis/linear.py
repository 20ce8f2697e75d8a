"""Linearisation, linear models, modes and frequency responses.

Two linear forms of a model at an operating point:

* :class:`LinearModel` — ``dx = A x + B u, y = C x + D u`` of a model with
  no delays, the algebraic variables eliminated by the index-1 Schur
  complement (``linearize``).
* :class:`DelayedLinearization` — the linearised delay system kept exact:
  with w = [δx; δz; δd] its characteristic matrix is

      M(s) = [[sI − f_x, −f_z, −f_d],
              [−g_x,     −g_z, −g_d],
              [−E(s)e_x, −E(s)e_z, I − E(s)e_d]],   E(s) = diag(e^{−sτ_k}),

  whose determinant vanishes exactly at the roots of the delay system (the
  delay rows only define δd, so the determinant equals that of the reduced
  det(sE − J₀ − Σ J_k e^{−sτ_k})). Delays of algebraic variables, of
  inputs and of other delays need nothing special in this form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Mapping, Optional

import numpy as np
import scipy.sparse as sp

from ..core.kernels import consistent_z, kernels
from ..core.linalg import COND_MAX, index1_condition, schur, transfer_matrix
from ..core.memo import memo
from ..core.spectral import eliminate_sparse
from ..core.start import start_at_rest
from ..core.newton import newton_dense_or_sparse
from ..core.validate import check_bool
from ..errors import DelayError, ModelError, ConvergenceError, SpectrumError, suggest, warn
from ..model import System, as_system
from ..results.modes import DENSE_EIG_MAX, Mode, modes
from ..results.operating_point import OperatingPoint
from .steady import _value, steady_state

__all__ = ["linearize", "LinearModel", "delayed_linearization", "DelayedLinearization",
           "check_index1", "SPARSE_MIN_STATES", "DENSE_EIG_MAX"]

#: ``linearize(sparse=None)`` keeps A, B, C, D sparse from this many states (x + z) on: measured on the line
#: of ``benchmarks/bench_core.py`` (``python -m benchmarks codegen`` prints both paths), the sparse
#: elimination is as fast as the dense one at a few hundred unknowns and the dense one grows as n² (memory)
#: to n³ (the Schur complement's solve) above.
SPARSE_MIN_STATES = 400


def _check_foreign_op(s: System, op: OperatingPoint) -> None:
    """Refuse a steady state computed for another model.

    A point of another :class:`System` is taken by name only when it is a
    point of the same equations' parameters and inputs: the same parameter
    names with the same values (a model with other parameter values is a
    different point, even with the same names), the same input names, the
    same algebraic variables, and states of which one set contains the other
    (an approximated model adds approximant states, solved for here).
    """
    o = op.system
    why = None
    if set(o.p_names) != set(s.p_names):
        why = "other parameters"
    elif set(o.u_names) != set(s.u_names):
        why = "other inputs"
    elif set(o.z_names) != set(s.z_names):
        why = "other algebraic variables"
    elif not (set(o.x_names) <= set(s.x_names) or set(s.x_names) <= set(o.x_names)):
        why = "other states"
    else:
        mine = dict(zip(s.p_names, np.asarray(s.p0, dtype=float)))
        diff = [n for n, v in zip(o.p_names, np.asarray(op.p, dtype=float))
                if not (v == mine[n] or abs(v - mine[n]) <= 1e-12 * max(abs(v), abs(mine[n])))]
        if diff:
            why = "other parameter values (" + ", ".join(
                f"{n} = {op.values[n]:.6g} there, {mine[n]:.6g} here" for n in diff[:4]) + ")"
    if why:
        raise ModelError(f"op is a steady state of model {o.name!r}, which has {why} than model {s.name!r}: "
                         f"its values would be used for the wrong model; compute steady_state({s.name}) "
                         "(or pass op as a dict of values by name)")


def _as_op(model_system: System, op, inputs=None) -> OperatingPoint:
    """The one operating-point resolution of the analyses (see :func:`linearize`'s ``op``)."""
    s = model_system
    if op is None:
        return steady_state(s, inputs=inputs)
    if isinstance(op, OperatingPoint):
        if op.system is s:
            return op
        _check_foreign_op(s, op)
        # an operating point of a related model (e.g. before approximation): take values by name
        op = op.as_dict()
    if isinstance(op, Mapping):
        return _op_from_values(s, dict(op), inputs)
    raise ModelError(f"op must be an OperatingPoint, a dict of values by name or None, got {type(op).__name__}")


def _op_from_values(s: System, vals: dict, inputs) -> OperatingPoint:
    """A dict of values as an operating point: complete (every state but the approximants') it is used
    as given, the approximant states at rest and missing algebraic variables solved; partial it is the
    guess of a steady-state solve."""
    for n, v in (inputs or {}).items():
        if n in vals and _value(vals[n], f"op[{n!r}]") != _value(v, f"inputs[{n!r}]"):
            raise ModelError(f"input {n!r} is {vals[n]!r} in op and {v!r} in inputs; give it once")
        vals.setdefault(n, v)

    def pick(names, default):
        arr = default.copy()
        for i, n in enumerate(names):
            if n in vals:
                arr[i] = _value(vals[n], f"op[{n!r}]")
        return arr
    x, z, u, p = pick(s.x_names, s.x0), pick(s.z_names, s.z0), pick(s.u_names, s.u0), pick(s.p_names, s.p0)
    at_rest = {s.x_names[i] for i in s.rest_index}
    if any(n not in vals and n not in at_rest for n in s.x_names):   # a partial point: a Newton guess
        guess = {n: x[i] for i, n in enumerate(s.x_names) if n in vals}
        guess.update({n: z[i] for i, n in enumerate(s.z_names) if n in vals})
        return steady_state(s, inputs={n: u[i] for i, n in enumerate(s.u_names)}, guess=guess)
    x, z_rest = start_at_rest(s, x, z, u, p, given=vals)
    if any(n not in vals for n in s.z_names):
        z = consistent_z(s, x, z_rest, u, p, s.delay_values(x, z_rest, u, p))
    d = s.delay_values(x, z, u, p)
    y = np.asarray(kernels(s).outputs(x, z, u, p, d).full()).ravel()
    return OperatingPoint(x, z, u, p, d, y, s)


def _blocks(s: System, op: OperatingPoint, *, sparse: bool = False):
    """The Jacobian blocks ``B["fx"]``, ``B["gz"]``, … at ``op`` (dense arrays, or scipy CSC)."""
    B = kernels(s).block_values(op.x, op.z, op.u, op.p, op.d, sparse=sparse)
    for k, v in B.items():
        if not np.all(np.isfinite(v.data if sp.issparse(v) else v)):
            raise ConvergenceError(f"the Jacobian block d{k[0]}/d{k[1]} of model {s.name!r} is not finite at the "
                                   "operating point; check the model's equations there")
    return B


def check_index1(s: System, gz) -> None:
    """Raise if the algebraic Jacobian dg/dz is numerically singular (the DAE is not index 1 there)."""
    cond = float(index1_condition(gz))
    if not np.isfinite(cond) or cond > COND_MAX:
        raise ModelError(f"model {s.name!r}: the algebraic Jacobian dg/dz is singular at the operating point "
                         f"(condition {cond:.1e}); the DAE is not index 1 there — check equations "
                         f"{', '.join(s.g_names)}")


def _eliminate_sparse(s: System, B):
    """(A, B, C, D) as scipy CSR: z eliminated by a sparse LU of g_z (:func:`eliminate_sparse`)."""
    nx, nu = s.nx, s.nu
    if s.nz:
        check_index1(s, B["gz"])
    P = sp.bmat([[B["fx"], B["fu"]], [B["hx"], B["hu"]]], format="csr")
    X = eliminate_sparse(P, sp.vstack([B["fz"], B["hz"]], format="csc"), sp.hstack([B["gx"], B["gu"]], format="csc"),
                         B["gz"]).tocsc()
    top, bot = X[:nx].tocsc(), X[nx:].tocsc()
    return (top[:, :nx].tocsr(), top[:, nx:nx + nu].tocsr(), bot[:, :nx].tocsr(), bot[:, nx:nx + nu].tocsr())


def _eliminate(s: System, B):
    """(A, B, C, D): the core's index-1 elimination of z from the blocks (dense or sparse)."""
    nx, nu = s.nx, s.nu
    if sp.issparse(B["fx"]):
        P = sp.bmat([[B["fx"], B["fu"]], [B["hx"], B["hu"]]], format="csc")
        Q = sp.vstack([B["fz"], B["hz"]], format="csc")
        R = sp.hstack([B["gx"], B["gu"]], format="csc")
    else:
        P = np.block([[B["fx"], B["fu"]], [B["hx"], B["hu"]]])
        Q = np.vstack([B["fz"], B["hz"]])
        R = np.hstack([B["gx"], B["gu"]])
    if s.nz:
        check_index1(s, B["gz"])
    X, _ = schur(P, Q, R, B["gz"])
    X = np.asarray(X)
    return X[:nx, :nx], X[:nx, nx:nx + nu], X[nx:, :nx], X[nx:, nx:nx + nu]


def _names(arg, what: str):
    """(names as a list, True if a single name was given)."""
    if arg is None:
        return None, False
    if isinstance(arg, (str, int, np.integer)):
        return [arg], True
    try:
        return list(arg), False
    except TypeError:
        raise ModelError(f"{what} must be a name, an index or a list of them, got {arg!r}") from None


@dataclass
class LinearModel:
    """``dx = A x + B u, y = C x + D u`` (deviations from an operating point).

    Attributes
    ----------
    A, B, C, D : numpy.ndarray or scipy.sparse.csr_matrix
        Dense, or sparse from ``linearize(..., sparse=True)`` (and by default
        from :data:`SPARSE_MIN_STATES` unknowns on); every method takes both.
    states, inputs, outputs : list of str
        Names in matrix order.
    op : OperatingPoint
        Where the model was linearised.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: List[str]
    inputs: List[str]
    outputs: List[str]
    op: Optional[OperatingPoint] = None
    name: str = ""

    @property
    def sparse(self) -> bool:
        """Whether A is a scipy.sparse matrix."""
        return sp.issparse(self.A)

    def eigenvalues(self) -> np.ndarray:
        """Every eigenvalue of A, sorted by descending real part.

        A full dense eigenvalue solve: refused (SpectrumError, before any
        work) above :data:`DENSE_EIG_MAX` states, dense or sparse; the modes
        of a band of a large model come from ``modes(lin, f_max=...)``
        (a sparse shift-invert solve of the band on a sparse model).
        """
        n = self.A.shape[0]
        if n == 0:
            return np.zeros(0, dtype=complex)
        if n > DENSE_EIG_MAX:
            how = ("ls.modes(lin, f_max=...) (the band's modes by sparse shift-invert)" if self.sparse else
                   "ls.linearize(model, sparse=True) and then ls.modes(lin, f_max=...) (the band's modes by "
                   "sparse shift-invert)")
            raise SpectrumError(f"linear model {self.name!r}: every eigenvalue of its {n} states is a dense "
                                f"eigenvalue solve of order n³ (more than DENSE_EIG_MAX = {DENSE_EIG_MAX} states: "
                                f"minutes to hours); use {how}")
        A = sp.csr_matrix(self.A).toarray() if self.sparse else np.asarray(self.A)
        ev = np.linalg.eigvals(A).astype(complex)
        return ev[np.lexsort((-ev.imag, -ev.real))]

    poles = eigenvalues

    def modes(self, f_max: float = 50.0, **kw) -> List[Mode]:
        """The modes with 0 ≤ f ≤ f_max (see :func:`modes`).

        Parameters
        ----------
        f_max : float
            Upper frequency in Hz.
        **kw
            The keywords of :func:`modes` (``oscillatory``, ``exact``, ``match_tol``, ``re_min``).
        """
        return modes(self, f_max, **kw)

    @property
    def is_stable(self) -> bool:
        ev = self.eigenvalues()
        return bool(np.all(ev.real < 0))

    def _in_index(self, input) -> int:
        try:
            return self.inputs.index(input) if isinstance(input, str) else int(input)
        except ValueError:
            raise ModelError(f"{input!r} is not an input of the linear model (inputs: {', '.join(self.inputs)})"
                             + suggest(input, self.inputs)) from None

    def _out_row(self, output):
        """(C row, D row) of an output (or state) name or output index."""
        if not isinstance(output, str):
            return self._cd_row(int(output))
        if output in self.outputs:
            return self._cd_row(self.outputs.index(output))
        if output in self.states:
            return np.eye(len(self.states))[self.states.index(output)], np.zeros(len(self.inputs))
        raise ModelError(f"{output!r} is not an output or state of the linear model"
                         + suggest(output, self.outputs + self.states))

    def _cd_row(self, o: int):
        """(row o of C, row o of D) as dense vectors."""
        if self.sparse:
            return np.asarray(self.C[o].toarray()).ravel(), np.asarray(sp.csr_matrix(self.D)[o].toarray()).ravel()
        return self.C[o], self.D[o]

    def response(self, lam, inputs=None, outputs=None) -> np.ndarray:
        """W(λ) = C (λI − A)⁻¹ B + D as the full matrix, batched: shape (…, ny, nu).

        A sparse model: one sparse LU of λI − A per λ (``splu``), never a dense matrix.

        Parameters
        ----------
        lam : complex or array_like
            The point(s) λ of the complex plane.
        inputs : list of str or int, optional
            The columns: input names or indices (default all inputs).
        outputs : list of str or int, optional
            The rows: output names or indices, or state names (default all outputs).
        """
        lam = np.asarray(lam, dtype=complex)
        shp = lam.shape
        lam = lam.ravel()
        ins = list(range(len(self.inputs))) if inputs is None else [self._in_index(i) for i in inputs]
        outs = list(range(len(self.outputs))) if outputs is None else list(outputs)
        rows = [self._out_row(o) for o in outs]
        n = self.A.shape[0]
        C = np.array([r[0] for r in rows]).reshape(len(rows), n)
        D = np.array([r[1] for r in rows]).reshape(len(rows), len(self.inputs))[:, ins]
        if self.sparse:
            W = _sparse_response(self.A, sp.csc_matrix(self.B)[:, ins].toarray(), C, D, lam)
            return W.reshape(shp + W.shape[1:])
        M = lam[:, None, None] * np.eye(n)[None] - self.A[None]
        W = transfer_matrix(M, self.B[:, ins][None], C, D)
        return W.reshape(shp + W.shape[1:])

    def freqresp(self, freqs_hz, input=0, output=0) -> np.ndarray:
        """W(j 2π f), batched over f.

        One input and one output give the SISO response, shape (N,); lists of
        them give the MIMO response, shape (n_outputs, n_inputs, N), of which a
        SISO response is a slice (python-control's layout).

        Parameters
        ----------
        freqs_hz : float or array_like
            The N frequencies f, Hz.
        input : str, int, list of them or None
            Input name(s) or index(es) (default the first input; None: all inputs).
        output : str, int, list of them or None
            Output name(s) or index(es), or state names (default the first output; None: all outputs).
        """
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
        ins, one_in = _names(input, "input")
        outs, one_out = _names(output, "output")
        W = self.response(2j * np.pi * f, ins, outs)          # (N, ny, nu)
        if one_in and one_out:
            return W[:, 0, 0]
        return np.moveaxis(W, 0, -1)

    def dense(self) -> "LinearModel":
        """The same model with dense matrices (refused, SpectrumError, above :data:`DENSE_EIG_MAX` states)."""
        if not self.sparse:
            return self
        n = self.A.shape[0]
        if n > DENSE_EIG_MAX:
            raise SpectrumError(f"linear model {self.name!r}: {n} states as dense matrices is more than "
                                f"DENSE_EIG_MAX = {DENSE_EIG_MAX} ({8 * n * n / 2**20:.0f} MiB for A alone and every "
                                "dense operation of order n³); keep it sparse: ls.modes(lin, f_max=...), "
                                "lin.freqresp(...), lpre_sym.methods.step_advice(lin) take sparse models")
        A, B, C, D = (np.asarray(sp.csr_matrix(M).toarray()) for M in (self.A, self.B, self.C, self.D))
        return LinearModel(A, B, C, D, self.states, self.inputs, self.outputs, self.op, self.name)

    def _dense_for(self, who: str) -> "LinearModel":
        if self.sparse:
            warn(f"{who}: linear model {self.name!r} is sparse ({self.A.shape[0]} states); its matrices are "
                 "converted to dense arrays (linearize(..., sparse=False) to get them dense at once)")
        return self.dense()

    def to_control(self):
        """A ``control.StateSpace`` (python-control must be installed); a sparse model is densified
        with a warning (refused above :data:`DENSE_EIG_MAX` states)."""
        try:
            import control
        except ImportError:  # pragma: no cover
            raise ImportError("python-control is needed: pip install 'lpre_sym[control]'") from None
        d = self._dense_for("to_control")
        return control.ss(d.A, d.B, d.C, d.D, states=self.states, inputs=self.inputs, outputs=self.outputs)

    def to_scipy(self):
        """A ``scipy.signal.StateSpace``; a sparse model is densified with a warning (refused above
        :data:`DENSE_EIG_MAX` states)."""
        from scipy.signal import StateSpace
        d = self._dense_for("to_scipy")
        return StateSpace(d.A, d.B, d.C, d.D)

    def __repr__(self):
        return (f"<LinearModel {self.name!r}: {len(self.states)} states, {len(self.inputs)} inputs, "
                f"{len(self.outputs)} outputs>")


def _sparse_response(A, Bd, C, D, lam) -> np.ndarray:
    """W(λ) = C (λI − A)⁻¹ B + D for a sparse A: one splu per λ; (N, ny, nu). A singular λI − A raises
    numpy's LinAlgError (as the dense path), so :func:`lpre_sym.freqresp`'s pole handling applies."""
    import scipy.sparse.linalg as spla
    n = A.shape[0]
    I = sp.identity(n, dtype=complex, format="csc")
    Ac = sp.csc_matrix(A, dtype=complex)
    out = np.empty((lam.size, C.shape[0], Bd.shape[1]), dtype=complex)
    for i, l in enumerate(lam):
        try:
            X = spla.splu(l * I - Ac).solve(Bd.astype(complex))
        except RuntimeError:
            raise np.linalg.LinAlgError(f"λI − A is singular at λ = {l}") from None
        out[i] = C @ X.reshape(n, -1) + D
    return out


def linearize(model, op=None, *, inputs=None, sparse=None) -> LinearModel:
    """Linearise a delay-free model at an operating point.

    Parameters
    ----------
    model : Model
        A model without delays (use :func:`lpre_sym.approximate` first).
    op : OperatingPoint or dict, optional
        Default: ``steady_state(model)``. An operating point of this model is
        used as it is; one of a related model (the model before its delays
        were approximated) and a dict are taken by name: a dict that gives
        every state (the approximants' states may be left out) is used as
        given — the approximant states at rest for its constant past
        (:func:`lpre_sym.core.start.start_at_rest`), missing algebraic
        variables solved for that point; a dict that leaves out a state is only
        the guess of ``steady_state``.
    inputs : dict, optional
        Input values: of the default steady state, or added to a dict ``op``
        (an input given in both must agree).
    sparse : bool or None, keyword-only
        True: A, B, C, D as scipy CSR matrices, the algebraic variables
        eliminated by a sparse LU of g_z (no dense matrix is formed); False:
        dense arrays; None (default): sparse from :data:`SPARSE_MIN_STATES`
        states plus algebraic variables on. The two agree to rounding.

    Returns
    -------
    LinearModel

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0); u = m.input("u", 0.0)
    >>> m.ode(x, -2 * x + u); y = m.output("y", x)
    >>> ls.linearize(m).A
    array([[-2.]])
    >>> ls.linearize(m, sparse=True).A.toarray()
    array([[-2.]])
    """
    s = as_system(model, "linearize")
    if s.nd:
        raise DelayError(f"model {s.name!r} still has {s.nd} delay(s) ({', '.join(s.d_names)}): approximate "
                         "them first with ls.approximate(model, 'pade:4') (or 'auto'), or use "
                         "ls.exact_spectrum / ls.freqresp for the exact delay system")
    if sparse is not None:
        sparse = check_bool(sparse, "sparse", "linearize")
    op = _as_op(s, op, inputs)
    if sparse is None:
        sparse = s.nx + s.nz >= SPARSE_MIN_STATES
    if sparse:
        A, Bm, C, D = _eliminate_sparse(s, _blocks(s, op, sparse=True))
    else:
        A, Bm, C, D = _eliminate(s, _blocks(s, op, sparse=newton_dense_or_sparse(s.nx + s.nz)))
    return LinearModel(A, Bm, C, D, list(s.x_names), list(s.u_names), list(s.y_names), op, s.name)


@dataclass
class DelayedLinearization:
    """The linearised delay system at an operating point, delays kept exact.

    See the module docstring for the characteristic matrix M(s). Attributes
    hold the Jacobian blocks (``blocks["fx"]`` …), the delays ``taus`` and
    the names.
    """

    blocks: dict
    taus: np.ndarray
    system: System
    op: OperatingPoint

    @property
    def size(self) -> int:
        s = self.system
        return s.nx + s.nz + s.nd

    def char_matrix(self, lam) -> np.ndarray:
        """M(λ), batched: shape (..., n, n) for an array of λ.

        Parameters
        ----------
        lam : complex or array_like
            The point(s) λ of the complex plane.
        """
        s = self.system
        lam = np.asarray(lam, dtype=complex)
        shp = lam.shape
        lam = lam.ravel()
        nx, nz, nd = s.nx, s.nz, s.nd
        n = nx + nz + nd
        C0, _ = self.static_part()
        M = np.empty((lam.size, n, n), dtype=complex)
        M[:] = C0
        idx = np.arange(nx)
        M[:, idx, idx] += lam[:, None]
        if nd:
            self._delay_rows(M, np.exp(-lam[:, None] * self.taus[None, :]))
            M[:, nx + nz:, nx + nz:] += np.eye(nd)[None]
        return M.reshape(shp + (n, n))

    def static_part(self):
        """(C0, E): M(λ) = C0 + λ·[I_x] + delay rows I − E(λ)·E, with C0 = −[[f_x f_z f_d], [g_x g_z g_d], 0]
        and E = [e_x e_z e_d] (one assembly for :meth:`char_matrix` and the exact spectrum)."""
        def build():
            s, B = self.system, self.blocks
            nx, nz, nd = s.nx, s.nz, s.nd
            C0 = np.zeros((nx + nz + nd,) * 2)
            C0[:nx + nz] = -np.block([[B["fx"], B["fz"], B["fd"]], [B["gx"], B["gz"], B["gd"]]])
            E = np.concatenate([B["ex"], B["ez"], B["ed"]], axis=1) if nd else np.zeros((0, nx + nz + nd))
            return C0, E
        return memo(self, "static", None, build)

    def reduced(self):
        """(A0, Fd, Ex, Ed) of the reduced form λx = A0 x + Fd d, d = E(λ)(Ex x + Ed d): the algebraic
        variables eliminated by the core's index-1 elimination."""
        s, B = self.system, self.blocks
        nx = s.nx
        if s.nz:
            check_index1(s, B["gz"])
        X, _ = schur(np.block([[B["fx"], B["fd"]], [B["ex"], B["ed"]]]), np.vstack([B["fz"], B["ez"]]),
                     np.hstack([B["gx"], B["gd"]]), B["gz"])
        return X[:nx, :nx], X[:nx, nx:], X[nx:, :nx], X[nx:, nx:]

    def _delay_rows(self, M, F):
        """Fill the delay rows of M with −F_k·[e_x, e_z, e_d] (F: (N, nd) factors per delay)."""
        r = self.system.nx + self.system.nz
        M[:, r:, :] = -F[:, :, None] * self.static_part()[1][None]

    def char_matrix_derivative(self, lam) -> np.ndarray:
        """dM/dλ, batched like :meth:`char_matrix`.

        Parameters
        ----------
        lam : complex or array_like
            The point(s) λ of the complex plane.
        """
        s = self.system
        lam = np.asarray(lam, dtype=complex)
        shp = lam.shape
        lam = lam.ravel()
        nx, nz, nd = s.nx, s.nz, s.nd
        n = nx + nz + nd
        dM = np.zeros((lam.size, n, n), dtype=complex)
        dM[:, :nx, :nx] = np.eye(nx)
        if nd:
            self._delay_rows(dM, -self.taus[None, :] * np.exp(-lam[:, None] * self.taus[None, :]))
        return dM.reshape(shp + (n, n))

    def input_matrix(self, lam) -> np.ndarray:
        """The right-hand side columns for the inputs, batched: (..., n, nu).

        Parameters
        ----------
        lam : complex or array_like
            The point(s) λ of the complex plane.
        """
        s, B = self.system, self.blocks
        lam = np.asarray(lam, dtype=complex)
        shp = lam.shape
        lam = lam.ravel()
        cols = [np.broadcast_to(B["fu"], (lam.size,) + B["fu"].shape),
                np.broadcast_to(B["gu"], (lam.size,) + B["gu"].shape)]
        if s.nd:
            E = np.exp(-lam[:, None] * self.taus[None, :])
            cols.append(E[:, :, None] * B["eu"][None])
        R = np.concatenate(cols, axis=1).astype(complex)
        return R.reshape(shp + R.shape[1:])

    def _in_index(self, input) -> int:
        s = self.system
        if input not in s.u_names:
            raise ModelError(f"{input!r} is not an input of model {s.name!r} (inputs: {', '.join(s.u_names)})"
                             + suggest(input, s.u_names))
        return s.u_names.index(input)

    def _out_row(self, output):
        """(row over w = [δx; δz; δd], row over the inputs) of an output, state or algebraic variable."""
        s, B = self.system, self.blocks
        n, nu = self.size, s.nu
        if output in s.y_names:
            o = s.y_names.index(output)
            return np.concatenate([B["hx"][o], B["hz"][o], B["hd"][o]]), B["hu"][o]
        if output in s.x_names:
            return np.eye(n)[s.x_names.index(output)], np.zeros(nu)
        if output in s.z_names:
            return np.eye(n)[s.nx + s.z_names.index(output)], np.zeros(nu)
        pool = s.y_names + s.x_names + s.z_names
        raise ModelError(f"{output!r} is not an output, state or algebraic variable of model {s.name!r}"
                         + suggest(output, pool))

    def response(self, lam, inputs=None, outputs=None) -> np.ndarray:
        """W(λ) = C M(λ)⁻¹ R(λ) + D as the full matrix, batched: shape (…, ny, nu).

        Parameters
        ----------
        lam : complex or array_like
            The point(s) λ of the complex plane.
        inputs : list of str, optional
            Input names (default all inputs).
        outputs : list of str, optional
            Names of outputs, states or algebraic variables (default all outputs).
        """
        s = self.system
        lam = np.asarray(lam, dtype=complex)
        shp = lam.shape
        lam = lam.ravel()
        ins = list(range(s.nu)) if inputs is None else [self._in_index(i) for i in inputs]
        outs = list(s.y_names) if outputs is None else list(outputs)
        rows = [self._out_row(o) for o in outs]
        C = np.array([r[0] for r in rows]).reshape(len(rows), self.size)
        D = np.array([r[1] for r in rows]).reshape(len(rows), s.nu)[:, ins]
        W = transfer_matrix(self.char_matrix(lam), self.input_matrix(lam)[..., ins], C, D)
        return W.reshape(shp + W.shape[1:])

    def transfer(self, lam, input, output) -> np.ndarray:
        """W(λ) from an input to an output, batched over λ.

        Parameters
        ----------
        lam : complex or array_like
            The point(s) λ of the complex plane.
        input : str
            The input's name.
        output : str
            The name of an output, a state or an algebraic variable.
        """
        lam = np.atleast_1d(np.asarray(lam, dtype=complex))
        return self.response(lam, [input], [output])[..., 0, 0]


def delayed_linearization(model, op=None, *, inputs=None) -> DelayedLinearization:
    """Linearise a model keeping its delays exact (see :class:`DelayedLinearization`).

    Parameters
    ----------
    model : Model or System
        The model, with or without delays; ODEs or index-1 DAEs.
    op : OperatingPoint or dict, optional
        Where to linearise; default ``steady_state(model, inputs=inputs)``; a
        dict or a related model's point as for :func:`linearize`.
    inputs : dict, optional
        Input values of the default steady state, or added to a dict ``op``.

    Returns
    -------
    DelayedLinearization
        The Jacobian blocks at ``op`` and the delays at its parameter values.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 0.0)
    >>> m.ode(x, -m.delay(x, 1.0, name="d"))
    >>> dl = delayed_linearization(m)
    >>> bool(abs(np.linalg.det(dl.char_matrix(0.0)) - 1.0) < 1e-12)   # λ + e^{-λ} at 0
    True
    """
    s = as_system(model, "delayed_linearization")
    op = _as_op(s, op, inputs)
    B = _blocks(s, op)
    taus = s.tau0.copy()
    if s.np_ and s.nd:
        taus = np.asarray(kernels(s).taus(op.p).full()).ravel()
    return DelayedLinearization(B, taus, s, op)


