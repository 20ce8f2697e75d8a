"""Results of a two-parameter stability chart: :class:`StabilityChart`, its :class:`Curve`\\ s and
:class:`Region`\\ s."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from .branch import _jsonable

__all__ = ["StabilityChart", "Curve", "Region"]


@dataclass(frozen=True)
class Curve:
    """A crossing curve: the parameter points where a root lies on the imaginary axis.

    Attributes
    ----------
    kind : str
        ``"hopf"`` (a pair ±iω, ω > 0) or ``"zero"`` (a real root at 0: det F_w = 0).
    points : numpy.ndarray
        (k, 2) the two parameters along the curve (each point on it to the corrector's tolerance).
    omega : numpy.ndarray
        (k,) the crossing frequency, rad/s (zeros for ``"zero"``).
    closed : bool
        True when the curve closes inside the rectangle.
    fold : bool
        For ``"zero"``: True when it is a fold curve of the equilibrium (F = 0, F_w v = 0 with the
        equilibrium moving), False for a zero root of an equilibrium that the parameters do not move
        (a linear model's origin).
    """

    kind: str
    points: np.ndarray = field(compare=False)
    omega: np.ndarray = field(compare=False)
    closed: bool = False
    fold: bool = False

    def to_dict(self):
        """Strict-JSON-ready values."""
        return _jsonable(dict(kind=self.kind, points=self.points, omega=self.omega, closed=self.closed,
                              fold=self.fold))


@dataclass(frozen=True)
class Region:
    """A connected region of the rectangle between the curves.

    Attributes
    ----------
    point : tuple of float
        The point where it was labelled.
    unstable : int
        The certified number of roots with Re λ ≥ 0 there (conjugates counted).
    certified : bool
        True when that count is the validated certificate of :func:`lpre_sym.stability`.
    """

    point: Tuple[float, float]
    unstable: int
    certified: bool

    def to_dict(self):
        """Strict-JSON-ready values."""
        return _jsonable(dict(point=list(self.point), unstable=self.unstable, certified=self.certified))


@dataclass
class StabilityChart:
    """The exact stability chart of a model in two parameters (see :func:`lpre_sym.stability_chart`).

    Attributes
    ----------
    names : tuple of str
        The two parameters (x axis, y axis).
    ranges : dict
        name -> (lo, hi).
    curves : list of Curve
    regions : list of Region
    grid : dict
        The coarse scan: ``x``, ``y`` (axes), ``unstable`` (ny, nx) the number of roots with
        Re λ > 0 and Im λ ≥ 0 found in the band at each scan point (-1 where no equilibrium), and
        ``region`` (ny, nx) the index of the region of each scan point.
    notes : list of str
    model : str
    op : tuple of float or None
        The model's own values of the two parameters, when inside the rectangle.
    """

    names: Tuple[str, str]
    ranges: Dict[str, Tuple[float, float]]
    curves: List[Curve]
    regions: List[Region]
    grid: dict
    notes: List[str] = field(default_factory=list)
    model: str = ""
    op: Optional[Tuple[float, float]] = None

    def to_dict(self) -> dict:
        """Strict-JSON-ready values (what ``lpre-sym chart --out FILE.json`` writes)."""
        return _jsonable(dict(model=self.model, names=list(self.names),
                              ranges={k: list(v) for k, v in self.ranges.items()},
                              curves=[c.to_dict() for c in self.curves],
                              regions=[r.to_dict() for r in self.regions],
                              grid={k: np.asarray(v) for k, v in self.grid.items()}, notes=self.notes))

    def to_xarray(self):
        """An ``xarray.Dataset``: the scan's ``unstable`` and ``region`` on (y, x), and the curves'
        points concatenated along ``curve_point`` with their ``curve`` index, ``kind`` and ``omega``."""
        import xarray as xr
        a, b = self.names
        pts = [c.points for c in self.curves]
        P = np.concatenate(pts) if pts else np.zeros((0, 2))
        idx = np.concatenate([np.full(len(c.points), i) for i, c in enumerate(self.curves)]) if pts else np.zeros(0, int)
        om = np.concatenate([c.omega for c in self.curves]) if pts else np.zeros(0)
        kinds = [c.kind for c in self.curves]
        return xr.Dataset(
            {"unstable": ((b, a), np.asarray(self.grid["unstable"])),
             "region": ((b, a), np.asarray(self.grid["region"])),
             "curve_" + a: (("curve_point",), P[:, 0]), "curve_" + b: (("curve_point",), P[:, 1]),
             "curve": (("curve_point",), idx), "omega": (("curve_point",), om)},
            coords={a: np.asarray(self.grid["x"]), b: np.asarray(self.grid["y"])},
            attrs=dict(model=self.model, kinds=",".join(kinds)))

    def plot(self, ax=None, *, path=None, grid: bool = False, overwrite: bool = False, sweep=None):
        """Draw the chart (see :func:`lpre_sym.plots.chart.plot_chart`); returns the Axes.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Draw into these axes (default: a new figure).
        path : str or path-like, optional
            Also save the figure there (atomic write).
        grid : bool
            Also draw the scan points (green stable, red unstable).
        overwrite : bool
            Replace an existing ``path``.
        sweep : SweepResult, optional
            A sweep of the same two parameters, drawn for comparison (stable points green, others red).
        """
        from ..plots.chart import plot_chart
        return plot_chart(self, ax=ax, path=path, grid=grid, overwrite=overwrite, sweep=sweep)

    def __repr__(self):
        return (f"<StabilityChart of {self.model!r} in ({self.names[0]}, {self.names[1]}): "
                f"{len(self.curves)} curves, {len(self.regions)} regions>")
