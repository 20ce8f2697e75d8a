"""Transients against time, grouped by unit (:meth:`lpre_sym.SimulationResult.plot`)."""

from __future__ import annotations

from ..errors import ModelError, suggest
from .figure import _axes, _pyplot, _unit_label

__all__ = ["plot_transient"]


def plot_transient(result, names=None, *, ax=None, figsize=None, title=None):
    """Variables of a :class:`~lpre_sym.SimulationResult` against time.

    Variables with the same unit share a panel (one panel per unit, in order
    of first appearance), each y axis labelled with its unit.

    Parameters
    ----------
    result : SimulationResult
    names : str or sequence of str, optional
        Default: the states and outputs.
    ax : Axes or sequence of Axes, keyword-only
        One per unit group.
    figsize : (float, float), keyword-only
        The figure's size in inches when the axes are made here (ignored with ``ax``).
    title : str, keyword-only
        The title (default: one derived from the data).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import lpre_sym as ls
    >>> from lpre_sym import simulate
    >>> m = ls.Model("lag"); x = m.state("x", 0.0, unit="m"); u = m.input("u", 1.0, unit="m")
    >>> m.ode(x, (u - x) / 0.1)
    >>> fig = simulate(m, 0.1, method="rk4", h=1e-3).plot(["x", "u"])
    >>> fig.axes[0].get_ylabel(), fig.axes[0].get_xlabel()
    ('x, u [m]', 't [s]')
    """

    if names is None:
        names = [n for k in ("states", "outputs") for n in result.names.get(k, [])] or list(result.values)
    elif isinstance(names, str):
        names = [names]
    names = list(names)
    bad = [n for n in names if n not in result.values]
    if bad:
        raise ModelError(f"plot: {bad[0]!r} is not a variable of this result" + suggest(bad[0], result.values))
    if not names:
        raise ModelError("plot: no variables to plot; name some with names=[...]")
    units = getattr(result, "units", {}) or {}
    groups = {}
    for n in names:
        groups.setdefault(units.get(n), []).append(n)
    k = len(groups)
    if ax is None:
        plt = _pyplot()
        fig, axes = plt.subplots(k, 1, figsize=figsize or (7.0, 2.2 + 1.8 * k), sharex=True, squeeze=False,
                                 layout="constrained")
        axes = list(axes[:, 0])
    else:
        fig, axes = _axes(ax, k, figsize)
    for a, (unit, group) in zip(axes, groups.items()):
        for n in group:
            a.plot(result.t, result[n], label=n)
        a.set_ylabel(_unit_label(", ".join(group) if len(group) <= 3 else "value", unit))
        a.grid(True, alpha=0.3)
        if len(group) > 1:
            a.legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("t [s]")
    step = "" if result.h is None else f", h = {result.h:g} s"
    axes[0].set_title(title or f"{result.model}: {result.method}{step}")
    return fig

