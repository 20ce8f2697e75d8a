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
from typing import List, Optional

import numpy as np
import scipy.sparse as sp

from ._numerics import COND_MAX, index1_condition, kernels, newton_dense_or_sparse, schur, transfer_matrix
from .errors import DelayError, ModelError, ConvergenceError, SpecError, suggest
from .model import System
from .steady import OperatingPoint, steady_state
from .errors import _as_real, _shown, check_real
from .model import as_system
from .steady import _value

__all__ = ["linearize", "LinearModel", "Mode", "ModeTable", "modes", "freqresp", "delayed_linearization",
           "DelayedLinearization", "check_index1"]


@dataclass(frozen=True)
class Mode:
    """A mode λ = −δ f + j 2π f: frequency f (Hz) and logarithmic decrement δ.

    For a real root (f = 0) the decrement is +inf if it decays, −inf if it grows.

    Attributes
    ----------
    eigenvalue : complex
    freq : float
        Hz, Im λ / 2π.
    decrement : float
        −Re λ / f.
    match : complex or None
        With ``modes(..., exact=roots)``: the exact root this mode
        reproduces (see :func:`modes` for the distance), else None.
    artefact : bool or None
        With ``exact=``: True when no exact root is within the matching
        distance (a product of the approximation), False when one is, None
        when not checked (no ``exact=``, or the mode lies outside the exact
        window given by ``re_min``).
    multiplicity : int
        How many computed eigenvalues this mode stands for (a numerically
        split defective eigenvalue counts once, with its multiplicity).
    """

    eigenvalue: complex
    freq: float
    decrement: float
    match: Optional[complex] = None
    artefact: Optional[bool] = None
    multiplicity: int = 1

    @property
    def damping_ratio(self) -> float:
        lam = self.eigenvalue
        return float(-lam.real / abs(lam)) if lam != 0 else 0.0

    @property
    def stable(self) -> bool:
        return self.eigenvalue.real < 0

    @property
    def match_freq(self) -> Optional[float]:
        """Frequency (Hz) of the matched exact root, or None."""
        return None if self.match is None else abs(self.match.imag) / (2 * np.pi)

    @property
    def match_decrement(self) -> Optional[float]:
        """Decrement of the matched exact root (±inf if it is real), or None."""
        if self.match is None:
            return None
        f = abs(self.match.imag) / (2 * np.pi)
        if f == 0:
            return np.inf if self.match.real < 0 else (-np.inf if self.match.real > 0 else 0.0)
        return -self.match.real / f

    @property
    def freq_error(self) -> Optional[float]:
        """Relative frequency error (f − f_exact) / f_exact against the match (None without one)."""
        if self.match is None:
            return None
        fe = self.match_freq
        return (self.freq - fe) / fe if fe > 0 else (0.0 if self.freq == 0 else np.inf)

    @property
    def decrement_error(self) -> Optional[float]:
        """Decrement error δ − δ_exact against the match (None without one; nan for real roots)."""
        if self.match is None:
            return None
        de = self.match_decrement
        if not (np.isfinite(de) and np.isfinite(self.decrement)):
            return float("nan")
        return self.decrement - de

    def __repr__(self):
        s = f"Mode(f={self.freq:.4g} Hz, δ={self.decrement:.4g}, λ={self.eigenvalue:.6g}"
        if self.multiplicity > 1:
            s += f", multiplicity {self.multiplicity}"
        if self.artefact:
            s += ", artefact"
        elif self.match is not None:
            s += f", matches {self.match:.6g}"
        return s + ")"


#: Matching distance of :func:`modes`: a mode reproduces an exact root μ when
#: |λ − μ| ≤ MATCH_TOL · |μ| (relative distance in λ).
MATCH_TOL = 0.1

