"""Bode and Nyquist diagrams of computed frequency responses (:class:`lpre_sym.FrequencyResponse`)."""

from __future__ import annotations

import numpy as np

from ..errors import SpecError
from .figure import _axes, _pyplot, _unit_label

__all__ = ["plot_bode", "plot_nyquist"]


def _is_response(r) -> bool:
    """A computed frequency response: ``freqs`` and the ``responses`` by label (duck-typed: the figures
    do not import the result classes)."""
    return hasattr(r, "freqs") and isinstance(getattr(r, "responses", None), dict)


def _as_responses(resp):
    if _is_response(resp):
        return [resp]
    if isinstance(resp, (list, tuple)) and resp and all(_is_response(r) for r in resp):
        return list(resp)

    raise SpecError("expected a FrequencyResponse (from lpre_sym.frequency_response) or a list of them, "
                    f"got {type(resp).__name__}")


def plot_bode(resp, *, ax=None, figsize=(7.0, 6.0), title=None, margins=None):
    """Bode diagram: gain in dB and phase in degrees against log frequency (Hz).

    Parameters
    ----------
    resp : FrequencyResponse or list of FrequencyResponse
        Every response of each is drawn; ``"exact"`` in black.
    ax : two Axes, keyword-only
    margins : Margins, keyword-only
        Marks the crossovers and margins of :func:`lpre_sym.margins`.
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
    >>> from lpre_sym import FrequencyResponse
    >>> f = np.logspace(-1, 2, 50)
    >>> r = FrequencyResponse(f, {"exact": np.exp(-2j * np.pi * f * 0.01) / (1 + 2j * np.pi * f)})
    >>> fig = plot_bode(r)
    >>> fig.axes[0].get_xscale(), fig.axes[0].get_ylabel(), fig.axes[1].get_ylabel()
    ('log', 'gain [dB]', 'phase [deg]')
    """
    rs = _as_responses(resp)
    if ax is None:
        plt = _pyplot()
        fig, axes = plt.subplots(2, 1, figsize=figsize, sharex=True, layout="constrained")
    else:
        fig, axes = _axes(ax, 2, figsize)
    many = len(rs) > 1
    for r in rs:
        if np.any(r.freqs <= 0):

            raise SpecError("plot_bode: the frequencies must be positive (log axis); drop f = 0")
        for label, W in r.responses.items():
            name = f"{r.output}/{r.input}: {label}" if many else label
            style = dict(color="k", lw=2.0) if (label == "exact" and not many) else dict(lw=1.2)
            with np.errstate(divide="ignore"):
                axes[0].semilogx(r.freqs, 20 * np.log10(np.abs(W)), label=name, **style)
            axes[1].semilogx(r.freqs, np.degrees(np.unwrap(np.angle(W))), label=name, **style)
    unit = rs[0].unit if all(r.unit == rs[0].unit for r in rs) else None
    axes[0].set_ylabel("gain [dB]" if not unit else f"gain [dB re 1 {unit}]")
    axes[1].set_ylabel("phase [deg]")
    axes[1].set_xlabel("frequency f [Hz]")
    if margins is not None:
        if np.isfinite(margins.gain_crossover):
            for a in axes:
                a.axvline(margins.gain_crossover, color="C3", ls=":", lw=1)
            axes[1].annotate(f" PM = {margins.phase_margin:.3g}°", (margins.gain_crossover, 0.05),
                             xycoords=axes[1].get_xaxis_transform(), color="C3", fontsize=8)
        if np.isfinite(margins.phase_crossover):
            for a in axes:
                a.axvline(margins.phase_crossover, color="C2", ls=":", lw=1)
            axes[0].annotate(f" GM = {margins.gain_margin_db:.3g} dB", (margins.phase_crossover, 0.05),
                             xycoords=axes[0].get_xaxis_transform(), color="C2", fontsize=8)
        axes[0].axhline(0.0, color="0.5", lw=0.7)
        axes[1].axhline(-180.0, color="0.5", lw=0.7)
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8, ncol=2)
    axes[0].set_title(title or (f"{rs[0].model}: W = δ{rs[0].output}/δ{rs[0].input}" if not many else "Bode"))
    return fig


def plot_nyquist(resp, *, ax=None, figsize=(6.0, 6.0), title=None, mirror=True):
    """Nyquist diagram: W(j 2π f) in the complex plane, the critical point −1 marked.

    Parameters
    ----------
    resp : FrequencyResponse or list of FrequencyResponse
    ax : Axes, keyword-only
        Draw into existing axes.
    figsize : (float, float), keyword-only
        The figure's size in inches when the axes are made here (ignored with ``ax``).
    title : str, keyword-only
        The title (default: one derived from the data).
    mirror : bool, keyword-only
        Also draw the negative frequencies (the conjugate), dashed.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> from lpre_sym import FrequencyResponse
    >>> f = np.logspace(-2, 2, 200)
    >>> fig = plot_nyquist(FrequencyResponse(f, {"exact": 2 / (1 + 2j * np.pi * f)}, input_unit="V",
    ...                                      output_unit="V"))
    >>> fig.axes[0].get_xlabel()
    'Re W [V/V]'
    """
    rs = _as_responses(resp)
    fig, (a,) = _axes(ax, 1, figsize)
    many = len(rs) > 1
    for r in rs:
        for i, (label, W) in enumerate(r.responses.items()):
            name = f"{r.output}/{r.input}: {label}" if many else label
            style = dict(color="k", lw=2.0) if (label == "exact" and not many) else dict(lw=1.2)
            line, = a.plot(W.real, W.imag, label=name, **style)
            if mirror:
                a.plot(W.real, -W.imag, ls="--", lw=0.8, color=line.get_color())
            k = len(W) // 3
            if len(W) > 3:  # direction of increasing frequency
                a.annotate("", xy=(W.real[k + 1], W.imag[k + 1]), xytext=(W.real[k], W.imag[k]),
                           arrowprops=dict(arrowstyle="->", color=line.get_color()))
    a.plot([-1.0], [0.0], "r+", ms=12, mew=2, label="−1")
    a.axhline(0.0, color="0.6", lw=0.6)
    a.axvline(0.0, color="0.6", lw=0.6)
    unit = rs[0].unit if all(r.unit == rs[0].unit for r in rs) else None
    a.set_xlabel(_unit_label("Re W", unit))
    a.set_ylabel(_unit_label("Im W", unit))
    a.set_aspect("equal", adjustable="datalim")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8)
    a.set_title(title or f"{rs[0].model}: Nyquist")
    return fig

