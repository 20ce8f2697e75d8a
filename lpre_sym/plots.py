"""Figures.  A flat module of functions; matplotlib is imported lazily.

Every function computes with the numerical modules first and draws second,
returns the :class:`matplotlib.figure.Figure`, and never writes files itself:
use :func:`savefig_atomic` for that (all figure writers do).

Without a display (Linux, no ``DISPLAY``/``WAYLAND_DISPLAY``, no
``MPLBACKEND``) the non-interactive ``Agg`` backend is selected before
``pyplot`` is first imported.
"""

from __future__ import annotations

import os
import sys

import numpy as np

__all__ = ["plot_regions", "savefig_atomic", "plot_delta_f", "plot_freqresp", "FrequencyResponse",
           "frequency_response", "plot_bode", "plot_nyquist", "plot_transient", "plot_sweep"]


# --------------------------------------------------------------------------
# helpers shared by every plot function
# --------------------------------------------------------------------------

def _pyplot():
    """Import pyplot, choosing Agg first when there is no display."""
    if "matplotlib.pyplot" not in sys.modules:
        import matplotlib

        headless = (
            sys.platform.startswith("linux")
            and not os.environ.get("DISPLAY")
            and not os.environ.get("WAYLAND_DISPLAY")
            and not os.environ.get("MPLBACKEND")
        )
        if headless:
            matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axes(ax, n, figsize):
    """Return (fig, [axes]) with ``n`` axes: new ones, or the ones given."""
    if ax is None:
        plt = _pyplot()
        fig, axes = plt.subplots(1, n, figsize=figsize, squeeze=False, layout="constrained")
        return fig, list(axes[0])
    axes = list(ax) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]
    axes = [a for a in np.ravel(np.array(axes, dtype=object))]
    if len(axes) != n:
        from .errors import SpecError

        raise SpecError(f"`ax` must hold {n} axes for this plot; got {len(axes)}")
    return axes[0].figure, axes


# --------------------------------------------------------------------------
# paper 2, Figs. 2–3: stability and accuracy regions
# --------------------------------------------------------------------------

_STYLES = ("-", "--", "-.", ":")


def _extent(tabs, kinds, weights, tol, damping_tol):
    """Axis ranges from the regions' reach into the left half-plane.

    The accuracy region also extends along the positive real axis (growth
    rates of unstable roots are reproduced too); like the paper's figures the
    default view shows the left half-plane and a strip to the right.
    """
    from .methods import boundary_along_ray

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
    from .errors import SpecError
    from .methods import _weight, method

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
    lam = None
    hs = ()
    if eigenvalues is not None:
        from .methods import _eigs

        lam = _eigs(eigenvalues)
        if h is None:
            raise SpecError("`h` is needed to overlay the eigenvalues (h·λ_j)")
        hs = tuple(np.atleast_1d(np.asarray(h, dtype=float)).ravel())
        for hv in hs:
            if not (np.isfinite(hv) and hv > 0):
                raise SpecError(f"`h` must be positive and finite; got {hv!r}")
    elif h is not None:
        raise SpecError("`h` is only used with `eigenvalues`")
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
            from matplotlib.lines import Line2D

            handles.append(Line2D([], [], color=color, ls=_STYLES[i % len(_STYLES)], lw=3.0 if bold else 1.5,
                                  label=label))
        if lam is not None:
            markers = "oxs^vd+*"
            per_method = [(tabs[0], weights[0])] if normalize is None else list(zip(tabs, weights))
            for k, hv in enumerate(hs):
                for i, (tab, w) in enumerate(per_method):
                    pts = hv * lam / w
                    lbl = f"h·λ_j, h = {hv:g}" + ("" if normalize is None else f" ({tab.label})")
                    hnd = axk.plot(pts.real, pts.imag, ls="none", marker=markers[k % len(markers)],
                                   color="k" if normalize is None else f"C{i % 10}",
                                   label=lbl, zorder=5)[0]
                    handles.append(hnd)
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


# --------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------

def savefig_atomic(fig, path, *, overwrite=False, **savefig_kwargs):
    """Write a figure atomically: to a temporary file beside ``path``, then rename.

    A reader never sees a half-written file, and an existing file is not
    replaced unless ``overwrite=True`` (then it is replaced atomically with
    ``os.replace``; without it ``os.link`` publishes the file only if the name
    is still free).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or os.PathLike
        Target; the format follows its suffix unless ``format=`` is given.
    overwrite : bool, keyword-only
    **savefig_kwargs
        Passed to ``Figure.savefig`` (``dpi``, ``bbox_inches``, ``format`` …).

    Returns
    -------
    str
        The path written.

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false.

    Examples
    --------
    >>> import os, tempfile
    >>> from lpre_sym.plots import plot_regions, savefig_atomic
    >>> fig = plot_regions(["euler"], resolution=41)
    >>> d = tempfile.mkdtemp()
    >>> os.path.basename(savefig_atomic(fig, os.path.join(d, "regions.png")))
    'regions.png'
    """
    from ._io import atomic_write

    path = os.fspath(path)
    fmt = savefig_kwargs.pop("format", None)
    if fmt is None:
        suffix = os.path.splitext(os.path.basename(path))[1]
        if suffix:
            fmt = suffix[1:].lower()
        else:
            import matplotlib

            fmt = matplotlib.rcParams["savefig.format"]
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **savefig_kwargs), binary=True,
                        overwrite=overwrite)


