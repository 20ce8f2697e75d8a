"""A computed transient as the user gets it: :class:`SimulationResult` (times, values by name, units)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from ..errors import UnknownNameError, require, suggest as _suggest
from ..integrate.base import Transient
from ..plots.transient import plot_transient

__all__ = ["SimulationResult"]


@dataclass
class SimulationResult(Transient):
    """A computed transient.

    Attributes
    ----------
    t : numpy.ndarray
        Output times.
    values : dict
        name -> numpy array over ``t``, for states, algebraic variables,
        outputs and inputs; also ``res[name]``.
    names : dict
        ``{"states": [...], "algebraics": [...], "outputs": [...], "inputs": [...]}``.
    cost : dict
        ``steps`` (accepted), ``rhs_evals``, ``rejected``.
    method : str
    h : float or None
        The fixed step (the first step for adaptive methods, None for integrators).
    notes : list of str
        What the run did that the caller should know (sampled inputs, …).
    status : numpy.ndarray or None
        Per-step status of a fixed-step run (0 clean, 1 Newton not converged);
        with ``t_out``, per output time the largest code since the previous one.
    model : str
        The model's name.
    units : dict
        name -> unit string (or None) of each variable.
    """

    units: Dict[str, Optional[str]] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[name]
        except KeyError:
            raise UnknownNameError(f"{name!r} is not a variable of this result" + _suggest(name, self.values)) from None

    def __contains__(self, name):
        return name in self.values

    def keys(self):
        return self.values.keys()

    def to_dict(self) -> dict:
        """Plain lists and numbers (JSON-ready)."""
        return {"model": self.model, "method": self.method, "h": self.h, "t": self.t.tolist(),
                "values": {k: np.asarray(v).tolist() for k, v in self.values.items()},
                "names": {k: list(v) for k, v in self.names.items()}, "cost": dict(self.cost),
                "notes": list(self.notes)}

    def __repr__(self):
        return (f"<SimulationResult {self.model!r} {self.method}: {len(self.t)} points, "
                f"t = {self.t[0]:g} … {self.t[-1]:g}, {self.cost.get('steps', 0)} steps>")

    # -- export (pandas, figures, notebooks) ---------------------------------------
    def _columns(self) -> List[str]:
        order = [n for kind in ("states", "algebraics", "outputs", "inputs") for n in self.names.get(kind, [])]
        return [n for n in order if n in self.values] + [n for n in self.values if n not in order]

    def to_pandas(self):
        """The transient as a :class:`pandas.DataFrame`: index ``t``, one column per name.

        Columns are the states, algebraic variables, outputs and inputs, in
        that order. ``df.attrs["units"]`` maps each column (and ``"t"``) to
        its unit from the model (None where the model gives none);
        ``df.attrs`` also holds ``model``, ``method`` and ``h``.

        Raises
        ------
        MissingDependencyError
            pandas is not installed (``pip install 'lpre_sym[pandas]'``).

        Examples
        --------
        >>> import lpre_sym as ls
        >>> m = ls.Model("lag"); x = m.state("x", 0.0, unit="m"); u = m.input("u", 1.0)
        >>> m.ode(x, (u - x) / 0.1)
        >>> df = ls.simulate(m, 0.01, method="rk4", h=1e-3).to_pandas()
        >>> df.index.name, list(df.columns), df.attrs["units"]["x"]
        ('t', ['x', 'u'], 'm')
        """
        pd = require("pandas", "pandas", "SimulationResult.to_pandas()")
        cols = self._columns()
        df = pd.DataFrame({n: np.asarray(self.values[n], dtype=float) for n in cols},
                          index=pd.Index(np.asarray(self.t, dtype=float), name="t"))
        units = {"t": "s"}
        units.update({n: self.units.get(n) for n in cols})
        df.attrs.update(units=units, model=self.model, method=self.method, h=self.h)
        return df

    def plot(self, names=None, ax=None, **kwargs):
        """Plot variables against time (see :func:`lpre_sym.plots.plot_transient`).

        Parameters
        ----------
        names : str or sequence of str, optional
            The variables to plot (default: the states and outputs).
        ax : Axes or sequence of Axes, optional
            Existing axes, one per unit group (variables of one unit share a panel).
        **kwargs
            Passed on to :func:`~lpre_sym.plots.plot_transient` (``figsize``, ``title``).

        Returns
        -------
        matplotlib.figure.Figure
        """
        return plot_transient(self, names, ax=ax, **kwargs)

    def _repr_html_(self) -> str:
        import html

        rows = []
        for n in self._columns():
            v = np.asarray(self.values[n], dtype=float)
            kind = next((k[:-1] for k, ns in self.names.items() if n in ns), "")
            fin = v[np.isfinite(v)]
            lo, hi = (f"{fin.min():.6g}", f"{fin.max():.6g}") if fin.size else ("", "")
            rows.append(f"<tr><td>{html.escape(n)}</td><td>{html.escape(kind)}</td>"
                        f"<td>{html.escape(self.units.get(n) or '')}</td><td>{v[0]:.6g}</td><td>{v[-1]:.6g}</td>"
                        f"<td>{lo}</td><td>{hi}</td></tr>")
        h = "" if self.h is None else f", h = {self.h:g} s"
        head = (f"<b>SimulationResult</b> {html.escape(self.model)}: {html.escape(str(self.method))}{h}, "
                f"{len(self.t)} points, t = {self.t[0]:g} … {self.t[-1]:g} s, {self.cost.get('steps', 0)} steps")
        notes = "".join(f"<li>{html.escape(x)}</li>" for x in self.notes)
        return (f"<div>{head}<table><thead><tr><th>name</th><th>kind</th><th>unit</th><th>first</th>"
                f"<th>last</th><th>min</th><th>max</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
                + (f"<ul>{notes}</ul>" if notes else "") + "</div>")

