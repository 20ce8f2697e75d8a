"""Periodic orbits: one period against time, and the amplitude of an orbit branch against its parameter."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError, suggest
from .figure import _axes

__all__ = ["plot_orbit", "plot_orbit_branch"]


def plot_orbit(orbit, names=None, *, ax=None, figsize=None, title=None):
    """One period of a :class:`~lpre_sym.PeriodicOrbit` against time, from its collocation polynomials.

    Parameters
    ----------
    orbit : PeriodicOrbit
    names : str or sequence of str, optional
        States or algebraic variables (default: the states).
    ax : Axes, keyword-only
    figsize : (float, float), keyword-only
    title : str, keyword-only

    Returns
    -------
    matplotlib.figure.Figure
    """
    if names is None:
        names = list(orbit.x_names)
    elif isinstance(names, str):
        names = [names]
    pool = list(orbit.x_names) + list(orbit.z_names)
    bad = [n for n in names if n not in pool]
    if bad:
        raise ModelError(f"plot: {bad[0]!r} is not a variable of the orbit" + suggest(bad[0], pool))
    fig, (a,) = _axes(ax, 1, figsize or (7.0, 3.2))
    t = np.linspace(0.0, orbit.period, 16 * (len(orbit.mesh) - 1) * orbit.degree + 1)
    vals = orbit.evaluate(t)
    for n in names:
        a.plot(t, vals[n], label=n)
    a.set_xlabel("t over one period")
    a.grid(True, alpha=0.3)
    if len(names) > 1:
        a.legend(fontsize=8, loc="best")
    a.set_title(title or f"{orbit.model}: periodic orbit, T = {orbit.period:.6g}, {orbit.verdict.split(' (')[0]}")
    return fig


def plot_orbit_branch(branch, name, *, ax=None, figsize=None, title=None):
    """Amplitude (max − min) of ``name`` along an :class:`~lpre_sym.OrbitBranch`: stable orbits solid,
    unstable ones dashed, flagged bifurcations marked.

    Parameters
    ----------
    branch : OrbitBranch
    name : str
        A state or algebraic variable.
    ax : Axes, keyword-only
    figsize : (float, float), keyword-only
    title : str, keyword-only

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, (a,) = _axes(ax, 1, figsize or (6.0, 3.6))
    p, amp, st = branch.parameter, branch.amplitude(name), branch.stable
    for k in range(len(p) - 1):
        a.plot(p[k:k + 2], amp[k:k + 2], "-" if st[k] and st[k + 1] else "--", color="C0")
    a.plot(p[st], amp[st], "o", ms=3, color="C0", label="stable")
    a.plot(p[~st], amp[~st], "o", ms=3, mfc="none", color="C0", label="unstable")
    for e in branch.events:
        a.axvline(e.parameter, color="C3", lw=0.8, ls=":")
        a.annotate(e.kind.replace("_", " "), (e.parameter, amp[e.index]), fontsize=7, color="C3")
    a.set_xlabel(branch.name)
    a.set_ylabel(f"amplitude of {name} (max − min)")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8, loc="best")
    a.set_title(title or f"periodic orbits in {branch.name}")
    return fig
