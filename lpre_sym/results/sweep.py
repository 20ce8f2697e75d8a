"""A stability map: :class:`SweepResult`, per point the steady state, the eigenvalues and their summary.

Saved and loaded as npz, csv or json (:meth:`SweepResult.save`,
:meth:`SweepResult.load`), converted to xarray, drawn by
:func:`lpre_sym.plots.plot_sweep`; with the model still attached it refines
the stability boundary between grid points (:meth:`SweepResult.boundary`).
"""

from __future__ import annotations

import csv
import errno
import io
import json
import math
import os
import stat
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..core.io import atomic_write
from ..core.modal import band_metrics
from ..core.newton import NEWTON_FAILED, NONFINITE_START, NOT_CONVERGED, OK
from ..errors import ArgumentTypeError, LpreError, ModelError, OutputExistsError, OutputWriteError, SpecError, \
    require, suggest
from ..plots.figure import savefig_atomic
from ..plots.sweep import plot_sweep
from .modes import judged_region, modes

__all__ = ["SweepResult", "REASONS"]

# failure codes of a point (SweepResult.status): the core Newton's, then the linearisation's
_OK, _NONFINITE_START, _NEWTON_FAILED, _NOT_CONVERGED = OK, NONFINITE_START, NEWTON_FAILED, NOT_CONVERGED


_SINGULAR_GZ, _NONFINITE_JAC, _EXACT_FAILED, _EXECUTOR_FAILED, _TASK_FAILED = 4, 5, 6, 7, 8


_REASONS = {
    _OK: "ok",
    _NONFINITE_START: "the equations are not finite at the start values",
    _NEWTON_FAILED: "the Newton step or line search failed (singular Jacobian or non-finite residual)",
    _NOT_CONVERGED: "Newton did not reach the residual tolerance",
    _SINGULAR_GZ: "the algebraic Jacobian dg/dz is singular at the steady state (not index 1 there)",
    _NONFINITE_JAC: "the Jacobian is not finite at the steady state",
    _EXACT_FAILED: "the exact spectrum could not be computed",
    _EXECUTOR_FAILED: "the executor failed on this point's chunk, never computed (a worker died or the task was lost)",
    _TASK_FAILED: "the task of this point's chunk raised an error on the executor, never computed (notes say which)",
}


_band_metrics = band_metrics  # the core's: the smallest decrement over the modes in the band, per row
_BLOCK_BYTES = 1 << 20   # rows of eigenvalues per block of the summaries (SweepResult.__post_init__)


