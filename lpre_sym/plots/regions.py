"""Paper 2, Figs. 2–3: stability and accuracy regions of the integration methods in the hλ plane."""

from __future__ import annotations

import numpy as np

from ..errors import SpecError
from ..integrate.regions import _eigs, _weight, boundary_along_ray
from ..integrate.registry import method
from .figure import _axes

__all__ = ["plot_regions"]

_STYLES = ("-", "--", "-.", ":")


def _extent(tabs, kinds, weights, tol, damping_tol):
    """Axis ranges from the regions' reach into the left half-plane.

    The accuracy region also extends along the positive real axis (growth
    rates of unstable roots are reproduced too); like the paper's figures the
    default view shows the left half-plane and a strip to the right.
    """

    left = 0.0
    for tab, w in zip(tabs, weights):
        for kind in kinds:
            for ang in np.linspace(np.pi / 2, np.pi, 13):
                r = boundary_along_ray(tab, complex(np.cos(ang), np.sin(ang)), kind,
                                       tol=tol, damping_tol=damping_tol, normalize=w,
                                       n_scan=400)
                if np.isfinite(r):
                    left = max(left, r)
    left = left if left > 0 else 1.0
    return (-1.15 * left, 0.35 * left), (-1.15 * left, 1.15 * left)


def _overlay(eigenvalues, h):
    """``(λ_j as an array or None, the steps)`` of the eigenvalue overlay, checked."""
    if eigenvalues is None:
        if h is not None:
            raise SpecError("`h` is only used with `eigenvalues`")
        return None, ()
    lam = _eigs(eigenvalues)
    if h is None:
        raise SpecError("`h` is needed to overlay the eigenvalues (h·λ_j)")
    hs = tuple(np.atleast_1d(np.asarray(h, dtype=float)).ravel())
    for hv in hs:
        if not (np.isfinite(hv) and hv > 0):
            raise SpecError(f"`h` must be positive and finite; got {hv!r}")
    return lam, hs


def _draw_regions(axk, knd, X, Y, tabs, weights, chosen, tol, damping_tol) -> list:
    """Each method's region of kind ``knd`` on the grid (X, Y), filled and outlined; the legend handles."""
    from matplotlib.lines import Line2D

    U = X + 1j * Y
    handles = []
    for i, (tab, w) in enumerate(zip(tabs, weights)):
        color = f"C{i % 10}"
        z = w * U
        if knd == "stability":
            F = tab.spectral_radius(z) if hasattr(tab, "spectral_radius") else np.abs(tab.stability(z))
        else:
            F = np.minimum(tab.accuracy_margin(z, tol, damping_tol), 1e6)
        label = tab.label if w == 1.0 else f"{tab.label} (÷{w:g})"
        bold = chosen is not None and tab.name == chosen.name
        if bold:
            label += " (chosen)"
        axk.contourf(X, Y, F, levels=[0.0, 1.0], colors=[color], alpha=0.25 if bold else 0.08)
        axk.contour(X, Y, F, levels=[1.0], colors=[color],
                    linestyles=_STYLES[i % len(_STYLES)], linewidths=3.0 if bold else 1.5)
        handles.append(Line2D([], [], color=color, ls=_STYLES[i % len(_STYLES)], lw=3.0 if bold else 1.5,
                              label=label))
    return handles


def _draw_overlay(axk, lam, hs, tabs, weights, normalize) -> list:
    """The points h·λ_j per step (per method when normalised: h·λ_j/w); their legend handles."""
    markers = "oxs^vd+*"
    per_method = [(tabs[0], weights[0])] if normalize is None else list(zip(tabs, weights))
    handles = []
    for k, hv in enumerate(hs):
        for i, (tab, w) in enumerate(per_method):
            pts = hv * lam / w
            lbl = f"h·λ_j, h = {hv:g}" + ("" if normalize is None else f" ({tab.label})")
            handles.append(axk.plot(pts.real, pts.imag, ls="none", marker=markers[k % len(markers)],
                                    color="k" if normalize is None else f"C{i % 10}", label=lbl, zorder=5)[0])
    return handles


