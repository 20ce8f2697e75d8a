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
import secrets
import sys

import numpy as np

__all__ = ["plot_regions", "savefig_atomic", "plot_delta_f", "plot_freqresp"]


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
        fig, axes = plt.subplots(1, n, figsize=figsize, squeeze=False)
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
                 re=None, im=None, resolution=301, title=None, legend=True, figsize=None):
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

    fig, axes = _axes(ax, len(kinds), figsize or (6.0 * len(kinds), 5.0))
    plane = "hλ" if normalize is None else (
        "hλ/N_f" if normalize == "stages" else "hλ/w")
    for axk, knd in zip(axes, kinds):
        xr, yr = (re, im) if (re is not None and im is not None) else _extent(
            tabs, (knd,), weights, tol, damping_tol)
        if re is not None:
            xr = re
        if im is not None:
            yr = im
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
            axk.contourf(X, Y, F, levels=[0.0, 1.0], colors=[color], alpha=0.08)
            axk.contour(X, Y, F, levels=[1.0], colors=[color],
                        linestyles=_STYLES[i % len(_STYLES)], linewidths=1.5)
            from matplotlib.lines import Line2D

            handles.append(Line2D([], [], color=color, ls=_STYLES[i % len(_STYLES)], label=label))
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
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    if not base:
        raise IsADirectoryError(f"{path!r} names a directory, not a file")
    if not overwrite and os.path.lexists(path):
        raise FileExistsError(f"{path!r} exists; pass overwrite=True to replace it")
    fmt = savefig_kwargs.pop("format", None)
    if fmt is None:
        suffix = os.path.splitext(base)[1]
        if suffix:
            fmt = suffix[1:].lower()
        else:
            import matplotlib

            fmt = matplotlib.rcParams["savefig.format"]
    tmp = os.path.join(directory, f".{base}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format=fmt, **savefig_kwargs)
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise FileExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
            except OSError:  # no hard links on this file system
                if os.path.lexists(path):
                    raise FileExistsError(f"{path!r} exists; pass overwrite=True to replace it") from None
                os.replace(tmp, path)
            finally:
                if os.path.lexists(tmp):
                    os.unlink(tmp)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    return path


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
    if delta_max is not None:  # heavily damped roots of crude approximants would squash the plot
        a.set_ylim(top=delta_max)
    a.set_xlabel("frequency f, Hz")
    a.set_ylabel("logarithmic decrement δ = −Re λ / f")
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
        fig, axes = plt.subplots(2, 1, figsize=figsize, sharex=True)
    else:
        fig, axes = _axes(ax, 2, figsize)
    for label, W in responses.items():
        W = np.asarray(W, dtype=complex)
        style = dict(color="k", lw=2.0) if label == "exact" else dict(lw=1.0)
        axes[0].plot(f, np.abs(W), label=str(label), **style)
        axes[1].plot(f, np.degrees(np.unwrap(np.angle(W))), label=str(label), **style)
    axes[0].set_ylabel("|W|")
    axes[1].set_ylabel("arg W, deg")
    axes[1].set_xlabel("frequency f, Hz")
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=2)
    if title:
        axes[0].set_title(title)
    return fig