@dataclass
class SweepResult:
    """A stability map: per point, the steady state, the eigenvalues and their summary.

    Attributes
    ----------
    names : list of str
        The swept parameters (or inputs), in column order.
    points : numpy.ndarray
        (npoints, nparams) values. For a grid, every combination, the first
        key varying slowest (``points.reshape(*shape, nparams)`` is the grid).
    eigenvalues : numpy.ndarray
        (npoints, nstates) complex, each row sorted by descending real part
        (then descending imaginary part); NaN rows at failed points. With
        ``exact=True`` and no ``approx``, the exact roots (upper half-plane,
        in the window) padded with NaN.
    stable : numpy.ndarray
        (npoints,) bool: converged and every eigenvalue with Re λ < 0; with
        ``exact=True`` the certified verdict of :func:`lpre_sym.stability`
        per point (no root of the exact system in the whole half-plane
        Re λ ≥ 0, not only in the window). At a failed point (``converged``
        False) it is False, meaning "not shown stable", not "unstable":
        :attr:`verdict` tells the three apart.
    verdict : numpy.ndarray
        (npoints,) str: ``"stable"``, ``"unstable"`` (converged and not
        stable) or ``"failed"`` (no steady state, linearisation or exact
        spectrum there, or never computed: the executor lost the point's
        chunk, status 7 or 8; :meth:`reason` says why).
    converged : numpy.ndarray
        (npoints,) bool: the steady state, linearisation (and exact spectrum)
        succeeded there.
    status : numpy.ndarray
        (npoints,) int failure code, 0 where converged (:meth:`reason`).
    rightmost : numpy.ndarray
        The largest real part per point (s⁻¹).
    margin : numpy.ndarray
        The decrement δ = −Re λ / f of the least-damped mode within
        0 ≤ f ≤ f_max per point (−inf for a growing real root, +inf when the
        band holds only decaying real roots, NaN if it holds no root).
    least_damped : numpy.ndarray
        That mode's eigenvalue per point (complex, NaN where none).
    steady : numpy.ndarray
        (npoints, nx + nz) steady states, columns ``steady_names``; NaN rows
        where the steady state failed.
    residual, iterations : numpy.ndarray
        Final scaled residual and Newton iterations per point.
    exact_eigenvalues : numpy.ndarray or None
        With ``exact=True``: (npoints, kmax) complex exact roots per point,
        padded with NaN (:meth:`exact_roots` gives row i without padding).
    exact_stable : numpy.ma.MaskedArray or None
        With ``exact=True``: the certified verdict per point, masked where
        the point failed (no verdict there).
    axes : dict or None
        For a grid: the values of each axis, by name.
    notes : list of str
        What the run should tell the caller (chunks an executor lost, and
        those it lost and computed again).
    """

    names: List[str]
    points: np.ndarray
    eigenvalues: np.ndarray
    converged: np.ndarray
    status: np.ndarray
    steady: np.ndarray
    steady_names: List[str]
    states: List[str]
    residual: np.ndarray
    iterations: np.ndarray
    f_max: float
    approx: Any = None
    axes: Optional[Dict[str, np.ndarray]] = None
    exact_eigenvalues: Optional[np.ndarray] = None
    model_name: str = ""
    _evaluator: Any = field(default=None, repr=False, compare=False)
    units: Dict[str, Optional[str]] = field(default_factory=dict)
    exact_stable: Optional[np.ndarray] = None
    notes: List[str] = field(default_factory=list)

    def __post_init__(self):
        ev = self.eigenvalues
        N = ev.shape[0]
        self.rightmost = np.empty(N)
        self.margin, self.least_damped = np.empty(N), np.empty(N, dtype=complex)
        # row by row in blocks: the summaries' temporaries are a few of the eigenvalue array's size each,
        # so a block of rows bounds them (the peak memory of a large sweep is its result's)
        step = max(1, _BLOCK_BYTES // max(1, 16 * ev.shape[1]))
        for a in range(0, N, step):
            blk, ok = ev[a:a + step], self.converged[a:a + step]
            with np.errstate(invalid="ignore"):
                re = np.where(np.isfinite(blk), blk.real, -np.inf)
                self.rightmost[a:a + step] = np.where(ok, re.max(axis=1, initial=-np.inf), np.nan)
            del re
            self.margin[a:a + step], self.least_damped[a:a + step] = _band_metrics(blk, self.f_max)
        self.stable = self.converged & (np.nan_to_num(self.rightmost, nan=np.inf) < 0)
        if self.exact_stable is not None:
            # exact=True: the certified verdict on the whole half-plane (lpre_sym.stability), not the window;
            # masked where the point failed, so that a failed point never reads as certified-unstable
            ex = np.ma.filled(np.ma.asarray(self.exact_stable), False).astype(bool)
            self.exact_stable = np.ma.masked_array(ex & self.converged, mask=~self.converged)
            self.stable = self.converged & ex
        self.verdict = np.where(~self.converged, "failed", np.where(self.stable, "stable", "unstable"))
        self.margin[~self.converged] = np.nan

    def __getstate__(self):
        # the boundary refiner holds the model (CasADi SX does not pickle): a pickled result drops it
        return {k: v for k, v in self.__dict__.items() if k != "_evaluator"}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._evaluator = None

    # -- views ------------------------------------------------------------------
    @property
    def npoints(self) -> int:
        return self.points.shape[0]

    @property
    def shape(self) -> Optional[Tuple[int, ...]]:
        """The grid's shape (len of each axis, in key order), or None for points=."""
        return None if self.axes is None else tuple(len(v) for v in self.axes.values())

    def __len__(self):
        return self.npoints

    def reason(self, i: int) -> str:
        """Why point ``i`` failed (``"failed: …"``), or ``"ok"`` if it did not.

        Parameters
        ----------
        i : int
            Index of the point (row of :attr:`points`).

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("m"); c = m.parameter("c", 1.0); x = m.state("x", 1.0); m.ode(x, c - x**2)
        >>> sw = ls.sweep(m, {"c": [1.0, -1.0]}, on_error="mask")     # no steady state for c < 0
        >>> sw.verdict.tolist(), sw.stable.tolist()
        (['stable', 'failed'], [True, False])
        >>> sw.reason(1).startswith("failed: ")
        True
        """
        code = int(self.status[i])
        return _REASONS[code] if code == _OK else "failed: " + _REASONS[code]

    def point(self, i: int) -> Dict[str, float]:
        """Point ``i`` as {name: value}.

        Parameters
        ----------
        i : int
            Index of the point (row of :attr:`points`).
        """
        return {n: float(v) for n, v in zip(self.names, self.points[i])}

    def modes(self, i: int, f_max: Optional[float] = None):
        """The modes of point ``i`` with 0 ≤ f ≤ f_max: a :class:`lpre_sym.ModeTable` sorted by frequency.

        With ``exact=True`` the modes of the approximated model are checked against the point's exact
        roots: each has ``.match`` and ``.artefact``, and the table lists the exact roots it misses.

        Parameters
        ----------
        i : int
            Index of the point (row of :attr:`points`).
        f_max : float, optional
            Upper end of the frequency band (Hz); default: the sweep's ``f_max``.
        """
        ev = self.eigenvalues[i]
        fm = self.f_max if f_max is None else f_max
        if self.exact_eigenvalues is None:
            return modes(ev[np.isfinite(ev)], fm)
        # judged where the exact roots were searched: exact_spectrum's default window for the sweep's f_max
        return modes(ev[np.isfinite(ev)], fm, exact=self.exact_roots(i), re_min=judged_region(self.f_max)[1])

    @property
    def artefacts(self) -> Optional[np.ndarray]:
        """With ``exact=True``: per point, the number of the approximated model's oscillatory modes in
        0..f_max that no exact root reproduces (artefacts of the approximation); −1 where the point
        did not converge. None without exact roots."""
        if self.exact_eigenvalues is None:
            return None
        out = np.full(self.npoints, -1, dtype=int)
        for i in np.flatnonzero(self.converged):
            out[i] = sum(1 for mo in self.modes(int(i)) if mo.artefact and mo.freq > 0)
        return out

    def exact_roots(self, i: int) -> np.ndarray:
        """The exact roots of point ``i`` (``exact=True`` only), without padding.

        Parameters
        ----------
        i : int
            Index of the point (row of :attr:`points`).

        Raises
        ------
        SpecError
            If the sweep was run without ``exact=True``.
        """
        if self.exact_eigenvalues is None:
            raise SpecError("this sweep was run without exact=True; rerun with exact=True for exact roots")
        ev = self.exact_eigenvalues[i]
        return ev[np.isfinite(ev)]

    def grid(self, values) -> np.ndarray:
        """Per-point ``values`` reshaped to the grid (axes in key order).

        Parameters
        ----------
        values : array_like
            One entry (or row) per point, in the order of :attr:`points`; trailing dimensions are kept.

        Returns
        -------
        numpy.ndarray
            Of shape ``self.shape + values.shape[1:]``.

        Raises
        ------
        SpecError
            If the sweep was run on ``points=``, not a grid.
        """
        if self.axes is None:
            raise SpecError("this sweep was run on points=, not a grid; it has no grid shape")
        values = np.asarray(values)
        return values.reshape(self.shape + values.shape[1:])

    # -- the stability boundary --------------------------------------------------------
    def _plane(self, param_x, param_y):
        if self.axes is None:
            raise ModelError("boundary: needs a sweep over a grid of two parameters, not points=")
        for p in (param_x, param_y):
            if p not in self.axes:
                raise ModelError(f"boundary: {p!r} is not an axis of this sweep (axes: "
                                 f"{', '.join(self.axes)})" + suggest(p, self.axes))
        if param_x == param_y:
            raise ModelError("boundary: param_x and param_y must differ")
        others = [n for n in self.axes if n not in (param_x, param_y) and len(self.axes[n]) > 1]
        if others:
            raise ModelError(f"boundary: the grid also varies {', '.join(map(repr, others))}; sweep two "
                             "parameters (the others fixed) for a boundary in their plane")
        names = list(self.axes)
        ix, iy = names.index(param_x), names.index(param_y)
        shape = self.shape
        idx = np.arange(self.npoints).reshape(shape)
        sel = [slice(None) if k in (ix, iy) else 0 for k in range(len(shape))]
        idx = idx[tuple(sel)]
        if ix > iy:
            idx = idx.T
        return idx, ix, iy  # idx[i, j]: point with axes[param_x][i], axes[param_y][j]

    def boundary(self, param_x: str, param_y: str, *, xtol: float = 1e-9, max_bisect: int = 60) -> np.ndarray:
        """The points where the rightmost root crosses the imaginary axis, in the (x, y) plane.

        For every pair of converged grid neighbours (along either axis) whose
        stability differs, the segment between them is bisected: each step is
        a steady state (solved as the grid's points are, from the model's
        start values) and the eigenvalues at the midpoint, all segments at
        once. The bracket shrinks to ``xtol`` times the segment's length.

        Parameters
        ----------
        param_x, param_y : str
            Two axes of the grid (the others must have one value).
        xtol : float, keyword-only
            Relative size of the final bracket.
        max_bisect : int, keyword-only
            Bisection steps at most.

        Returns
        -------
        numpy.ndarray
            (M, 2) crossing points (x, y), one per grid edge that changes
            stability (edges along x first, then along y; each in grid order).
            Edges whose midpoint steady state fails are left out.

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("m"); a = m.parameter("a", -1.0); b = m.parameter("b", 0.0)
        >>> x = m.state("x"); m.ode(x, a * x + b)
        >>> sw = ls.sweep(m, {"a": [-1.0, 0.5], "b": [0.0, 1.0]})
        >>> bd = sw.boundary("a", "b")       # a = 0 crosses, at b = 0 and b = 1
        >>> np.allclose(bd, [[0.0, 0.0], [0.0, 1.0]], atol=1e-8)
        True
        """
        idx, ix, iy = self._plane(param_x, param_y)
        if self._evaluator is None:
            raise SpecError("this result has no model attached (loaded from a file?); rerun sweep() to refine")
        st, cv = self.stable, self.converged
        pairs: List[Tuple[int, int]] = []
        for axis in (0, 1):
            a = idx[:-1, :] if axis == 0 else idx[:, :-1]
            b = idx[1:, :] if axis == 0 else idx[:, 1:]
            a, b = a.ravel(), b.ravel()
            ch = cv[a] & cv[b] & (st[a] != st[b])
            pairs.extend(zip(a[ch], b[ch]))
        cx, cy = self.names.index(param_x), self.names.index(param_y)
        if not pairs:
            return np.zeros((0, 2))
        ia = np.array([p[0] for p in pairs])
        ib = np.array([p[1] for p in pairs])
        lo = self.points[ia].copy()  # the stable end
        hi = self.points[ib].copy()
        swap = ~st[ia]
        lo[swap], hi[swap] = self.points[ib[swap]], self.points[ia[swap]]
        alive = np.ones(len(pairs), dtype=np.bool_)
        length0 = np.linalg.norm(hi - lo, axis=1)
        for _ in range(max_bisect):
            length = np.linalg.norm(hi - lo, axis=1)
            todo = np.flatnonzero(alive & (length > xtol * length0))
            if todo.size == 0:
                break
            mid = 0.5 * (lo[todo] + hi[todo])
            stable_mid, conv_mid, _ = self._evaluator(mid)   # each midpoint solved as the grid's points are
            alive[todo[~conv_mid]] = False
            lo[todo[conv_mid & stable_mid]] = mid[conv_mid & stable_mid]
            hi[todo[conv_mid & ~stable_mid]] = mid[conv_mid & ~stable_mid]
        out = 0.5 * (lo + hi)[alive]
        return out[:, [cx, cy]]

    # -- figures and files ------------------------------------------------------------
    def plot(self, ax=None, *, param_x: Optional[str] = None, param_y: Optional[str] = None, boundary: bool = True,
             levels: Optional[Sequence[float]] = None, path=None, overwrite: bool = False):
        """The map as a figure: stable / unstable regions, decrement contours, the boundary.

        See :func:`lpre_sym.plots.plot_sweep`, which draws it; the failed points (no steady state,
        :attr:`verdict` ``"failed"``) are drawn over it in grey, labelled "failed", so that they never
        read as unstable.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Draw into existing axes (default: a new figure).
        param_x, param_y : str, optional
            The swept names on the axes of a map (default: the first two that vary).
        boundary : bool, optional
            Refine and draw the stability boundary (default True; needs the result's model).
        levels : sequence of float, optional
            Contour levels of the decrement (default: round numbers inside the data).
        path : str or os.PathLike, optional
            Also write the figure there, atomically (format by suffix).
        overwrite : bool, optional
            Replace an existing file at ``path`` (default False: an existing file is an error).

        Returns
        -------
        matplotlib.axes.Axes
        """
        ax = plot_sweep(self, ax=ax, param_x=param_x, param_y=param_y, boundary=boundary, levels=levels)
        self._mark_failed(ax, param_x, param_y)
        if path is not None:
            savefig_atomic(ax.figure, path, overwrite=overwrite)
        return ax

    def _mark_failed(self, ax, param_x, param_y):
        """Grey over the failed points of the figure :func:`lpre_sym.plots.plot_sweep` drew (its layout)."""
        from matplotlib.colors import ListedColormap
        from matplotlib.patches import Patch

        bad = ~np.asarray(self.converged, dtype=bool)
        if not bad.any():
            return
        grey, label = "0.6", f"failed ({int(bad.sum())} point(s): no steady state or spectrum)"
        varying = [n for n in (self.axes or {}) if len(self.axes[n]) > 1]
        if self.axes is not None and (len(varying) >= 2 or (param_x and param_y)):
            px = param_x or varying[0]
            py = param_y or (varying[1] if varying[1] != px else varying[0])
            idx, _, _ = self._plane(px, py)
            cells = np.ma.masked_array(np.ones(idx.shape), mask=~bad[idx]).T
            ax.pcolormesh(self.axes[px], self.axes[py], cells, cmap=ListedColormap([grey]), shading="nearest")
            handles = ax.get_legend().legend_handles if ax.get_legend() else []
            ax.legend(handles=list(handles) + [Patch(color=grey, label=label)], loc="best", fontsize=8)
            ax.set_title(ax.get_title().replace("unstable (red)", "unstable (red) / failed (grey)"), fontsize=9)
        elif self.axes is not None and len(varying) == 1:
            j = self.names.index(varying[0])
            ax.fill_between(self.points[:, j], 0, 1, where=bad, color=grey, transform=ax.get_xaxis_transform(),
                            label=label)
            ax.legend(loc="best", fontsize=8)
        else:
            x = self.points[:, 0]
            y = self.points[:, 1] if self.points.shape[1] > 1 else np.zeros(self.npoints)
            ax.scatter(x[bad], y[bad], marker="x", color=grey, s=12, label=label)
            ax.legend(loc="best", fontsize=8)

    def as_dict(self) -> Dict[str, Any]:
        """Plain arrays by name (what :meth:`save` writes)."""
        d = dict(names=np.array(self.names), points=self.points, eigenvalues=self.eigenvalues,
                 stable=self.stable, converged=self.converged, status=self.status, rightmost=self.rightmost,
                 margin=self.margin, least_damped=self.least_damped, steady=self.steady,
                 steady_names=np.array(self.steady_names), states=np.array(self.states),
                 residual=self.residual, iterations=self.iterations, f_max=np.array(self.f_max))
        if self.axes is not None:
            for n, v in self.axes.items():
                d[f"axis:{n}"] = v
        d["verdict"] = np.asarray(self.verdict, dtype=str)
        if self.exact_eigenvalues is not None:
            d["exact_eigenvalues"] = self.exact_eigenvalues
        if self.exact_stable is not None:   # False where masked (a failed point): converged says which
            d["exact_stable"] = np.ma.filled(self.exact_stable, False).astype(bool)
        d["model_name"] = np.array(self.model_name)
        d["approx"] = np.array(json.dumps(self.approx, default=str))
        d["units"] = np.array(json.dumps(self.units))
        return d

    def save(self, path, *, format: Optional[str] = None, overwrite: bool = False) -> str:
        """Write the map to ``.npz``, ``.csv`` or ``.json`` (by suffix), atomically.

        CSV: one row per point — the swept values, converged, stable,
        rightmost, margin, then ``re_k``/``im_k`` of each eigenvalue, and the
        :attr:`verdict` (stable, unstable or failed) last. JSON: the
        arrays of :meth:`as_dict` as lists, complex numbers as [re, im], NaN
        and inf as null and "inf"/"-inf". An existing file is kept unless
        ``overwrite=True`` (then it is replaced atomically).

        Parameters
        ----------
        path : str or os.PathLike
            The file to write.
        format : {"npz", "csv", "json"}, optional
            The file format (case-insensitive); default: from the suffix of ``path``.
        overwrite : bool, optional
            Replace an existing file (default False).

        Returns
        -------
        str
            The path written.

        Raises
        ------
        OutputExistsError
            ``path`` exists and ``overwrite`` is false (also a ``FileExistsError``).
        OutputWriteError
            ``path`` cannot be written (also an ``OSError`` with its
            ``errno``): its directory does not exist or is read-only, the disk
            is full. The message names ``path`` and says why; nothing is left
            at ``path`` (nor a temporary beside it).
        SpecError
            The format is not npz, csv or json.

        Examples
        --------
        >>> sw.save("map.npz")   # doctest: +SKIP
        """
        path = _path_arg(path, "SweepResult.save")
        fmt = (format or Path(path).suffix.lstrip(".")).lower()
        if not overwrite and os.path.lexists(path):   # before the work of formatting
            raise OutputExistsError(f"SweepResult.save: {path!r} exists; pass overwrite=True to replace it, "
                                    "or choose another path")
        if fmt not in ("npz", "csv", "json"):
            raise SpecError(f"cannot save a sweep as {fmt!r} ({path!r}): use a path ending in .npz, .csv or .json "
                            "(or format='npz' | 'csv' | 'json')")
        where = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(where):   # before the work of formatting too
            code = errno.ENOTDIR if os.path.exists(where) else errno.ENOENT
            raise _save_error(path, OSError(code, os.strerror(code), where))
        if fmt == "npz":
            d = self.as_dict()
            _save_file(path, lambda f: np.savez(f, **d), binary=True, overwrite=overwrite)
        elif fmt == "csv":
            _save_file(path, self._csv_text(), binary=False, overwrite=overwrite)
        else:
            text = json.dumps({k: _jsonable(v) for k, v in self.as_dict().items()}, allow_nan=False)
            _save_file(path, text, binary=False, overwrite=overwrite)
        return path

    def _csv_text(self) -> str:
        """The CSV of :meth:`save`: a row per point."""
        buf = io.StringIO()
        w = csv.writer(buf)
        ncol = self.eigenvalues.shape[1]
        w.writerow(list(self.names) + ["converged", "stable", "rightmost", "margin"]
                   + [f"{p}_{k + 1}" for k in range(ncol) for p in ("re", "im")] + ["verdict"])
        for i in range(self.npoints):
            ev = self.eigenvalues[i]
            w.writerow([repr(float(v)) for v in self.points[i]]
                       + [int(self.converged[i]), int(self.stable[i]), repr(float(self.rightmost[i])),
                          repr(float(self.margin[i]))]
                       + [repr(float(x)) for e in ev for x in (e.real, e.imag)] + [str(self.verdict[i])])
        return buf.getvalue()

    def __repr__(self):
        return (f"<SweepResult {self.model_name!r}: {self.npoints} points over {', '.join(self.names)}; "
                f"{int(self.stable.sum())} stable, {self._failed_text()}>")

    def _failed_text(self) -> str:
        """'k failed' and, apart, the points an executor never computed (not failed steady states)."""
        never = int(np.isin(self.status, (_EXECUTOR_FAILED, _TASK_FAILED)).sum())
        text = f"{int((~self.converged).sum()) - never} failed"
        return text + (f", {never} never computed (executor failed: see notes)" if never else "")

    # -- labelled arrays, files, notebooks ------------------------------------------------
    def to_xarray(self):
        """The map as an :class:`xarray.Dataset`, one coordinate per swept parameter.

        For a grid the dimensions are the swept names (the grid's axes, in key
        order) and every per-point quantity is reshaped onto them; for
        ``points=`` the dimension is ``point`` and each swept name is a
        coordinate along it. Data variables: ``stable``, ``verdict``, ``converged``,
        ``status``, ``rightmost``, ``margin``, ``least_damped``, ``residual``,
        ``iterations``, ``eigenvalues`` (with a ``mode`` dimension), ``steady``
        (with a ``variable`` dimension named by :attr:`steady_names`) and, with
        ``exact=True``, ``exact_eigenvalues`` (dimension ``exact_mode``).
        Units of the swept parameters are in each coordinate's ``attrs``.

        Raises
        ------
        MissingDependencyError
            xarray is not installed (``pip install 'lpre_sym[xarray]'``).

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("m"); a = m.parameter("a", -1.0, unit="1/s"); b = m.parameter("b", 0.0)
        >>> x = m.state("x"); m.ode(x, a * x + b)
        >>> ds = ls.sweep(m, {"a": [-1.0, 0.5], "b": [0.0, 1.0, 2.0]}).to_xarray()
        >>> dict(ds.sizes), ds["a"].attrs["units"]
        ({'a': 2, 'b': 3, 'mode': 1, 'variable': 1}, '1/s')
        >>> ds["stable"].sel(a=-1.0).values.tolist()
        [True, True, True]
        """

        xr = require("xarray", "xarray", "SweepResult.to_xarray()")
        if self.axes is not None:
            dims = list(self.axes)
            coords = {n: (n, np.asarray(self.axes[n], dtype=float)) for n in dims}

            def shaped(v):
                return self.grid(v)
        else:
            dims = ["point"]
            coords = {"point": ("point", np.arange(self.npoints))}
            coords.update({n: ("point", self.points[:, j]) for j, n in enumerate(self.names)})

            def shaped(v):
                return np.asarray(v)
        data = {k: (dims, shaped(getattr(self, k))) for k in
                ("stable", "verdict", "converged", "status", "rightmost", "margin", "least_damped", "residual",
                 "iterations")}
        data["eigenvalues"] = (dims + ["mode"], shaped(self.eigenvalues))
        data["steady"] = (dims + ["variable"], shaped(self.steady))
        coords["mode"] = ("mode", np.arange(self.eigenvalues.shape[1]))
        coords["variable"] = ("variable", np.array(self.steady_names, dtype=str))
        if self.exact_eigenvalues is not None:
            data["exact_eigenvalues"] = (dims + ["exact_mode"], shaped(self.exact_eigenvalues))
        ds = xr.Dataset(data, coords=coords,
                        attrs={"model": self.model_name, "f_max_hz": self.f_max,
                               "approx": json.dumps(self.approx, default=str)})
        for n in self.names:
            if self.units.get(n):
                ds[n].attrs["units"] = self.units[n]
        ds["rightmost"].attrs["units"] = "1/s"
        ds["margin"].attrs["long_name"] = "decrement of the least-damped mode in the band"
        ds["status"].attrs["meaning"] = "; ".join(f"{k}: {v}" for k, v in _REASONS.items())
        ds["stable"].attrs["meaning"] = "False at a failed point too: see verdict (stable, unstable, failed)"
        return ds

    @classmethod
    def load(cls, path) -> "SweepResult":
        """Read a map written by :meth:`save` (``.npz`` or ``.json``).

        The loaded result has every array :meth:`save` wrote (the derived
        ``stable``, ``margin`` … are recomputed from them and equal the saved
        ones) but no model attached, so :meth:`boundary` needs a new
        :func:`sweep`. A ``.csv`` holds only the summary columns and cannot be
        loaded back.

        Parameters
        ----------
        path : str or os.PathLike
            A ``.npz`` or ``.json`` file written by :meth:`save`.

        Raises
        ------
        SpecError
            An unknown suffix, a CSV file, or a file that is not a saved
            sweep: missing, a directory, unreadable, empty, truncated, of
            another format, or with fields of the wrong kind or shape. The
            message names ``path`` and what is wrong with it.

        Examples
        --------
        >>> import os, tempfile
        >>> import lpre_sym as ls
        >>> m = ls.Model("m"); a = m.parameter("a", -1.0); x = m.state("x"); m.ode(x, a * x)
        >>> sw = ls.sweep(m, {"a": [-1.0, 0.5]})
        >>> path = sw.save(os.path.join(tempfile.mkdtemp(), "map.json"))
        >>> SweepResult.load(path).stable.tolist()
        [True, False]
        """
        path = _path_arg(path, "SweepResult.load")
        fmt = Path(path).suffix.lstrip(".").lower()
        if fmt == "csv":
            raise SpecError(f"{path!r}: a CSV sweep holds only the summary columns and cannot be loaded back; "
                            "save as .npz or .json to load it again")
        if fmt not in ("npz", "json"):
            raise SpecError(f"cannot load a sweep from {path!r}: use a .npz or .json file written by save()")
        return cls(**_Saved(path, fmt, _read_saved(path, fmt)).fields())

    def _repr_html_(self) -> str:
        import html

        rows = []
        for j, n in enumerate(self.names):
            col = self.points[:, j]
            u = self.units.get(n) or ""
            rows.append(f"<tr><td>{html.escape(n)}</td><td>{html.escape(u)}</td><td>{col.min():.6g}</td>"
                        f"<td>{col.max():.6g}</td><td>{len(np.unique(col))}</td></tr>")
        shape = "points" if self.axes is None else "grid " + " × ".join(str(k) for k in self.shape or ())
        return (f"<div><b>SweepResult</b> {html.escape(self.model_name)}: {self.npoints} points ({shape}), "
                f"{int(self.stable.sum())} stable, {int((~self.stable & self.converged).sum())} unstable, "
                f"{html.escape(self._failed_text())}; band 0…{self.f_max:g} Hz, approximation "
                f"{html.escape(str(self.approx))}<table><thead><tr><th>parameter</th><th>unit</th><th>min</th>"
                f"<th>max</th><th>values</th></tr></thead><tbody>{''.join(rows)}</tbody></table></div>")


def _jsonable(v):
    a = np.asarray(v)

    def num(x):
        x = float(x)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x

    if a.dtype.kind == "c":
        return np.vectorize(lambda z: [num(z.real), num(z.imag)], otypes=[object])(a).tolist()
    if a.dtype.kind in "fi":
        return np.vectorize(num, otypes=[object])(a).tolist() if a.ndim else num(a)
    if a.dtype.kind == "b":
        return a.tolist()
    return a.tolist()


def _unjson(v):
    """Undo :func:`_jsonable` for numbers: null -> nan, "inf"/"-inf" -> ±inf (nested lists)."""
    if isinstance(v, list):
        return [_unjson(x) for x in v]
    if v is None:
        return math.nan
    if isinstance(v, str) and v in ("inf", "-inf"):
        return math.inf if v == "inf" else -math.inf
    return v


_atomic_write = atomic_write

REASONS = _REASONS


# -- files: the user's path in every message, nothing half-written, no library error ----------------------

def _path_arg(path, who: str) -> str:
    """``path`` as a str, or an :class:`ArgumentTypeError` naming the argument."""
    try:
        out = os.fspath(path)
    except TypeError:
        raise ArgumentTypeError(f"{who}: `path` must be a str or os.PathLike, got {type(path).__name__}") from None
    return os.fsdecode(out)


def _save_file(path: str, write, *, binary: bool, overwrite: bool) -> None:
    """:func:`lpre_sym.core.io.atomic_write`, its failures as :class:`OutputWriteError` naming ``path``."""
    try:
        _atomic_write(path, write, binary=binary, overwrite=overwrite)
    except OutputExistsError:
        raise
    except OSError as exc:
        raise _save_error(path, exc) from None


def _save_error(path: str, exc: OSError) -> OutputWriteError:
    """Why ``path`` could not be written, and what to do (the path given, never a temporary)."""
    code: Optional[int] = getattr(exc, "errno", None)
    if isinstance(exc, LpreError) and repr(path) in str(exc):   # the core's message already names it
        return OutputWriteError(f"SweepResult.save: {exc}", code, path, getattr(exc, "strerror", None))
    where = os.path.dirname(path) or "."
    why = {
        errno.ENOENT: f"the directory {where!r} does not exist; create it, or give a path in an existing directory",
        errno.ENOTDIR: f"{where!r} is not a directory; give a path in a directory",
        errno.EACCES: f"the directory {where!r} is not writable (permission denied); give a writable directory",
        errno.EPERM: f"the directory {where!r} is not writable (operation not permitted); give a writable directory",
        errno.EROFS: f"{where!r} is on a read-only file system; give a path on a writable one",
        errno.ENOSPC: f"the disk holding {where!r} is full; free some space, or give a path on another disk",
        errno.EISDIR: f"{path!r} is a directory; give a file name",
    }.get(code if code is not None else -1, f"{getattr(exc, 'strerror', None) or exc}; give another path")
    return OutputWriteError(f"SweepResult.save: cannot write {path!r}: {why} (nothing was written there)", code,
                            path, getattr(exc, "strerror", None))


_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError, struct.error,
                NotImplementedError, RuntimeError, MemoryError, TypeError, OverflowError, IndexError)


