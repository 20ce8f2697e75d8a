"""An operating point: the values of every variable of a model at a steady state, by name."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict

import numpy as np

from ..errors import UnknownNameError, suggest

__all__ = ["OperatingPoint"]


@dataclass
class OperatingPoint:
    """A steady state: values of every variable by name.

    Attributes
    ----------
    x, z, u, p, d, y : numpy.ndarray
        States, algebraic variables, inputs, parameters, delay values (equal
        to their expressions at steady state), outputs.
    system : System
        The frozen model the point belongs to.
    residual : float
        The largest scaled residual at the solution.
    iterations : int
        Newton iterations used (pseudo-time steps included).
    method : str
        ``"newton"``, or ``"transient+newton"`` when pseudo-transient
        continuation brought the start values within Newton's reach.
    """

    x: np.ndarray
    z: np.ndarray
    u: np.ndarray
    p: np.ndarray
    d: np.ndarray
    y: np.ndarray
    system: Any
    residual: float = 0.0
    iterations: int = 0
    method: str = "newton"
    values: Dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        s = self.system
        for names, arr in ((s.x_names, self.x), (s.z_names, self.z), (s.u_names, self.u),
                           (s.p_names, self.p), (s.d_names, self.d), (s.y_names, self.y)):
            for n, v in zip(names, arr):
                self.values[n] = float(v)

    def __getitem__(self, name: str) -> float:
        try:
            return self.values[name]
        except KeyError:
            raise UnknownNameError(f"{name!r} is not a variable of model {self.system.name!r}"
                           + suggest(name, self.values)) from None

    def __contains__(self, name):
        return name in self.values

    def keys(self):
        return self.values.keys()

    def as_dict(self) -> Dict[str, float]:
        return dict(self.values)

    def __repr__(self):
        items = ", ".join(f"{k}={v:.6g}" for k, v in list(self.values.items())[:8])
        more = "" if len(self.values) <= 8 else ", …"
        return f"<OperatingPoint of {self.system.name!r}: {items}{more}>"

    def _repr_html_(self) -> str:
        import html

        s = self.system
        units = getattr(s, "units", {}) or {}
        rows = []
        for kind, names in (("state", s.x_names), ("algebraic", s.z_names), ("input", s.u_names),
                            ("output", s.y_names), ("delay", s.d_names), ("parameter", s.p_names)):
            for n in names:
                rows.append(f"<tr><td>{html.escape(n)}</td><td>{kind}</td><td>{self.values[n]:.10g}</td>"
                            f"<td>{html.escape(units.get(n) or '')}</td></tr>")
        return (f"<div><b>OperatingPoint</b> of {html.escape(s.name)} (residual {self.residual:.2g}, "
                f"{self.iterations} iterations, {html.escape(self.method)})<table><thead><tr><th>name</th><th>kind</th><th>value</th>"
                f"<th>unit</th></tr></thead><tbody>{''.join(rows)}</tbody></table></div>")

