"""Periodic orbits as the user gets them: :class:`PeriodicOrbit` (one period, by name, its multipliers) and
:class:`OrbitBranch` (orbits continued in a parameter)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..errors import ModelError, UnknownNameError, require, suggest
from ..plots.orbit import plot_orbit, plot_orbit_branch

__all__ = ["PeriodicOrbit", "OrbitBranch", "OrbitEvent", "lagrange", "evaluate_profile"]


def lagrange(nodes, xi):
    """The Lagrange basis through ``nodes`` at ``xi`` (numpy arrays or CasADi rows): a list, one per node."""
    out = []
    for a, na in enumerate(nodes):
        term = 1.0
        for b, nb in enumerate(nodes):
            if b != a:
                term = term * (xi - nb) / (na - nb)
        out.append(term)
    return out


def evaluate_profile(nodes, m, Y, Z, s):
    """States (nx, n) and algebraic variables (nz, n) of a collocation profile at the scaled times s (periodic).

    The states are the degree-``m`` polynomials through the equidistant nodes of each mesh interval
    (``nodes``: the N + 1 mesh points on [0, 1]); the algebraic variables the degree m − 1 polynomials
    through the Gauss–Legendre points.
    """
    nodes = np.asarray(nodes, dtype=float)
    N = len(nodes) - 1
    Nc = N * m
    s = np.mod(np.atleast_1d(np.asarray(s, dtype=float)), 1.0)
    i = np.clip(np.searchsorted(nodes, s, side="right") - 1, 0, N - 1)
    xi = (s - nodes[i]) / np.diff(nodes)[i]
    X = sum(Y[:, (i * m + l) % Nc] * L for l, L in enumerate(lagrange(np.linspace(0, 1, m + 1), xi)))
    if Z.shape[0]:
        c = (np.polynomial.legendre.leggauss(m)[0] + 1) / 2
        Zv = sum(Z[:, i * m + l] * L for l, L in enumerate(lagrange(c, xi)))
    else:
        Zv = np.zeros((0, len(s)))
    return np.atleast_2d(X), np.atleast_2d(Zv)


@dataclass
class PeriodicOrbit:
    """A periodic orbit of a model, computed by collocation (:func:`lpre_sym.periodic_orbit`).

    Attributes
    ----------
    period : float
        T, in the model's time unit.
    t : numpy.ndarray
        The mesh times over one period, 0 … T (both ends: the first and last values agree).
    x : numpy.ndarray
        (len(t), nstates) the states there; ``po[name]`` a state or algebraic variable by name.
    floquet : numpy.ndarray
        The Floquet multipliers by descending modulus (the trivial one near 1 among them).
    stable : bool
        True iff every multiplier but the trivial one has modulus below 1 − ``tolerance``: stable to the
        accuracy of the discretisation. False otherwise — unstable, or not decided (a multiplier within
        ``tolerance`` of the unit circle, or a mesh so coarse that the trivial multiplier is far from 1,
        which ``notes`` then says).
    verdict : str
        "stable", "unstable" or "undecided" in words, with the multiplier margin it rests on.
    tolerance : float
        The margin of that verdict: 10 × the distance of the trivial multiplier from 1 (a measure of the
        discretisation error), at least 1e-8.
    params : dict
        The model's parameter values on the orbit.
    iterations, residual
        Newton's iterations and the last residual (max norm).
    """

    period: float
    mesh: np.ndarray
    degree: int
    Y: np.ndarray
    Z: np.ndarray
    x_names: Tuple[str, ...]
    z_names: Tuple[str, ...]
    floquet: np.ndarray
    params: Dict[str, float]
    model: str = ""
    iterations: int = 0
    residual: float = 0.0
    units: Dict[str, Optional[str]] = field(default_factory=dict)
    notes: List[str] = field(default_factory=list)

    # -- the multipliers ---------------------------------------------------------
    @property
    def trivial(self) -> complex:
        """The multiplier nearest 1 (the trivial one)."""
        return complex(self.floquet[int(np.argmin(np.abs(self.floquet - 1)))]) if len(self.floquet) else 1.0

    @property
    def nontrivial(self) -> np.ndarray:
        """The multipliers without the trivial one."""
        if not len(self.floquet):
            return self.floquet
        k = int(np.argmin(np.abs(self.floquet - 1)))
        return np.delete(self.floquet, k)

    @property
    def tolerance(self) -> float:
        return max(1e-8, 10 * abs(self.trivial - 1))

    @property
    def stable(self) -> bool:
        mu = self.nontrivial
        return bool(len(mu) == 0 or np.max(np.abs(mu)) < 1 - self.tolerance)

    @property
    def verdict(self) -> str:
        """The orbit's stability in words, with what it rests on: "stable", "unstable" or "undecided", to
        the multipliers' accuracy ``tolerance`` (a discretisation estimate, not a certificate)."""
        if self.stable:
            return f"stable (nontrivial Floquet multipliers inside |μ| < 1 − {self.tolerance:.1g})"
        k = self.unstable_count
        if k:
            return f"unstable ({k} Floquet multiplier{'s' if k > 1 else ''} outside |μ| > 1 + {self.tolerance:.1g})"
        return f"undecided (a Floquet multiplier within {self.tolerance:.1g} of the unit circle)"

    @property
    def unstable_count(self) -> int:
        """Nontrivial multipliers outside the unit circle (by more than ``tolerance``)."""
        return int(np.count_nonzero(np.abs(self.nontrivial) > 1 + self.tolerance))

    # -- values ------------------------------------------------------------------
    @property
    def nodes(self) -> np.ndarray:
        """The scaled times s = t/T of the state nodes, 0 … 1."""
        m = self.degree
        s = (self.mesh[:-1, None] + np.linspace(0, 1, m + 1)[None, :-1] * np.diff(self.mesh)[:, None]).ravel()
        return np.append(s, 1.0)

    @property
    def t(self) -> np.ndarray:
        return self.nodes * self.period

    @property
    def x(self) -> np.ndarray:
        return np.concatenate([self.Y, self.Y[:, :1]], axis=1).T

    def evaluate(self, t) -> Dict[str, np.ndarray]:
        """name -> values at the times ``t`` (any reals: the orbit is periodic), from the collocation
        polynomials.

        Parameters
        ----------
        t : float or array_like
            Times, in the model's time unit, from the orbit's phase 0.
        """
        X, Z = evaluate_profile(self.mesh, self.degree, self.Y, self.Z, np.asarray(t, dtype=float) / self.period)
        out = {n: X[i] for i, n in enumerate(self.x_names)}
        out.update({n: Z[i] for i, n in enumerate(self.z_names)})
        return out

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.x_names:
            return self.x[:, self.x_names.index(name)]
        if name in self.z_names:
            return self.evaluate(self.t)[name]
        raise UnknownNameError(f"{name!r} is not a state or algebraic variable of the orbit of model "
                               f"{self.model!r}" + suggest(name, self.x_names + self.z_names))

    def _fine(self, name: str, n: int = 32):
        """(s, values) on ``n`` points per mesh interval."""
        if name not in self.x_names + self.z_names:
            self[name]   # raises, naming it
        s = (self.mesh[:-1, None] + np.linspace(0, 1, n, endpoint=False)[None, :] * np.diff(self.mesh)[:, None]).ravel()
        return s, self.evaluate(s * self.period)[name]

    def extremes(self, name: str) -> Tuple[float, float]:
        """(min, max) of a state or algebraic variable over the orbit: the extremes of its collocation
        polynomial, sampled at 32 points per mesh interval and refined by golden-section search between the
        neighbours of the extreme samples.

        Parameters
        ----------
        name : str
            A state or algebraic variable.
        """
        s, v = self._fine(name)
        out = []
        for sgn in (1.0, -1.0):
            k = int(np.argmax(sgn * v))
            a, b = s[k - 1] if k else s[-1] - 1.0, s[k + 1] if k + 1 < len(s) else 1.0 + s[0]
            f = lambda u, sgn=sgn: -sgn * self.evaluate(np.array([u]) * self.period)[name][0]
            g = 0.5 * (np.sqrt(5) - 1)
            c, d = b - g * (b - a), a + g * (b - a)
            fc, fd = f(c), f(d)
            for _ in range(60):          # golden section to ~1e-13 of the bracket
                if fc < fd:
                    b, d, fd = d, c, fc
                    c = b - g * (b - a)
                    fc = f(c)
                else:
                    a, c, fc = c, d, fd
                    d = a + g * (b - a)
                    fd = f(d)
            out.append(max(sgn * v[k], -min(fc, fd)) * sgn)
        return float(out[1]), float(out[0])

    def amplitude(self, name: str) -> float:
        """max − min of a state or algebraic variable over the orbit (see :meth:`extremes`).

        Parameters
        ----------
        name : str
            A state or algebraic variable.
        """
        lo, hi = self.extremes(name)
        return hi - lo

    def to_pandas(self):
        """One period as a :class:`pandas.DataFrame`: index ``t`` (the mesh times), one column per state and
        algebraic variable; ``df.attrs`` holds ``period``, ``floquet``, ``stable`` and ``units``.

        Raises
        ------
        MissingDependencyError
            pandas is not installed.
        """
        pd = require("pandas", "pandas", "PeriodicOrbit.to_pandas()")
        vals = self.evaluate(self.t)
        vals.update({n: self.x[:, i] for i, n in enumerate(self.x_names)})
        df = pd.DataFrame({n: vals[n] for n in self.x_names + self.z_names}, index=pd.Index(self.t, name="t"))
        df.attrs.update(period=self.period, floquet=self.floquet, stable=self.stable, model=self.model,
                        units={n: self.units.get(n) for n in self.x_names + self.z_names})
        return df

    def plot(self, names=None, ax=None, **kwargs):
        """Plot one period against time (see :func:`lpre_sym.plots.plot_orbit`).

        Parameters
        ----------
        names : str or sequence of str, optional
            Variables (default: the states).
        ax : Axes, optional
        **kwargs
            Passed on (``figsize``, ``title``).
        """
        return plot_orbit(self, names, ax=ax, **kwargs)

    def __repr__(self):
        return (f"<PeriodicOrbit of {self.model!r}: period {self.period:.6g}, "
                f"{self.verdict.split(' (')[0]}, {len(self.mesh) - 1} intervals of degree {self.degree}>")