def plot_regions(methods=("euler", "rk2", "rk4", "merson"), kind="stability", normalize=None,
                 eigenvalues=None, h=None, ax=None, *, tol=0.10, damping_tol=0.01,
                 re=None, im=None, resolution=301, title=None, legend=True, figsize=None, highlight=None):
    """Stability and/or accuracy regions in the ``hλ`` plane (paper 2, Figs. 2–3).

    Parameters
    ----------
    methods : sequence of str or ButcherTableau
    kind : {"stability", "accuracy", "both"}
        ``"both"`` draws two panels side by side.
    normalize : None, "stages", "paper" or float
        Draw in the equal-cost plane ``hλ/w`` (Fig. 3): ``w = N_f``, the
        paper's cost weight, or the float.
    eigenvalues : array_like, optional
        Eigenvalues ``λ_j`` of a model; ``h·λ_j`` (divided by each method's
        weight when normalised, so one marker set per method then) is overlaid.
    h : float or sequence of float
        Step(s) for the overlay; required with ``eigenvalues``.
    ax : Axes or sequence of two Axes, optional
        Draw into existing axes (two for ``kind="both"``).
    tol, damping_tol : float, keyword-only
        Accuracy criteria (see :mod:`lpre_sym.methods`).
    re, im : (float, float), keyword-only
        Axis ranges; default from the regions' extent.
    resolution : int, keyword-only
        Grid points per axis.
    title, legend, figsize : keyword-only
    highlight : str, keyword-only
        A method (one of ``methods``, added if missing) drawn bold and
        marked "(chosen)" in the legend: the one a run uses.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from lpre_sym.plots import plot_regions
    >>> fig = plot_regions(["euler", "rk4"], kind="both", eigenvalues=[-17, -0.9], h=0.01,
    ...                    resolution=61)
    >>> len(fig.axes)
    2
    """

    if kind not in ("stability", "accuracy", "both"):
        raise SpecError(f"unknown region kind {kind!r}; use 'stability', 'accuracy' or 'both'")
    if isinstance(methods, str):
        methods = (methods,)
    tabs = [method(m) for m in methods]
    if not tabs:
        raise SpecError("`methods` is empty; name at least one method")
    chosen = None
    if highlight is not None:
        chosen = method(highlight)
        if all(t.name != chosen.name for t in tabs):
            tabs.append(chosen)
    weights = [_weight(t, normalize) for t in tabs]
    kinds = ("stability", "accuracy") if kind == "both" else (kind,)
    lam, hs = _overlay(eigenvalues, h)
    resolution = int(resolution)
    if resolution < 11:
        raise SpecError(f"`resolution` must be at least 11; got {resolution}")

    ranges = []
    for knd in kinds:
        xr, yr = (re, im) if (re is not None and im is not None) else _extent(
            tabs, (knd,), weights, tol, damping_tol)
        ranges.append((re if re is not None else xr, im if im is not None else yr))
    if figsize is None:  # equal-aspect panels: size the figure to them, no empty bands between
        h_in = 4.6
        widths = [h_in * (xr[1] - xr[0]) / (yr[1] - yr[0]) for xr, yr in ranges]
        figsize = (sum(min(max(w, 2.5), 9.0) for w in widths) + 1.0 * len(kinds), h_in + 0.9)
    fig, axes = _axes(ax, len(kinds), figsize)
    plane = "hλ" if normalize is None else (
        "hλ/N_f" if normalize == "stages" else "hλ/w")
    for axk, knd, (xr, yr) in zip(axes, kinds, ranges):
        x = np.linspace(xr[0], xr[1], resolution)
        y = np.linspace(yr[0], yr[1], resolution)
        X, Y = np.meshgrid(x, y)
        handles = _draw_regions(axk, knd, X, Y, tabs, weights, chosen, tol, damping_tol)
        if lam is not None:
            handles += _draw_overlay(axk, lam, hs, tabs, weights, normalize)
        axk.axhline(0.0, color="0.6", lw=0.6)
        axk.axvline(0.0, color="0.6", lw=0.6)
        axk.set_xlim(xr)
        axk.set_ylim(yr)
        axk.set_aspect("equal", adjustable="box")
        axk.set_xlabel(f"Re {plane}")
        axk.set_ylabel(f"Im {plane}")
        if knd == "stability":
            axk.set_title("stability region |R| ≤ 1")
        else:
            axk.set_title(f"accuracy region ({100 * tol:g} %, ±{damping_tol:g} in ζ)")
        if legend:
            axk.legend(handles=handles, loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    return fig

