"""The stability map of a parameter sweep (:meth:`lpre_sym.SweepResult.plot`)."""

from __future__ import annotations

import numpy as np

from .figure import _pyplot, _unit_label

__all__ = ["plot_sweep"]


def _nice_levels(values, n=8):
    """Contour levels at round numbers (1, 2, 2.5, 5 × 10^k) strictly inside the data range."""
    from matplotlib.ticker import MaxNLocator

    lo, hi = float(np.min(values)), float(np.max(values))
    lv = MaxNLocator(nbins=n, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
    return lv[(lv > lo) & (lv < hi)]


def plot_sweep(sw, *, ax=None, param_x=None, param_y=None, boundary=True, levels=None, figsize=(6.4, 4.8)):
    """The stability map of a :class:`~lpre_sym.SweepResult`.

    For a 2-parameter grid: the stable (green) and unstable (red) regions,
    contours of the decrement of the least-damped mode at round-number levels,
    and the refined boundary (when the result still has its model). For one
    swept parameter: the rightmost real part against it, unstable stretches
    shaded. For ``points=``: a scatter of the first two columns. Axes carry
    the units the model declares.

    Parameters
    ----------
    sw : SweepResult
        The sweep to draw.
    ax : matplotlib Axes, keyword-only
        Draw into existing axes (default: a new figure).
    param_x, param_y : str, keyword-only
        The swept names on the axes of a map (default: the first two that vary).
    boundary : bool, keyword-only
        Refine and draw the stability boundary (needs the result's model).
    levels : sequence of float, keyword-only
        Contour levels of the decrement (default: round numbers inside the data).
    figsize : (float, float), keyword-only
        The figure's size in inches when the axes are made here.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); a = m.parameter("a", -1.0, unit="1/s"); b = m.parameter("b", 0.0, unit="N")
    >>> x = m.state("x"); m.ode(x, a * x + b)
    >>> from lpre_sym import sweep
    >>> sw = sweep(m, {"a": [-1.0, -0.5, 0.5], "b": [0.0, 1.0]})
    >>> ax = plot_sweep(sw, boundary=False)
    >>> ax.get_xlabel(), ax.get_ylabel()
    ('a [1/s]', 'b [N]')
    """
    from matplotlib.colors import ListedColormap

    if ax is None:
        fig, ax = _pyplot().subplots(figsize=figsize, layout="constrained")
    units = getattr(sw, "units", {}) or {}
    cmap = ListedColormap(["#f4c7c3", "#cfe8cf"])
    varying = [n for n in (sw.axes or {}) if len(sw.axes[n]) > 1]
    if sw.axes is not None and (len(varying) >= 2 or (param_x and param_y)):
        px = param_x or varying[0]
        py = param_y or (varying[1] if varying[1] != px else varying[0])
        idx, _, _ = sw._plane(px, py)
        X, Y = sw.axes[px], sw.axes[py]
        ax.pcolormesh(X, Y, sw.stable[idx].T.astype(float), cmap=cmap, vmin=0, vmax=1, shading="nearest")
        marg = sw.margin[idx].T
        fin = np.isfinite(marg)
        if fin.sum() >= 4 and np.ptp(marg[fin]) > 0:
            lv = levels if levels is not None else _nice_levels(marg[fin])
            if len(lv):
                cs = ax.contour(X, Y, np.where(fin, marg, np.nan), levels=lv, colors="0.3", linewidths=0.7)
                ax.clabel(cs, fontsize=7, fmt="%g")
        if boundary and sw._evaluator is not None:
            bd = sw.boundary(px, py)
            if bd.size:
                ax.plot(bd[:, 0], bd[:, 1], "k.", ms=3, label="boundary (Re λ = 0)")
                ax.legend(loc="best", fontsize=8)
        ax.set_xlabel(_unit_label(px, units.get(px)))
        ax.set_ylabel(_unit_label(py, units.get(py)))
        ax.set_title(f"{sw.model_name}: stable (green) / unstable (red)\ncontours: decrement δ of the "
                     f"least-damped mode in 0…{sw.f_max:g} Hz", fontsize=9)
    elif sw.axes is not None and len(varying) == 1:
        px = varying[0]
        j = sw.names.index(px)
        ax.plot(sw.points[:, j], sw.rightmost, "k-", label="max Re λ")
        ax.axhline(0, color="0.5", lw=0.7)
        ax.fill_between(sw.points[:, j], 0, 1, where=~sw.stable, color="#f4c7c3",
                        transform=ax.get_xaxis_transform(), label="unstable")
        ax.set_xlabel(_unit_label(px, units.get(px)))
        ax.set_ylabel("max Re λ [1/s]")
        ax.legend(loc="best", fontsize=8)
    else:
        x = sw.points[:, 0]
        y = sw.points[:, 1] if sw.points.shape[1] > 1 else sw.rightmost
        ax.scatter(x, y, c=sw.stable.astype(float), cmap=cmap, vmin=0, vmax=1, s=8, edgecolors="none")
        ax.set_xlabel(_unit_label(sw.names[0], units.get(sw.names[0])))
        ax.set_ylabel(_unit_label(sw.names[1], units.get(sw.names[1])) if sw.points.shape[1] > 1
                      else "max Re λ [1/s]")
    return ax