def _sniff(head: bytes) -> str:
    """What a file's first bytes look like, for a message."""
    if head.startswith(b"\x93NUMPY"):
        return "a single .npy array (numpy.save), not the .npz archive of SweepResult.save"
    if head.lstrip()[:1] in (b"{", b"["):
        return "JSON text (give it a .json suffix if SweepResult.save wrote it)"
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return "a zip archive (give it a .npz suffix if SweepResult.save wrote it)"
    for magic, kind in ((b"\x89PNG", "a PNG image"), (b"%PDF", "a PDF document"), (b"\x1f\x8b", "gzip data"),
                        (b"\x80", "a pickle")):
        if head.startswith(magic):
            return kind
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return "binary data"
    return "text"


def _read_saved(path: str, fmt: str):
    """The raw content of a saved sweep: npz arrays or parsed JSON (a house error for every broken file)."""
    who = f"SweepResult.load: {path!r}"
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise SpecError(f"{who} does not exist; give the path of a .npz or .json file written by "
                        "SweepResult.save()") from None
    except OSError as exc:
        raise SpecError(f"{who} cannot be read ({exc.strerror or exc}); check the path and its permissions") from None
    if stat.S_ISDIR(st.st_mode):
        raise SpecError(f"{who} is a directory; give the path of a .npz or .json file written by SweepResult.save()")
    if st.st_size == 0:
        raise SpecError(f"{who} is empty (0 bytes), not a saved sweep (an interrupted copy?); save the sweep again")
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
        if fmt == "npz":
            if not head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
                raise SpecError(f"{who} is not a .npz archive written by SweepResult.save(): it holds {_sniff(head)}")
            with np.load(path, allow_pickle=False) as f:
                return {k: f[k] for k in f.files}
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except SpecError:
        raise
    except RecursionError:
        raise SpecError(f"{who} is not a saved sweep: its JSON is nested too deeply to read") from None
    except UnicodeDecodeError:
        raise SpecError(f"{who} is not a .json file written by SweepResult.save(): it holds {_sniff(head)}") from None
    except _READ_ERRORS as exc:
        if isinstance(exc, ValueError) and "allow_pickle" in str(exc):
            raise SpecError(f"{who} is not a saved sweep: it holds pickled Python objects, which are not loaded "
                            "(a saved sweep holds plain arrays only)") from None
        state = "truncated or damaged" if fmt == "npz" else "not valid JSON"
        raise SpecError(f"{who} cannot be read as a saved sweep: it is {state} ({_one_line(exc)}); save the sweep "
                        "again, or give another file") from None