#: Accuracy that makes a matched mode "reproduced" in the table of :func:`modes` (and the
#: default of ``approximate(m, "auto")``): |Δf| ≤ FREQ_TOL·f and |Δδ| ≤ max(DECREMENT_TOL, DECREMENT_RTOL·δ).
FREQ_TOL, DECREMENT_TOL, DECREMENT_RTOL = 0.01, 0.05, 0.03

#: A cluster of k ≥ 2 computed eigenvalues within |c|·(CLUSTER_EPS)^(1/k) of
#: their mean c, and isolated (no other eigenvalue within 3 times that
#: spread), is one defective eigenvalue c of multiplicity k split by rounding
#: (an eigenvalue of multiplicity k is perturbed by ~ε^(1/k)).
CLUSTER_EPS = 1e6 * np.finfo(float).eps


def _merge_defective(eigs: np.ndarray):
    """Clusters of a numerically split defective eigenvalue -> (values, multiplicities)."""
    n = eigs.size
    if n < 2:
        return eigs.copy(), np.ones(n, dtype=int)
    scale = float(np.max(np.abs(eigs)))
    free = np.ones(n, dtype=bool)
    vals, mult = [], []
    for i in np.argsort(np.abs(eigs.imag)):
        if not free[i]:
            continue
        idx = np.flatnonzero(free)
        order = idx[np.argsort(np.abs(eigs[idx] - eigs[i]))]
        near = order[:32]
        taken = None
        K = near.size
        if K >= 2:
            grp = eigs[near]
            ks = np.arange(1, K + 1)
            c = np.cumsum(grp) / ks                                   # mean of the k nearest
            dev = np.abs(grp[None, :] - c[:, None])
            dev[np.triu_indices(K, 1)] = 0.0
            spread = dev.max(axis=1)
            ref = np.maximum(np.abs(c), 1e-8 * scale)
            # the nearest eigenvalue outside the group of k, seen from its mean
            nxt = np.abs(np.append(grp[1:], eigs[order[K]] if order.size > K else np.inf) - c)
            ok = (ks >= 2) & (spread <= ref * CLUSTER_EPS ** (1.0 / ks)) & (nxt > 3 * spread)
            if ok.any():
                k = int(np.argmax(ok)) + 1
                taken = (near[:k], complex(c[k - 1]))
        if taken is None:
            vals.append(eigs[i])
            mult.append(1)
            free[i] = False
        else:
            members, c = taken
            if abs(c.imag) <= 1e-12 * max(abs(c), 1.0) * len(members):
                c = complex(c.real, 0.0)
            vals.append(c)
            mult.append(len(members))
            free[members] = False
    return np.asarray(vals, dtype=complex), np.asarray(mult, dtype=int)


def _upper(eigs, scale):
    """Upper half-plane representatives, with imaginary parts below rounding set to 0."""
    im = np.where(np.abs(eigs.imag) <= 1e-12 * scale, 0.0, eigs.imag)
    lam = eigs.real + 1j * im
    return lam


