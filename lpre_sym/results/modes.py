"""The mode table: eigenvalues as modes (frequency, logarithmic decrement), matched to exact roots.

:func:`modes` turns eigenvalues (or a linear model's) into :class:`Mode` s
with 0 ≤ f ≤ f_max; given the exact roots of the delay system
(:func:`lpre_sym.exact_spectrum`) it pairs each mode with the root it
reproduces, flags the artefacts of an approximation and lists the roots
nothing reproduces. A :class:`ModeTable` prints as a table and converts to
pandas.

The judged region and the matching rule are defined here once, for the table
and for ``approximate(m, "auto")`` (:mod:`lpre_sym.analysis.auto`), which
accepts an approximation only where this table has nothing to object:

* the region (:func:`judged_region`, :func:`in_region`): 0 ≤ f ≤ f_max and
  Re λ ≥ re_min, re_min = :data:`RE_MIN_PER_HZ` · f_max by default — the
  default window of :func:`lpre_sym.exact_spectrum`, so that the roots it
  returns for ``f_max`` are every exact root of the region;
* matched: paired one-to-one, nearest first, with an exact root within the
  relative distance |λ − μ| ≤ :data:`MATCH_TOL` · |μ|; an ARTEFACT is a mode
  of the region without a pair, a missed root an exact root of the region
  without one;
* reproduced (:func:`reproduces`): matched, and |Δf| ≤ :data:`FREQ_TOL` · f,
  |Δδ| ≤ max(:data:`DECREMENT_TOL`, :data:`DECREMENT_RTOL` · δ) (a real mode:
  matched with a real root).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np
import scipy.sparse as sp

from ..core.spectral import band_eigenvalues, spectral_bounds
from ..core.validate import _as_real, _shown, check_bool, check_range, check_real
from ..errors import SpecError, SpectrumError, require

__all__ = ["Mode", "ModeTable", "modes", "judged_region", "check_window", "CHECK_WIDENING", "in_region", "reproduces", "MATCH_TOL", "FREQ_TOL",
           "DECREMENT_TOL", "DECREMENT_RTOL", "CLUSTER_EPS", "RE_MIN_PER_HZ", "DENSE_EIG_MAX", "BAND_MIN_STATES"]

#: The most states of a full dense eigenvalue solve (:func:`modes` of a dense linear model,
#: ``LinearModel.eigenvalues``): a dense ``eigvals`` of this size takes of order a minute; above it the
#: request is refused at once, naming ``linearize(model, sparse=True)``.
DENSE_EIG_MAX = 3000

#: From this many states a sparse linear model's modes come from the band's shift-invert solve
#: (:func:`lpre_sym.core.spectral.band_eigenvalues`) instead of every eigenvalue.
BAND_MIN_STATES = 600

#: Most shift-invert solves of one :func:`modes` call before it stops (SpectrumError naming f_max, re_min).
MAX_SHIFTS = 400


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
        when not judged (no ``exact=``, or the mode lies outside the judged
        region, Re λ < ``re_min``: see :func:`judged_region`).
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

    def _matched(self) -> Optional[Tuple[float, float]]:
        """(frequency in Hz, decrement) of the matched exact root (the decrement ±inf if it is real), or None."""
        if self.match is None:
            return None
        f = abs(self.match.imag) / (2 * np.pi)
        if f == 0:
            return f, (np.inf if self.match.real < 0 else (-np.inf if self.match.real > 0 else 0.0))
        return f, -self.match.real / f

    @property
    def match_freq(self) -> Optional[float]:
        """Frequency (Hz) of the matched exact root, or None."""
        m = self._matched()
        return None if m is None else m[0]

    @property
    def match_decrement(self) -> Optional[float]:
        """Decrement of the matched exact root (±inf if it is real), or None."""
        m = self._matched()
        return None if m is None else m[1]

    @property
    def freq_error(self) -> Optional[float]:
        """Relative frequency error (f − f_exact) / f_exact against the match (None without one)."""
        m = self._matched()
        if m is None:
            return None
        fe = m[0]
        return (self.freq - fe) / fe if fe > 0 else (0.0 if self.freq == 0 else np.inf)

    @property
    def decrement_error(self) -> Optional[float]:
        """Decrement error δ − δ_exact against the match (None without one; nan for real roots)."""
        m = self._matched()
        if m is None:
            return None
        de = m[1]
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


#: The left edge of the judged region per Hz of band: re_min = RE_MIN_PER_HZ · f_max (s⁻¹), the default
#: window of :func:`lpre_sym.exact_spectrum` (every mode of the band with a decrement up to 10).
RE_MIN_PER_HZ = -10.0


def judged_region(f_max: float, re_min: Optional[float] = None) -> Tuple[float, float]:
    """``(f_max, re_min)`` of the region whose modes are judged against exact roots: 0 ≤ f ≤ f_max and
    Re λ ≥ re_min.

    The one definition of :func:`modes` (the table's ARTEFACT and missed roots) and of
    ``approximate(m, "auto")``; ``re_min`` defaults to ``RE_MIN_PER_HZ · f_max``, the left edge of
    :func:`lpre_sym.exact_spectrum`'s default window for the same ``f_max``.

    Parameters
    ----------
    f_max : float
        The band's upper end (Hz).
    re_min : float, optional
        The left edge (s⁻¹); default ``RE_MIN_PER_HZ * f_max``.

    Returns
    -------
    (float, float)

    Examples
    --------
    >>> judged_region(50.0)
    (50.0, -500.0)
    >>> judged_region(50.0, -200.0)
    (50.0, -200.0)
    """
    f_max = float(f_max)
    return f_max, (RE_MIN_PER_HZ * f_max if re_min is None else float(re_min))


#: How much wider than the judged region the exact roots a table is checked against are computed: a mode
#: just inside the region may reproduce a root just outside it.
CHECK_WIDENING = 1.1


def check_window(f_max: float, re_min: Optional[float] = None) -> Tuple[float, float]:
    """``(f_max, re_min)`` of the window whose exact roots the modes of the judged region are checked against:
    the judged region (:func:`judged_region`) widened by :data:`CHECK_WIDENING` on both sides.

    The one window of ``approximate(m, "auto")`` and ``lpre-sym modes``.

    Parameters
    ----------
    f_max : float
        The band's upper end (Hz).
    re_min : float, optional
        The judged region's left edge (s⁻¹); default ``RE_MIN_PER_HZ * f_max``.

    Returns
    -------
    (float, float)

    Examples
    --------
    >>> f, r = check_window(50.0)
    >>> round(f, 9), round(r, 9)
    (55.0, -550.0)
    """
    f_max, re_min = judged_region(f_max, re_min)
    return CHECK_WIDENING * f_max, CHECK_WIDENING * re_min


def in_region(lam, f_max: float, re_min: float) -> np.ndarray:
    """Which of the eigenvalues ``lam`` lie in the judged region 0 ≤ |Im λ|/2π ≤ f_max, Re λ ≥ re_min.

    Parameters
    ----------
    lam : array_like of complex
    f_max, re_min : float
        The region (:func:`judged_region`).

    Returns
    -------
    numpy.ndarray of bool

    Examples
    --------
    >>> in_region([-1 + 2j * np.pi * 10, -600.0, -1 + 2j * np.pi * 60], 50.0, -500.0).tolist()
    [True, False, False]
    """
    lam = np.asarray(lam, dtype=complex)
    return (np.abs(lam.imag) / (2 * np.pi) <= f_max) & (lam.real >= re_min)


#: Accuracy that makes a matched mode "reproduced" in the table of :func:`modes` (and the
#: default of ``approximate(m, "auto")``): |Δf| ≤ FREQ_TOL·f and |Δδ| ≤ max(DECREMENT_TOL, DECREMENT_RTOL·δ).
FREQ_TOL, DECREMENT_TOL, DECREMENT_RTOL = 0.01, 0.05, 0.03


def reproduces(mode: "Mode", *, freq_tol: float = FREQ_TOL, decrement_tol: float = DECREMENT_TOL,
               decrement_rtol: float = DECREMENT_RTOL) -> bool:
    """Whether a matched mode reproduces its exact root: the "reproduced" of the table and of ``"auto"``.

    An oscillatory mode matched with an oscillatory root: |Δf| ≤ freq_tol·f and |Δδ| ≤ max(decrement_tol,
    decrement_rtol·|δ|); a real mode matched with a real root: always; a real mode with an oscillatory
    root or the reverse, or no match: never.

    Parameters
    ----------
    mode : Mode
        A mode of :func:`modes` with ``exact=``.
    freq_tol, decrement_tol, decrement_rtol : float, keyword-only
        The tolerances (defaults :data:`FREQ_TOL`, :data:`DECREMENT_TOL`, :data:`DECREMENT_RTOL`).

    Returns
    -------
    bool

    Examples
    --------
    >>> lam = -1 + 2j * np.pi * 10
    >>> mo = modes([lam * 1.002], 50.0, exact=[lam])[0]
    >>> reproduces(mo), reproduces(mo, freq_tol=0.001)
    (True, False)
    """
    if mode.match is None:
        return False
    fe, de, fr, dm = mode.match_freq, mode.decrement_error, mode.freq_error, mode.match_decrement
    if fe == 0 or mode.freq == 0 or de is None or fr is None or dm is None:
        return fe == mode.freq == 0
    return bool(abs(fr) <= freq_tol and abs(de) <= max(decrement_tol, decrement_rtol * abs(dm)))


#: A cluster of k ≥ 2 computed eigenvalues within |c|·(CLUSTER_EPS)^(1/k) of
#: their mean c, and isolated (no other eigenvalue within 3 times that
#: spread), is one defective eigenvalue c of multiplicity k split by rounding
#: (an eigenvalue of multiplicity k is perturbed by ~ε^(1/k)).
CLUSTER_EPS = 1e6 * np.finfo(float).eps


def _merge_defective(eigs: np.ndarray, known=None):
    """Clusters of a numerically split defective eigenvalue -> (values, multiplicities).

    ``known``: (re_lo, re_hi, im_hi) of the rectangle (and its mirror image) outside which eigenvalues were
    not computed (the band path): a cluster whose isolation reaches outside it is not merged."""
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
            if known is not None:
                ok &= ((c.real - 3 * spread >= known[0]) & (c.real + 3 * spread <= known[1])
                       & (np.abs(c.imag) + 3 * spread <= known[2]))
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
        With ``exact=``: the exact roots of the judged region, 0 ≤ f ≤ f_max
        and Re λ ≥ re_min (oscillatory only when ``oscillatory=True``), that
        no mode matches; each ``Mode`` is the exact root itself.
    match_tol : float
    re_min : float or None
        With ``exact=``: the left edge of the judged region (:func:`judged_region`).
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

    def with_sensitivity(self, S, names):
        """The table of :meth:`to_pandas` with a sensitivity column ``d_<name>`` (complex dλ/dp) per parameter.

        Parameters
        ----------
        S : array_like
            (number of modes, number of names) complex dλ/dp of the modes' eigenvalues in table order,
            e.g. ``ls.sensitivity(model, [mo.eigenvalue for mo in table], names)``.
        names : list of str
            The parameters, in the order of the columns of ``S``.

        Examples
        --------
        >>> import numpy as np
        >>> t = modes([-1.0 + 2j * np.pi * 10.0], 50.0)
        >>> t.with_sensitivity([[0.5 - 1j]], ["k"])["d_k"].tolist()
        [(0.5-1j)]
        """
        names = [names] if isinstance(names, str) else list(names)
        S = np.asarray(S, dtype=complex)
        if S.shape != (len(self), len(names)):
            raise SpecError(f"ModeTable.with_sensitivity: `S` must have shape ({len(self)}, {len(names)}) (modes, "
                            f"names); got {S.shape}")
        df = self.to_pandas()
        for j, n in enumerate(names):
            df["d_" + n] = S[:, j]
        return df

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
        (:func:`reproduces`), "matched, inaccurate", "ARTEFACT" (a mode of the judged region with no
        exact root within the matching distance) or "outside the judged region" (Re λ < re_min)."""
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
                    ok = reproduces(mo)
                    ln += (f"  {mo.match_freq:>9.3f} {mo.match_decrement:>9.4f} "
                           f"{100 * mo.freq_error:>7.2f} {(f'{de:.4f}' if np.isfinite(de) else '—'):>8}  "
                           + ("reproduced" if ok else "matched, inaccurate"))
                elif mo.artefact:
                    ln += (f"  {'—':>9} {'—':>9} {'':>7} {'':>8}  "
                           f"ARTEFACT (no exact root within {self.match_tol:.0%})")
                else:
                    ln += f"  {'—':>9} {'—':>9} {'':>7} {'':>8}  outside the judged region"
            if mo.multiplicity > 1:
                ln += f"  (×{mo.multiplicity})"
            lines.append(ln)
        if checked and self.missed:
            lines.append("  exact roots without a match: " + ", ".join(
                f"{mo.freq:.3f} Hz δ {mo.decrement:.4g}" for mo in self.missed))
        return "\n".join(lines)


def modes(lin_or_eigs, f_max: float = 50.0, *, oscillatory: bool = False, exact=None,
          match_tol: float = MATCH_TOL, re_min: Optional[float] = None, re_max: Optional[float] = None) -> ModeTable:
    """The modes with 0 ≤ f ≤ f_max, sorted by frequency.

    Oscillatory or real: a cluster of k ≥ 2 eigenvalues that lie within
    ``|c|·CLUSTER_EPS^(1/k)`` of their mean c (and are isolated from the
    others) is one defective eigenvalue split by rounding — the repeated
    real poles of a chain approximant come out of LAPACK with imaginary
    parts of order ε^(1/k)·|c| — and is reported once, as its mean, with
    ``multiplicity`` k; a real mean makes it a real mode (f = 0).

    A sparse linear model (``linearize(model, sparse=True)``) of
    :data:`BAND_MIN_STATES` states or more is not solved whole: sparse
    shift-invert Arnoldi solves (:func:`lpre_sym.core.spectral.band_eigenvalues`)
    find every eigenvalue of the judged region 0 ≤ f ≤ f_max,
    ``re_min`` ≤ Re λ ≤ a proven bound of the spectral abscissa, so the
    table holds the modes of that region only (a dense model's table also
    lists the band's modes left of ``re_min``). A dense model of more than
    :data:`DENSE_EIG_MAX` states is refused before any work.

    Parameters
    ----------
    lin_or_eigs : LinearModel or array_like of complex
        A linear model (its eigenvalues, or those of the judged region when
        it is large and sparse, are used) or eigenvalues.
    f_max : float
        Upper frequency in Hz.
    oscillatory : bool
        Leave out real roots (f = 0).
    exact : array_like of complex, optional
        The exact roots (e.g. :func:`lpre_sym.exact_spectrum` with the same
        ``f_max``). The modes of the judged region (:func:`judged_region`:
        0 ≤ f ≤ f_max, Re λ ≥ re_min) are then judged: modes and exact roots
        (upper half-plane) are paired one-to-one, nearest pairs first, when
        the relative distance ``|λ − μ| / |μ|`` is at most ``match_tol``
        (``.match``); a mode of the region without a pair is an
        ``.artefact``. Exact roots of the region that no mode reproduces
        are in ``.missed``. This is the check ``approximate(m, "auto")``
        passes.
    match_tol : float
        The matching distance, relative to |μ| (default :data:`MATCH_TOL`).
    re_min : float, optional
        The left edge of the judged region, that of the window the exact
        roots were searched in (default ``RE_MIN_PER_HZ · f_max``, the
        default of :func:`lpre_sym.exact_spectrum`): modes with
        Re λ < re_min are not judged (``artefact`` None).
    re_max : float, optional
        Only for the band solve of a large sparse model: the right edge of
        the region searched (default the proven bound of the spectral
        abscissa, :func:`lpre_sym.core.spectral.spectral_bounds`). A smaller
        value saves the shifts far right of the spectrum that the bound
        leaves; eigenvalues right of it are not looked for (unproven: give
        it only when the abscissa is known).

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
    scale, band, known = None, None, None
    if hasattr(lin_or_eigs, "eigenvalues"):
        eigs, scale, band, known = _model_eigs(lin_or_eigs, f_max, re_min, re_max)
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
    match_tol = check_range(match_tol, "match_tol", "modes", lo=0.0, hi=1.0, lo_open=True,
                            why="a relative distance between a mode and its exact root")
    oscillatory = check_bool(oscillatory, "oscillatory", "modes")
    re_min = check_real(re_min, "re_min", "modes", allow_none=True)
    if scale is None:
        scale = max(1.0, float(np.max(np.abs(eigs)))) if eigs.size else 1.0
    vals, mult = _merge_defective(_upper(eigs, scale), known)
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
        if band is not None and not in_region([lam], *band)[0]:
            continue          # (found around the region only to judge its clusters as the dense path does)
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
        f_max, re_min = judged_region(f_max, re_min)
        out, used = _match(out, ref, match_tol, f_max, re_min)
        judged = in_region(ref, f_max, re_min)
        for j, mu in enumerate(ref):
            fm = mu.imag / (2 * np.pi)
            if j in used or not judged[j] or (oscillatory and fm == 0):
                continue
            dec = -mu.real / fm if fm > 0 else (np.inf if mu.real < 0 else -np.inf)
            missed.append(Mode(complex(mu), float(fm), float(dec)))
    out.sort(key=lambda mo: (mo.freq, mo.eigenvalue.real))
    missed.sort(key=lambda mo: (mo.freq, mo.eigenvalue.real))
    return ModeTable(out, f_max=f_max, exact=ex, missed=missed, match_tol=match_tol, re_min=re_min)


def _model_eigs(lin, f_max, re_min, re_max=None):
    """(eigenvalues, scale or None) of a linear model for :func:`modes`: the judged region's by sparse
    shift-invert for a large sparse model, every eigenvalue otherwise (a large dense model refused)."""
    A = getattr(lin, "A", None)
    n = 0 if A is None else A.shape[0]
    name = getattr(lin, "name", "")
    if A is not None and not sp.issparse(A) and n > DENSE_EIG_MAX:
        raise SpectrumError(f"modes: linear model {name!r} has {n} states as dense matrices: every eigenvalue "
                            f"is a dense solve of order n³ (more than DENSE_EIG_MAX = {DENSE_EIG_MAX} states: "
                            "minutes to hours); linearize with sparse=True (ls.linearize(model, sparse=True)) "
                            "so that modes solves only the band 0 ≤ f ≤ f_max by sparse shift-invert")
    if A is None or not sp.issparse(A) or n < BAND_MIN_STATES:
        return lin.eigenvalues(), None, None, None
    if _as_real(f_max) is None or not np.isfinite(f_max) or f_max < 0:
        raise SpecError(f"modes: `f_max` must be a non-negative finite frequency in Hz, got {_shown(f_max)}")
    re_min = check_real(re_min, "re_min", "modes", allow_none=True)
    f_max, lo = judged_region(f_max, re_min)
    re_max = check_real(re_max, "re_max", "modes", allow_none=True)
    b = spectral_bounds(A, k=2)
    scale = max(1.0, float(np.max(np.abs(b.ritz), initial=0.0)))
    hi = b.abscissa if re_max is None else min(float(re_max), b.abscissa)
    if hi < lo:
        return np.zeros(0, complex), scale, (f_max, lo), None
    # a margin around the region: the defective-cluster rule (_merge_defective) sees the neighbours there
    lo_m, im_m = lo - 0.25 * max(abs(lo), 1.0), 2 * np.pi * f_max * 1.25 + 1.0
    try:
        ev = band_eigenvalues(A, lo_m, max(hi, lo), im_m, max_shifts=MAX_SHIFTS)
    except RuntimeError as exc:
        raise SpectrumError(f"modes: linear model {name!r}: the band solve of the region 0 ≤ f ≤ {f_max:g} Hz, "
                            f"{lo:g} ≤ Re λ ≤ {hi:g} (the right edge the proven abscissa bound) stopped: {exc}; "
                            f"ask for less: a smaller f_max, a larger re_min, or re_max= at the known abscissa "
                            "(modes(lin, f_max=..., re_min=..., re_max=...))") from None
    eta = 1e-8 * max(1.0, abs(lo_m), abs(hi), im_m)
    ev = np.concatenate([ev, np.conj(ev[ev.imag > eta])])          # both halves, as the dense path has them
    return ev, scale, (f_max, lo), (lo_m, max(hi, lo), im_m)


def _match(ms: List[Mode], ref: np.ndarray, tol: float, f_max: float, re_min: float):
    """Pair modes with exact roots one-to-one, nearest first, within the relative distance tol; the modes of
    the judged region without a pair are artefacts."""
    lam = np.array([mo.eigenvalue for mo in ms], dtype=complex)
    checked = in_region(lam, f_max, re_min)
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

