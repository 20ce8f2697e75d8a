"""What every figure shares: pyplot imported lazily (Agg without a display), axes, atomic writing.

Without a display (Linux, no ``DISPLAY``/``WAYLAND_DISPLAY``, no
``MPLBACKEND``) the non-interactive ``Agg`` backend is selected before
``pyplot`` is first imported.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from ..core.io import atomic_write
from ..errors import SpecError

__all__ = ["savefig_atomic"]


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

        raise SpecError(f"`ax` must hold {n} axes for this plot; got {len(axes)}")
    return axes[0].figure, axes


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


def _unit_label(text, unit):
    return f"{text} [{unit}]" if unit else text


def _ratio_unit(num, den):
    if not num and not den:
        return None
    if num == den:
        return f"{num}/{den}"
    return f"{num or '1'}/{den or '1'}"