class ModeTable(list):
    """The list of :class:`Mode` returned by :func:`modes`, printable as a table.

    Attributes
    ----------
    f_max : float
    exact : numpy.ndarray or None
        The exact roots given to :func:`modes`.
    missed : list of Mode
        With ``exact=``: the exact roots with 0 ≤ f ≤ f_max (oscillatory
        only when ``oscillatory=True``) that no mode reproduces; each
        ``Mode`` is the exact root itself.
    match_tol : float
    """

    def __init__(self, items=(), *, f_max=None, exact=None, missed=(), match_tol=MATCH_TOL, re_min=None):
        super().__init__(items)
        self.f_max = f_max
        self.exact = exact
        self.missed = list(missed)
        self.match_tol = match_tol
        self.re_min = re_min

    @property
    def artefacts(self) -> List[Mode]:
        """The modes no exact root reproduces."""
        return [mo for mo in self if mo.artefact]

    @property
    def confirmed(self) -> List[Mode]:
        """The modes that reproduce an exact root."""
        return [mo for mo in self if mo.match is not None]

    def to_pandas(self):
        """A pandas DataFrame, one row per mode: ``freq`` (Hz), ``decrement``, ``re``, ``im`` (1/s),
        ``multiplicity``, and with exact roots ``match_freq``, ``match_decrement``, ``freq_error``,
        ``decrement_error``, ``artefact``.

        Examples
        --------
        >>> import numpy as np
        >>> lam = -1.0 + 2j * np.pi * 10.0
        >>> df = modes([lam, np.conj(lam), -3.0], 50.0).to_pandas()
        >>> df[["freq", "decrement"]].round(3).values.tolist()
        [[0.0, inf], [10.0, 0.1]]
        """
        from .errors import require

        pd = require("pandas", "pandas", "ModeTable.to_pandas")
        rows = []
        for mo in self:
            row = {"freq": mo.freq, "decrement": mo.decrement, "re": mo.eigenvalue.real,
                   "im": mo.eigenvalue.imag, "multiplicity": mo.multiplicity}
            if self.exact is not None:
                matched = mo.match is not None
                row.update(match_freq=mo.match_freq if matched else np.nan,
                           match_decrement=mo.match_decrement if matched else np.nan,
                           freq_error=mo.freq_error if matched else np.nan,
                           decrement_error=mo.decrement_error if matched else np.nan,
                           artefact=mo.artefact)
            rows.append(row)
        df = pd.DataFrame(rows)
        df.attrs["units"] = {"freq": "Hz", "re": "1/s", "im": "1/s", "decrement": "1"}
        df.attrs["f_max"] = self.f_max
        return df

    def __str__(self):
        """One row per mode; with exact roots: the match, the errors and a status — "reproduced"
        (|Δf| ≤ 1 %, |Δδ| ≤ max(0.05, 3 %)), "matched, inaccurate", "ARTEFACT" (no exact root within
        the matching distance) or "outside the exact window"."""
        checked = self.exact is not None
        head = f"  {'f, Hz':>9} {'δ':>9} {'Re λ':>11} {'Im λ':>11}"
        if checked:
            head += f"  {'exact f':>9} {'exact δ':>9} {'Δf %':>7} {'Δδ':>8}  status"
        lines = [head]
        for mo in self:
            ln = (f"  {mo.freq:>9.3f} {mo.decrement:>9.4f} {mo.eigenvalue.real:>11.4f} "
                  f"{mo.eigenvalue.imag:>11.4f}")
            if checked:
                if mo.match is not None:
                    de = mo.decrement_error
                    ok = (mo.match_freq == mo.freq == 0) or (
                        mo.match_freq > 0 and abs(mo.freq_error) <= FREQ_TOL
                        and abs(de) <= max(DECREMENT_TOL, DECREMENT_RTOL * abs(mo.match_decrement)))
                    ln += (f"  {mo.match_freq:>9.3f} {mo.match_decrement:>9.4f} "
                           f"{100 * mo.freq_error:>7.2f} {(f'{de:.4f}' if np.isfinite(de) else '—'):>8}  "
                           + ("reproduced" if ok else "matched, inaccurate"))
                elif mo.artefact:
                    ln += (f"  {'—':>9} {'—':>9} {'':>7} {'':>8}  "
                           f"ARTEFACT (no exact root within {self.match_tol:.0%})")
                else:
                    ln += f"  {'—':>9} {'—':>9} {'':>7} {'':>8}  outside the exact window"
            if mo.multiplicity > 1:
                ln += f"  (×{mo.multiplicity})"
            lines.append(ln)
        if checked and self.missed:
            lines.append("  exact roots without a match: " + ", ".join(
                f"{mo.freq:.3f} Hz δ {mo.decrement:.4g}" for mo in self.missed))
        return "\n".join(lines)