def _one_line(exc: BaseException) -> str:
    text = (str(exc).strip().splitlines() or [""])[0][:160]
    return type(exc).__name__ + (f": {text}" if text else "")


_NEED = ("names", "points", "eigenvalues", "converged", "status", "steady", "steady_names", "states", "residual",
         "iterations", "f_max")


class _Saved:
    """The fields of a saved sweep, each checked for its kind and shape (the message names the field)."""

    def __init__(self, path: str, fmt: str, d):
        self.who, self.fmt, self.d = f"SweepResult.load: {path!r}", fmt, d
        if not isinstance(d, dict):
            raise SpecError(f"{self.who} is not a saved sweep: it holds a JSON {type(d).__name__}, not an object "
                            "of named arrays")
        missing = [k for k in _NEED if k not in d]
        if missing:
            raise SpecError(f"{self.who} is not a saved sweep: it lacks {', '.join(missing)}")

    def bad(self, key: str, what: str) -> SpecError:
        return SpecError(f"{self.who} is not a saved sweep: its field {key!r} {what}; save the sweep again")

    def array(self, key: str, dtype, shape: Optional[Tuple[Optional[int], ...]] = None) -> np.ndarray:
        """Field ``key`` as an array of ``dtype``, of ``shape`` (None: any length on that axis)."""
        try:
            a = np.array(self.d[key] if self.fmt == "npz" else _unjson(self.d[key]), dtype=dtype)
        except (ValueError, TypeError, OverflowError, RecursionError) as exc:
            raise self.bad(key, f"is not an array of {np.dtype(dtype).name} ({_one_line(exc)})") from None
        if shape is not None and (a.ndim != len(shape) or any(n is not None and m != n
                                                               for m, n in zip(a.shape, shape))):
            want = "(" + ", ".join("k" if n is None else str(n) for n in shape) + ("," * (len(shape) == 1)) + ")"
            raise self.bad(key, f"has shape {a.shape}, expected {want}")
        return a

    def complex(self, key: str, N: int) -> np.ndarray:
        """A complex (N, k) field: npz as it is, JSON as [re, im] pairs (an (N, 0) one as empty rows)."""
        if self.fmt == "npz":
            return self.array(key, complex, (N, None))
        a = self.array(key, float)
        if a.ndim == 2 and a.shape == (N, 0):
            return np.zeros((N, 0), dtype=complex)
        if a.ndim != 3 or a.shape[0] != N or a.shape[2] != 2:
            raise self.bad(key, f"has shape {a.shape}, expected ({N}, k, 2): [re, im] pairs per point")
        return a[..., 0] + 1j * a[..., 1]

    def names(self, key: str) -> List[str]:
        v = self.d[key]
        items = np.asarray(v).tolist() if self.fmt == "npz" else v
        if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
            raise self.bad(key, "is not a list of names")
        return list(items)

    def text(self, key: str, default: str = "") -> str:
        if key not in self.d:
            return default
        v = self.d[key]
        v = v.item() if isinstance(v, np.ndarray) and v.shape == () else v
        if not isinstance(v, str):
            raise self.bad(key, "is not a text")
        return v

    def json_text(self, key: str, default: str, kind: tuple, expected: str):
        try:
            v = json.loads(self.text(key, default))
        except (ValueError, RecursionError) as exc:
            raise self.bad(key, f"is not valid JSON ({_one_line(exc)})") from None
        if not isinstance(v, kind):
            raise self.bad(key, f"holds a {type(v).__name__}, expected {expected}")
        return v

    def fields(self) -> Dict[str, Any]:
        """The keyword arguments of :class:`SweepResult`."""
        names, steady_names = self.names("names"), self.names("steady_names")
        converged = self.array("converged", bool, (None,))
        N = converged.shape[0]
        status = self.array("status", int, (N,))
        unknown = sorted(set(np.unique(status).tolist()) - set(_REASONS))
        if unknown:
            raise self.bad("status", f"holds the code(s) {unknown}, which no sweep gives (known: "
                                     f"{', '.join(map(str, sorted(_REASONS)))})")
        if not np.array_equal(converged, status == _OK):
            raise self.bad("converged", "disagrees with 'status' (converged exactly where the status is 0)")
        f_max = self.array("f_max", float, ())
        if not (np.isfinite(f_max) and f_max >= 0):
            raise self.bad("f_max", f"is {float(f_max)}, not a band in Hz (a finite number >= 0)")
        axes = None
        if names and all(f"axis:{n}" in self.d for n in names):
            axes = {n: self.array(f"axis:{n}", float, (None,)) for n in names}
            if math.prod(a.size for a in axes.values()) != N:
                raise self.bad(f"axis:{names[0]}", f"and the other axes make a grid of "
                                                   f"{math.prod(a.size for a in axes.values())} points, not {N}")
        return dict(
            names=names, points=self.array("points", float, (N, len(names))),
            eigenvalues=self.complex("eigenvalues", N),
            converged=converged, status=status, steady=self.array("steady", float, (N, len(steady_names))),
            steady_names=steady_names, states=self.names("states"), residual=self.array("residual", float, (N,)),
            iterations=self.array("iterations", int, (N,)), f_max=float(f_max), axes=axes,
            exact_eigenvalues=self.complex("exact_eigenvalues", N) if "exact_eigenvalues" in self.d else None,
            exact_stable=self.array("exact_stable", bool, (N,)) if "exact_stable" in self.d else None,
            approx=self.json_text("approx", "null", (str, dict, type(None)), "a scheme (a text or a dict)"),
            model_name=self.text("model_name"), units=self.json_text("units", "{}", (dict,), "a dict of units"))
