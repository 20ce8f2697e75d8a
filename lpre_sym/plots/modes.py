"""Paper 1, Figs. 5–9: the δ–f diagram and the amplitude and phase of frequency responses."""

from __future__ import annotations

import numpy as np

from ..core.modal import decrements
from .figure import _axes, _pyplot

__all__ = ["plot_delta_f", "plot_freqresp"]

_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*", "<", ">")


def plot_delta_f(series, f_max=50.0, *, ax=None, exact=None, figsize=(7.0, 4.5), title=None, delta_max=None):
    """The δ–f diagram of paper 1 (Figs. 8–9): decrement against frequency.

    Parameters
    ----------
    series : dict
        Label -> eigenvalues (array of complex) or list of :class:`lpre_sym.Mode`.
    f_max : float
        Frequency limit, Hz; only modes with 0 < f <= f_max are drawn.
    exact : array of complex, optional
        The exact spectrum, drawn as large open circles for reference.
    delta_max : float, optional
        Upper limit of the decrement axis (default: twice the largest exact decrement).
    ax : matplotlib Axes, optional
    figsize : (float, float), keyword-only
        The figure's size in inches when the axes are made here (ignored with ``ax``).
    title : str, keyword-only
        The title (default: one derived from the data).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> fig = plot_delta_f({"pade:2": np.array([-20 + 2j * np.pi * 12])}, 50.0)
    """
    fig, (a,) = _axes(ax, 1, figsize)

    def pts(v):
        if len(v) and hasattr(v[0], "decrement"):        # modes (a ModeTable or a list of Mode)
            f = np.array([m.freq for m in v], dtype=float)
            d = np.array([m.decrement for m in v], dtype=float)
            keep = f > 0
        else:                                             # eigenvalues: the oscillatory ones of the band
            _, f, d = decrements(np.asarray(v, dtype=complex).ravel())
            f, d = f[0], d[0]
            keep = (f > 0) & (f <= f_max)
        order = np.lexsort((d[keep], f[keep]))
        return f[keep][order], d[keep][order]

    if exact is not None:
        f, d = pts(exact)
        a.plot(f, d, "o", ms=11, mfc="none", mec="k", mew=1.4, label="exact")
    for i, (label, v) in enumerate(series.items()):
        f, d = pts(v)
        a.plot(f, d, _MARKERS[i % len(_MARKERS)], ms=5, label=str(label))
    a.axhline(0.0, color="0.3", lw=0.8)
    a.set_xlim(0, f_max)
    if delta_max is None and exact is not None:
        d_ex = pts(exact)[1]
        delta_max = max(5.0, 2.0 * float(np.max(d_ex))) if d_ex.size else None
    # the range follows the data: no empty negative band when every mode decays
    ds = [pts(v)[1] for v in list(series.values()) + ([exact] if exact is not None else [])]
    dall = np.concatenate([d[np.isfinite(d)] for d in ds]) if ds else np.zeros(0)
    if delta_max is not None:  # heavily damped roots of crude approximants would squash the plot
        dall = dall[dall <= delta_max]
    lo = min(0.0, float(dall.min())) if dall.size else 0.0
    hi = float(dall.max()) if dall.size else 1.0
    hi = delta_max if delta_max is not None else hi
    pad = 0.05 * ((hi - lo) or 1.0)
    a.set_ylim(lo - pad, hi + pad)
    a.set_xlabel("frequency f [Hz]")
    a.set_ylabel("logarithmic decrement δ = −Re λ / f [–]")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8, ncol=2)
    if title:
        a.set_title(title)
    return fig


def plot_freqresp(freqs_hz, responses, *, ax=None, figsize=(7.0, 6.0), title=None):
    """Amplitude and phase of W(j 2π f) for several treatments of the delays (paper 1, Figs. 5–7).

    Parameters
    ----------
    freqs_hz : array_like
    responses : dict
        Label -> complex array over ``freqs_hz``; a label ``"exact"`` is drawn in black.
    ax : sequence of two Axes, keyword-only
        Draw into existing axes (amplitude, phase).
    figsize : (float, float), keyword-only
        The figure's size in inches when the axes are made here (ignored with ``ax``).
    title : str, keyword-only
        The title (default: one derived from the data).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> f = np.linspace(0, 50, 11)
    >>> fig = plot_freqresp(f, {"exact": np.exp(-2j * np.pi * f * 0.01)})
    """
    f = np.asarray(freqs_hz, dtype=float)
    if ax is None:
        plt = _pyplot()
        fig, axes = plt.subplots(2, 1, figsize=figsize, sharex=True, layout="constrained")
    else:
        fig, axes = _axes(ax, 2, figsize)
    for label, W in responses.items():
        W = np.asarray(W, dtype=complex)
        style = dict(color="k", lw=2.0) if label == "exact" else dict(lw=1.0)
        axes[0].plot(f, np.abs(W), label=str(label), **style)
        axes[1].plot(f, np.degrees(np.unwrap(np.angle(W))), label=str(label), **style)
    axes[0].set_ylabel("|W|")
    axes[1].set_ylabel("arg W, deg")
    axes[1].set_xlabel("frequency f [Hz]")
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=2)
    if title:
        axes[0].set_title(title)
    return fig