def modes(lin_or_eigs, f_max: float = 50.0, *, oscillatory: bool = False, exact=None,
          match_tol: float = MATCH_TOL, re_min: Optional[float] = None) -> ModeTable:
    """The modes with 0 ≤ f ≤ f_max, sorted by frequency.

    Oscillatory or real: a cluster of k ≥ 2 eigenvalues that lie within
    ``|c|·CLUSTER_EPS^(1/k)`` of their mean c (and are isolated from the
    others) is one defective eigenvalue split by rounding — the repeated
    real poles of a chain approximant come out of LAPACK with imaginary
    parts of order ε^(1/k)·|c| — and is reported once, as its mean, with
    ``multiplicity`` k; a real mean makes it a real mode (f = 0).

    Parameters
    ----------
    lin_or_eigs : LinearModel or array_like of complex
        A linear model (its eigenvalues are used) or eigenvalues.
    f_max : float
        Upper frequency in Hz.
    oscillatory : bool
        Leave out real roots (f = 0).
    exact : array_like of complex, optional
        The exact roots (e.g. :func:`lpre_sym.exact_spectrum`). Each mode
        then gets ``.match``: modes and exact roots (upper half-plane) are
        paired one-to-one, nearest pairs first, when the relative distance
        ``|λ − μ| / |μ|`` is at most ``match_tol``; a mode without a pair
        is an ``.artefact``. Exact roots in 0..f_max that no mode
        reproduces are in ``.missed``. Give the exact roots of a slightly
        larger band than ``f_max`` so that modes at the band edge find
        theirs.
    match_tol : float
        The matching distance, relative to |μ| (default :data:`MATCH_TOL`).
    re_min : float, optional
        The left edge of the window the exact roots were searched in: modes
        with Re λ < re_min are not checked (``artefact`` None).

    Returns
    -------
    ModeTable
        A list of :class:`Mode`; ``str()`` of it is a table.

    Examples
    --------
    >>> [m.freq for m in modes([-1 + 2j * np.pi * 10, -1 - 2j * np.pi * 10, -3.0], 50)]
    [0.0, 10.0]
    >>> ms = modes([-1 + 2j * np.pi * 10, -40 + 2j * np.pi * 20], 50, exact=[-1.05 + 2j * np.pi * 10.01])
    >>> [(round(m.freq, 2), m.artefact) for m in ms]
    [(10.0, False), (20.0, True)]
    >>> round(100 * ms[0].freq_error, 3), round(ms[0].decrement_error, 4)
    (-0.1, -0.0049)
    """
    if hasattr(lin_or_eigs, "eigenvalues"):
        eigs = lin_or_eigs.eigenvalues()
    else:
        try:
            eigs = np.asarray(lin_or_eigs, dtype=complex).ravel()
        except (TypeError, ValueError):
            raise SpecError(f"modes: `lin_or_eigs` must be a LinearModel or an array of eigenvalues; got "
                            f"{_shown(lin_or_eigs)}") from None
    if _as_real(f_max) is None or not np.isfinite(f_max) or f_max < 0:
        raise SpecError(f"modes: `f_max` must be a non-negative finite frequency in Hz, got {_shown(f_max)}")
    if not np.all(np.isfinite(eigs)):
        raise SpecError(f"modes: an eigenvalue is not finite ({eigs[~np.isfinite(eigs)][0]}); "
                        "check the linear model's matrices")
    if not (isinstance(match_tol, (int, float, np.floating)) and np.isfinite(match_tol) and match_tol > 0):
        raise SpecError(f"modes: `match_tol` must be a positive relative distance, got {match_tol!r}")
    re_min = check_real(re_min, "re_min", "modes", allow_none=True)
    scale = max(1.0, float(np.max(np.abs(eigs)))) if eigs.size else 1.0
    vals, mult = _merge_defective(_upper(eigs, scale))
    out = []
    for lam, k in zip(vals, mult):
        lam = complex(lam)
        if lam.imag < 0:
            continue
        f = lam.imag / (2 * np.pi)
        if f > f_max:
            continue
        if f == 0:
            if oscillatory:
                continue
            dec = np.inf if lam.real < 0 else (-np.inf if lam.real > 0 else 0.0)
        else:
            dec = -lam.real / f
        out.append(Mode(lam, float(f), float(dec), multiplicity=int(k)))
    missed = []
    ex = None
    if exact is not None:
        ex = np.asarray(exact, dtype=complex).ravel()
        if not np.all(np.isfinite(ex)):
            raise SpecError("modes: an exact root given in `exact` is not finite")
        exs = max(1.0, float(np.max(np.abs(ex)))) if ex.size else 1.0
        ref = _upper(ex, exs)
        ref = np.unique(np.where(ref.imag < 0, ref.conj(), ref))
        out, used = _match(out, ref, match_tol, re_min)
        for j, mu in enumerate(ref):
            fm = mu.imag / (2 * np.pi)
            if j in used or fm > f_max or (oscillatory and fm == 0):
                continue
            dec = -mu.real / fm if fm > 0 else (np.inf if mu.real < 0 else -np.inf)
            missed.append(Mode(complex(mu), float(fm), float(dec)))
    out.sort(key=lambda mo: (mo.freq, mo.eigenvalue.real))
    missed.sort(key=lambda mo: (mo.freq, mo.eigenvalue.real))
    return ModeTable(out, f_max=f_max, exact=ex, missed=missed, match_tol=match_tol, re_min=re_min)


