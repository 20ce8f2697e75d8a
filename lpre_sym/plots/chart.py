"""The figure of a stability chart (:meth:`lpre_sym.StabilityChart.plot`)."""

from __future__ import annotations

import numpy as np

from ..errors import SpecError
from .figure import _pyplot, savefig_atomic

__all__ = ["plot_chart"]


def plot_chart(ch, *, ax=None, path=None, grid: bool = False, overwrite: bool = False, sweep=None):
    """Draw a :class:`~lpre_sym.StabilityChart`: the crossing curves (Hopf solid, zero dashed), each
    region's certified count of unstable roots at its labelling point, the scan grid optionally
    (``grid=True``: stable scan points green, unstable red), a :class:`~lpre_sym.SweepResult` of the
    same two parameters for comparison (``sweep=``: its stable points as small green dots, the others
    red crosses), and the operating point if the chart has one. ``path``: also save the figure there
    (atomic write). Returns the Axes."""
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8))
    a, b = ch.names
    if sweep is not None:
        names = list(sweep.names)
        if a not in names or b not in names:
            raise SpecError(f"plot: the sweep varies {names}, not the chart's parameters {a!r} and {b!r}")
        P = np.asarray(sweep.points)[:, [names.index(a), names.index(b)]]
        st = np.asarray(sweep.stable, bool)
        ax.plot(P[st, 0], P[st, 1], ".", color="tab:green", ms=3, label="sweep: stable")
        ax.plot(P[~st, 0], P[~st, 1], "x", color="tab:red", ms=3, label="sweep: not stable")
    if grid:
        X, Y = np.meshgrid(ch.grid["x"], ch.grid["y"])
        U = np.asarray(ch.grid["unstable"])
        ax.scatter(X[U == 0], Y[U == 0], s=8, c="tab:green", label="scan: stable")
        ax.scatter(X[U > 0], Y[U > 0], s=8, c="tab:red", label="scan: unstable")
    labelled = set()
    for c in ch.curves:
        label = "Hopf curve" if c.kind == "hopf" else ("fold curve" if c.fold else "zero-root curve")
        ax.plot(c.points[:, 0], c.points[:, 1], "-" if c.kind == "hopf" else "--", color="k", lw=1.4,
                label=None if label in labelled else label)
        labelled.add(label)
    for r in ch.regions:
        ax.annotate(f"{r.unstable}" + ("" if r.certified else "?"), r.point, ha="center", va="center",
                    color="tab:green" if r.unstable == 0 else "tab:red", fontsize=10, weight="bold")
    if ch.op is not None:
        ax.plot(*ch.op, "b*", ms=12, label="operating point")
    ax.set_xlim(*ch.ranges[a])
    ax.set_ylim(*ch.ranges[b])
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    ax.set_title(f"{ch.model}: exact stability chart (numbers: unstable roots)")
    ax.legend(loc="best", fontsize=8)
    if path is not None:
        savefig_atomic(ax.figure, path, overwrite=overwrite)
    return ax