@dataclass(frozen=True)
class OrbitEvent:
    """A bifurcation of orbits flagged between two orbits of a branch by their multipliers.

    ``kind``: ``"period_doubling"`` (a multiplier crossed −1), ``"fold"`` (a real multiplier crossed +1
    besides the trivial one: a fold of orbits or a branch point), ``"torus"`` (a complex pair crossed the
    unit circle). ``index``: the orbit after the crossing; ``parameter``: the mean of the two values.
    """

    kind: str
    parameter: float
    index: int


@dataclass
class OrbitBranch:
    """Periodic orbits continued in one parameter (:func:`lpre_sym.analysis.periodic.orbit_branch`).

    Attributes
    ----------
    name : str
        The continuation parameter.
    orbits : list of PeriodicOrbit
    events : list of OrbitEvent
        Period doublings, folds and torus bifurcations flagged by the multipliers.
    """

    name: str
    orbits: List[PeriodicOrbit]
    events: List[OrbitEvent] = field(default_factory=list)
    notes: List[str] = field(default_factory=list)

    @property
    def parameter(self) -> np.ndarray:
        return np.array([o.params[self.name] for o in self.orbits])

    @property
    def period(self) -> np.ndarray:
        return np.array([o.period for o in self.orbits])

    @property
    def stable(self) -> np.ndarray:
        return np.array([o.stable for o in self.orbits], dtype=bool)

    @property
    def floquet(self) -> List[np.ndarray]:
        return [o.floquet for o in self.orbits]

    @property
    def period_doubling(self) -> np.ndarray:
        """True at the orbits just after a period doubling."""
        return self._flag("period_doubling")

    @property
    def fold(self) -> np.ndarray:
        """True at the orbits just after a fold of orbits (a multiplier through +1)."""
        return self._flag("fold")

    def _flag(self, kind):
        out = np.zeros(len(self.orbits), dtype=bool)
        for e in self.events:
            if e.kind == kind:
                out[e.index] = True
        return out

    def amplitude(self, name: str) -> np.ndarray:
        """max − min of a variable on each orbit (:meth:`PeriodicOrbit.amplitude`).

        Parameters
        ----------
        name : str
            A state or algebraic variable.
        """
        if not self.orbits:
            raise ModelError(f"the orbit branch in {self.name!r} holds no orbits")
        return np.array([o.amplitude(name) for o in self.orbits])

    def __len__(self):
        return len(self.orbits)

    def plot(self, name: str, ax=None, **kwargs):
        """Amplitude of ``name`` against the parameter, stable orbits solid, unstable dashed
        (:func:`lpre_sym.plots.plot_orbit_branch`).

        Parameters
        ----------
        name : str
            A state or algebraic variable.
        ax : Axes, optional
        **kwargs
            Passed on (``figsize``, ``title``).
        """
        return plot_orbit_branch(self, name, ax=ax, **kwargs)

    def __repr__(self):
        p = self.parameter
        span = f"{p.min():.6g} .. {p.max():.6g}" if len(p) else "empty"
        return f"<OrbitBranch in {self.name!r}: {len(self.orbits)} orbits, {span}, {len(self.events)} events>"