def _match(ms: List[Mode], ref: np.ndarray, tol: float, re_min):
    """Pair modes with exact roots one-to-one, nearest first, within the relative distance tol."""
    lam = np.array([mo.eigenvalue for mo in ms], dtype=complex)
    checked = np.ones(len(ms), dtype=bool) if re_min is None else lam.real >= re_min
    pair = {}
    used = set()
    if len(ms) and ref.size:
        d = np.abs(lam[:, None] - ref[None, :]) / np.maximum(np.abs(ref[None, :]), 1e-300)
        order = np.argsort(d, axis=None)
        for flat in order:
            i, j = divmod(int(flat), ref.size)
            if d[i, j] > tol:
                break
            if i in pair or j in used:
                continue
            pair[i] = j
            used.add(j)
    out = []
    for i, mo in enumerate(ms):
        if i in pair:
            out.append(Mode(mo.eigenvalue, mo.freq, mo.decrement, complex(ref[pair[i]]), False, mo.multiplicity))
        else:
            out.append(Mode(mo.eigenvalue, mo.freq, mo.decrement, None,
                            True if checked[i] else None, mo.multiplicity))
    return out, used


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
    s = model_system
    if op is None:
        return steady_state(s, inputs=inputs)
    if isinstance(op, OperatingPoint):
        if op.system is s:
            return op
        _check_foreign_op(s, op)
        # an operating point of a related model (e.g. before approximation): take values by name
        op = op.as_dict()
    if isinstance(op, dict):
        vals = dict(op)

        def pick(names, default):
            arr = default.copy()
            for i, n in enumerate(names):
                if n in vals:
                    arr[i] = _value(vals[n], f"op[{n!r}]")
            return arr
        x = pick(s.x_names, s.x0)
        z = pick(s.z_names, s.z0)
        u = pick(s.u_names, s.u0)
        p = pick(s.p_names, s.p0)
        # approximant states missing from the dict: their equilibrium for the given point
        missing = [n for n in s.x_names if n not in vals]
        if missing:
            guess = {n: x[i] for i, n in enumerate(s.x_names) if n in vals}
            guess.update({n: z[i] for i, n in enumerate(s.z_names) if n in vals})
            return steady_state(s, inputs={n: u[i] for i, n in enumerate(s.u_names)}, guess=guess)
        d = s.delay_values(x, z, u, p)
        y = np.asarray(kernels(s).outputs(x, z, u, p, d).full()).ravel()
        return OperatingPoint(x, z, u, p, d, y, s)
    raise ModelError(f"op must be an OperatingPoint, a dict of values by name or None, got {type(op).__name__}")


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
    A, B, C, D : numpy.ndarray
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

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A, sorted by descending real part."""
        if self.A.size == 0:
            return np.zeros(0, dtype=complex)
        ev = np.linalg.eigvals(self.A).astype(complex)
        return ev[np.lexsort((-ev.imag, -ev.real))]

    poles = eigenvalues

    def modes(self, f_max: float = 50.0, **kw) -> List[Mode]:
        """The modes with 0 ≤ f ≤ f_max (see :func:`modes`)."""
        return modes(self.eigenvalues(), f_max, **kw)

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
            o = int(output)
            return self.C[o], self.D[o]
        if output in self.outputs:
            o = self.outputs.index(output)
            return self.C[o], self.D[o]
        if output in self.states:
            return np.eye(len(self.states))[self.states.index(output)], np.zeros(len(self.inputs))
        raise ModelError(f"{output!r} is not an output or state of the linear model"
                         + suggest(output, self.outputs + self.states))

    def response(self, lam, inputs=None, outputs=None) -> np.ndarray:
        """W(λ) = C (λI − A)⁻¹ B + D as the full matrix, batched: shape (…, ny, nu).

        ``inputs``/``outputs`` (lists of names or indices; outputs may be
        states) select rows and columns; default all inputs and outputs.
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
        M = lam[:, None, None] * np.eye(n)[None] - self.A[None]
        W = transfer_matrix(M, self.B[:, ins][None], C, D)
        return W.reshape(shp + W.shape[1:])

    def freqresp(self, freqs_hz, input=0, output=0) -> np.ndarray:
        """W(j 2π f), batched over f.

        One input and one output (name or index; the output may be a state)
        give the SISO response, shape (N,); lists of them give the MIMO
        response, shape (n_outputs, n_inputs, N), of which a SISO response is
        a slice (python-control's layout).
        """
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
        ins, one_in = _names(input, "input")
        outs, one_out = _names(output, "output")
        W = self.response(2j * np.pi * f, ins, outs)          # (N, ny, nu)
        if one_in and one_out:
            return W[:, 0, 0]
        return np.moveaxis(W, 0, -1)

    def to_control(self):
        """A ``control.StateSpace`` (python-control must be installed)."""
        try:
            import control
        except ImportError:  # pragma: no cover
            raise ImportError("python-control is needed: pip install 'lpre_sym[control]'") from None
        return control.ss(self.A, self.B, self.C, self.D, states=self.states, inputs=self.inputs,
                          outputs=self.outputs)

    def to_scipy(self):
        """A ``scipy.signal.StateSpace``."""
        from scipy.signal import StateSpace
        return StateSpace(self.A, self.B, self.C, self.D)

    def __repr__(self):
        return (f"<LinearModel {self.name!r}: {len(self.states)} states, {len(self.inputs)} inputs, "
                f"{len(self.outputs)} outputs>")