# --------------------------------------------------------------------------
# paper 1, Figs. 5–9: the δ–f diagram and frequency responses
# --------------------------------------------------------------------------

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

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> fig = plot_delta_f({"pade:2": np.array([-20 + 2j * np.pi * 12])}, 50.0)
    """
    from .linear import modes as _modes

    fig, (a,) = _axes(ax, 1, figsize)

    def pts(v):
        ms = v if (len(v) and hasattr(v[0], "decrement")) else _modes(np.asarray(v), f_max, oscillatory=True)
        ms = [m for m in ms if m.freq > 0]
        return np.array([m.freq for m in ms]), np.array([m.decrement for m in ms])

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


# --------------------------------------------------------------------------
# units on the axes
# --------------------------------------------------------------------------

def _unit_label(text, unit):
    return f"{text} [{unit}]" if unit else text


def _model_unit(model, name):
    """The unit the model declares for ``name`` (None if none or unknown)."""
    try:
        return model.info(name).get("unit")
    except (AttributeError, KeyError):
        return None


def _ratio_unit(num, den):
    if not num and not den:
        return None
    if num == den:
        return f"{num}/{den}"
    return f"{num or '1'}/{den or '1'}"


# --------------------------------------------------------------------------
# transients
# --------------------------------------------------------------------------

def plot_transient(result, names=None, *, ax=None, figsize=None, title=None):
    """Variables of a :class:`~lpre_sym.simulate.SimulationResult` against time.

    Variables with the same unit share a panel (one panel per unit, in order
    of first appearance), each y axis labelled with its unit.

    Parameters
    ----------
    result : SimulationResult
    names : str or sequence of str, optional
        Default: the states and outputs.
    ax : Axes or sequence of Axes, keyword-only
        One per unit group.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import lpre_sym as ls
    >>> from lpre_sym.simulate import simulate
    >>> m = ls.Model("lag"); x = m.state("x", 0.0, unit="m"); u = m.input("u", 1.0, unit="m")
    >>> m.ode(x, (u - x) / 0.1)
    >>> fig = simulate(m, 0.1, method="rk4", h=1e-3).plot(["x", "u"])
    >>> fig.axes[0].get_ylabel(), fig.axes[0].get_xlabel()
    ('x, u [m]', 't [s]')
    """
    from .errors import ModelError
    from .model import _suggest

    if names is None:
        names = [n for k in ("states", "outputs") for n in result.names.get(k, [])] or list(result.values)
    elif isinstance(names, str):
        names = [names]
    names = list(names)
    bad = [n for n in names if n not in result.values]
    if bad:
        raise ModelError(f"plot: {bad[0]!r} is not a variable of this result" + _suggest(bad[0], result.values))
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


# --------------------------------------------------------------------------
# sweeps: the stability map
# --------------------------------------------------------------------------

def _nice_levels(values, n=8):
    """Contour levels at round numbers (1, 2, 2.5, 5 × 10^k) strictly inside the data range."""
    from matplotlib.ticker import MaxNLocator

    lo, hi = float(np.min(values)), float(np.max(values))
    lv = MaxNLocator(nbins=n, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
    return lv[(lv > lo) & (lv < hi)]


def plot_sweep(sw, *, ax=None, param_x=None, param_y=None, boundary=True, levels=None, figsize=(6.4, 4.8)):
    """The stability map of a :class:`~lpre_sym.sweep.SweepResult`.

    For a 2-parameter grid: the stable (green) and unstable (red) regions,
    contours of the decrement of the least-damped mode at round-number levels,
    and the refined boundary (when the result still has its model). For one
    swept parameter: the rightmost real part against it, unstable stretches
    shaded. For ``points=``: a scatter of the first two columns. Axes carry
    the units the model declares.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); a = m.parameter("a", -1.0, unit="1/s"); b = m.parameter("b", 0.0, unit="N")
    >>> x = m.state("x"); m.ode(x, a * x + b)
    >>> from lpre_sym.sweep import sweep
    >>> sw = sweep(m, {"a": [-1.0, -0.5, 0.5], "b": [0.0, 1.0]})
    >>> ax = plot_sweep(sw, boundary=False)
    >>> ax.get_xlabel(), ax.get_ylabel()
    ('a [1/s]', 'b [N]')
    """
    from matplotlib.colors import ListedColormap

    if ax is None:
        fig, ax = _pyplot().subplots(figsize=figsize, layout="constrained")
    fig = ax.figure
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


# --------------------------------------------------------------------------
# frequency responses: compute first, plot second
# --------------------------------------------------------------------------

class FrequencyResponse:
    """W(j 2π f) from one input to one output under one or more treatments of the delays.

    Attributes
    ----------
    freqs : numpy.ndarray
        Frequencies, Hz.
    responses : dict
        Label -> complex array over ``freqs`` (``"exact"`` for the exact delays).
    input, output : str
    input_unit, output_unit : str or None
        The units the model declares.
    model : str
    """

    def __init__(self, freqs, responses, *, input="u", output="y", input_unit=None, output_unit=None, model=""):
        self.freqs = np.asarray(freqs, dtype=float)
        self.responses = {str(k): np.asarray(v, dtype=complex) for k, v in responses.items()}
        for k, v in self.responses.items():
            if v.shape != self.freqs.shape:
                from .errors import SpecError

                raise SpecError(f"response {k!r} has shape {v.shape}, expected {self.freqs.shape} like freqs")
        self.input, self.output = input, output
        self.input_unit, self.output_unit = input_unit, output_unit
        self.model = model

    @property
    def unit(self):
        """The unit of W (output unit per input unit), or None."""
        return _ratio_unit(self.output_unit, self.input_unit)

    def magnitude_db(self, label="exact"):
        """20 log10 |W| of one response."""
        return 20.0 * np.log10(np.abs(self.responses[label]))

    def phase_deg(self, label="exact"):
        """The unwrapped phase of one response, degrees."""
        return np.degrees(np.unwrap(np.angle(self.responses[label])))

    def plot(self, kind="bode", **kwargs):
        """:func:`plot_bode` (``kind="bode"``) or :func:`plot_nyquist` (``kind="nyquist"``)."""
        if kind == "bode":
            return plot_bode(self, **kwargs)
        if kind == "nyquist":
            return plot_nyquist(self, **kwargs)
        from .errors import SpecError

        raise SpecError(f"unknown plot kind {kind!r}; use 'bode' or 'nyquist'")

    def __repr__(self):
        return (f"<FrequencyResponse {self.model!r} {self.input} -> {self.output}: {len(self.freqs)} frequencies "
                f"{self.freqs.min():g}…{self.freqs.max():g} Hz, {', '.join(self.responses)}>")


def frequency_response(model, input, output, freqs_hz=None, *, approx=(None,), op=None, f_min=None, f_max=None,
                       n=400):
    """Compute W(j 2π f) for the exact delays and/or approximants (plot it with :func:`plot_bode`).

    Parameters
    ----------
    model : Model
    input, output : str
    freqs_hz : array_like, optional
        Default: ``n`` log-spaced frequencies from ``f_min`` to ``f_max``
        (default 0.1 … 100 Hz).
    approx : None, str, or sequence of (None or str), keyword-only
        The treatments: None is the exact delays (label ``"exact"``), a spec
        such as ``"pade:2"`` the approximated model (labelled by the spec).
    op : OperatingPoint, keyword-only

    Returns
    -------
    FrequencyResponse

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", unit="K"); u = m.input("u", unit="W")
    >>> m.ode(x, -x + m.delay(u, 0.01, name="d")); _ = m.output("y", x, unit="K")
    >>> r = frequency_response(m, "u", "y", approx=[None, "pade:2"], f_max=10.0)
    >>> sorted(r.responses), r.unit
    (['exact', 'pade:2'], 'K/W')
    """
    from .errors import SpecError
    from .linear import freqresp

    if freqs_hz is None:
        lo = 0.1 if f_min is None else float(f_min)
        hi = 100.0 if f_max is None else float(f_max)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
            raise SpecError(f"need 0 < f_min < f_max (finite, Hz); got f_min={f_min!r}, f_max={f_max!r}")
        freqs_hz = np.logspace(np.log10(lo), np.log10(hi), int(n))
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    treatments = [approx] if (approx is None or isinstance(approx, (str, dict))) else list(approx)
    if not treatments:
        raise SpecError("approx: give at least one treatment (None for the exact delays, or a spec)")
    out = {}
    for a in treatments:
        label = "exact" if a is None else (a if isinstance(a, str) else str(a))
        out[label] = freqresp(model, input, output, f, approx=a, op=op)
    return FrequencyResponse(f, out, input=input, output=output, input_unit=_model_unit(model, input),
                             output_unit=_model_unit(model, output), model=getattr(model, "name", ""))


def _as_responses(resp):
    if isinstance(resp, FrequencyResponse):
        return [resp]
    if isinstance(resp, (list, tuple)) and all(isinstance(r, FrequencyResponse) for r in resp):
        return list(resp)
    from .errors import SpecError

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

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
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
            from .errors import SpecError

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
    mirror : bool, keyword-only
        Also draw the negative frequencies (the conjugate), dashed.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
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