def linearize(model, op=None, *, inputs=None) -> LinearModel:
    """Linearise a delay-free model at an operating point.

    Parameters
    ----------
    model : Model
        A model without delays (use :func:`lpre_sym.approximate` first).
    op : OperatingPoint or dict, optional
        Default: ``steady_state(model)``.
    inputs : dict, optional
        Input values for the default steady state.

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
    """
    s = as_system(model, "linearize")
    if s.nd:
        raise DelayError(f"model {s.name!r} still has {s.nd} delay(s) ({', '.join(s.d_names)}): approximate "
                         "them first with ls.approximate(model, 'pade:4') (or 'auto'), or use "
                         "ls.exact_spectrum / ls.freqresp for the exact delay system")
    op = _as_op(s, op, inputs)
    B = _blocks(s, op, sparse=newton_dense_or_sparse(s.nx + s.nz))
    A, Bm, C, D = _eliminate(s, B)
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
        """M(λ), batched: shape (..., n, n) for an array of λ."""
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
        cache = self.__dict__.get("_static")
        if cache is None:
            s, B = self.system, self.blocks
            nx, nz, nd = s.nx, s.nz, s.nd
            C0 = np.zeros((nx + nz + nd,) * 2)
            C0[:nx + nz] = -np.block([[B["fx"], B["fz"], B["fd"]], [B["gx"], B["gz"], B["gd"]]])
            E = np.concatenate([B["ex"], B["ez"], B["ed"]], axis=1) if nd else np.zeros((0, nx + nz + nd))
            cache = self.__dict__["_static"] = (C0, E)
        return cache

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
        s, B = self.system, self.blocks
        r = s.nx + s.nz
        M[:, r:, :] = -F[:, :, None] * np.concatenate([B["ex"], B["ez"], B["ed"]], axis=1)[None]

    def char_matrix_derivative(self, lam) -> np.ndarray:
        """dM/dλ, batched like :meth:`char_matrix`."""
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
        """The right-hand side columns for the inputs, batched: (..., n, nu)."""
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

        ``inputs``/``outputs`` are lists of names (outputs may be states or
        algebraic variables); default all inputs and outputs.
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
        """W(λ) from an input to an output (or state / algebraic variable), batched over λ."""
        lam = np.atleast_1d(np.asarray(lam, dtype=complex))
        return self.response(lam, [input], [output])[..., 0, 0]


def delayed_linearization(model, op=None, *, inputs=None) -> DelayedLinearization:
    """Linearise a model keeping its delays exact (see :class:`DelayedLinearization`).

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


def freqresp(model, input, output, freqs_hz, approx=None, *, op=None) -> np.ndarray:
    """Frequency response W(j 2π f) from ``input`` to ``output``.

    Parameters
    ----------
    model : Model
    input, output : str or list of str
        Names of inputs and of outputs (or states / algebraic variables).
        One of each gives the SISO response, shape (N,); a list for either
        gives the MIMO response, shape (n_outputs, n_inputs, N) — one solve
        per frequency for all inputs, SISO responses its slices.
    freqs_hz : array_like
        Frequencies in Hz.
    approx : str or dict, optional
        None: the exact delays (e^{−jωτ} terms); otherwise a scheme for
        :func:`lpre_sym.approximate` and the response of that model.
    op : OperatingPoint, optional

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x"); u = m.input("u")
    >>> m.ode(x, -x + m.delay(u, 0.1, name="d")); y = m.output("y", x)
    >>> W = ls.freqresp(m, "u", "y", [0.0, 1.0])
    >>> bool(abs(W[0] - 1.0) < 1e-12)
    True
    >>> ls.freqresp(m, ["u"], ["y", "x"], [0.0, 1.0]).shape    # (outputs, inputs, frequencies)
    (2, 1, 2)
    """
    try:
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    except (TypeError, ValueError):
        raise SpecError(f"freqresp: `freqs_hz` must be an array of frequencies in Hz; got {_shown(freqs_hz)}") from None
    if not np.all(np.isfinite(f)):
        raise SpecError(f"freqs_hz must be finite, got {f[~np.isfinite(f)][0]}")
    ins, one_in = _names(input, "input")
    outs, one_out = _names(output, "output")
    if approx is not None:
        from .transform import approximate
        model = approximate(model, approx)
        s = model.system()
        for i in ins:
            if i not in s.u_names:
                raise ModelError(f"{i!r} is not an input of model {s.name!r}" + suggest(i, s.u_names))
    W = delayed_linearization(model, op).response(2j * np.pi * f, ins, outs)     # (N, ny, nu)
    if one_in and one_out:
        return W[:, 0, 0]
    return np.moveaxis(W, 0, -1)
