"""Inputs given as steps (piecewise constant in time): :func:`steps` and its :class:`Steps`, integrated exactly.

A callable input is sampled at the stages of each step, so a jump inside a
step (or at its end) is smeared over it and the run is first order there. An
input given as :func:`steps` tells the integrators where it jumps, and every
path integrates it exactly:

* the fixed-step runs split the step that contains a jump time ``T`` in two
  (as the breaking points of exact delays are split), and every stage of a
  step sees the value of the piece the step lies in (the value right of ``T``
  for the step that starts at ``T``); the multistep methods restart with
  their starter after ``T``;
* the embedded pairs land on ``T``; CVODES and IDAS integrate piece by piece;
* with exact delays the jumps are discontinuity sources like the start: the
  breaking points ``T + Σ k_i τ_i`` are added, and a jump of a delayed
  expression is kept in the Hermite history as two points at ``T`` (its
  limits from the left and from the right).

At a jump time the run's values are those right of it (as the input's own
value there): the states are continuous, the algebraic variables and the
outputs are solved with the new input.

Examples
--------
>>> import lpre_sym as ls
>>> u = ls.steps(0.0, [(0.5, 1.0), (1.5, -2.0)])
>>> u.times, u.values
((0.5, 1.5), (0.0, 1.0, -2.0))
>>> [float(u(t)) for t in (0.0, 0.5, 1.0, 2.0)]
[0.0, 1.0, 1.0, -2.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Tuple

import casadi as ca
import numpy as np

from ..core.validate import _as_real, _shown
from ..errors import ModelError

__all__ = ["Steps", "steps"]


@dataclass(frozen=True)
class Steps:
    """An input that is piecewise constant: ``start`` until the first jump, then each jump's value.

    Made by :func:`steps` (see there). The value is right-continuous: at a
    jump time it is the new value. Its data are checked when a run uses it
    (the message names the input) or when it is called.

    Parameters
    ----------
    start : float
        The value before the first jump.
    jumps : sequence of (float, float)
        ``(T, value)`` pairs: at time ``T`` (s) the input jumps to ``value``;
        the times increase.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> u = ls.Steps(1.0, [(0.2, 3.0)])
    >>> u == ls.steps(1.0, [(0.2, 3.0)]), float(u(0.1)), float(u(0.2))
    (True, 1.0, 3.0)
    """

    start: Any
    jumps: Any = ()

    def __post_init__(self):
        # a tuple of pairs (hashable, immutable) whenever it is one; anything else is kept for the check
        try:
            jumps = tuple(tuple(j) for j in self.jumps)
        except TypeError:
            return
        object.__setattr__(self, "jumps", jumps)

    def checked(self, what: str = "steps") -> Tuple[np.ndarray, np.ndarray]:
        """``(times, values)``: the jump times (increasing) and the values, ``values[0]`` the start value.

        Parameters
        ----------
        what : str
            How the message of an error starts (e.g. ``"input 'u'"``).

        Raises
        ------
        ModelError
            A value or time that is not a finite number, a jump that is not a
            ``(T, value)`` pair, or times that do not increase.

        Examples
        --------
        >>> import lpre_sym as ls
        >>> ls.steps(0.0, [(0.5, 1.0)]).checked()[0].tolist()
        [0.5]
        >>> ls.steps(0.0, [(0.5, 1.0), (0.2, 2.0)]).checked("input 'u'")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        lpre_sym.errors.ModelError: input 'u': the jump times of ls.steps must increase: jump 2 at t = 0.2 ...
        """
        head = f"{what}: "
        v0 = _number(self.start, head + "the start value of ls.steps")
        try:
            pairs = [tuple(j) for j in self.jumps]
        except TypeError:
            raise ModelError(head + "ls.steps expects the jumps as a sequence of (T, value) pairs; got "
                             + _shown(self.jumps)) from None
        times, values = np.empty(len(pairs)), np.empty(len(pairs) + 1)
        values[0] = v0
        for i, pair in enumerate(pairs):
            if len(pair) != 2:
                raise ModelError(head + f"jump {i + 1} of ls.steps must be a (T, value) pair; got {_shown(pair)}")
            times[i] = _number(pair[0], head + f"the time of jump {i + 1} of ls.steps")
            values[i + 1] = _number(pair[1], head + f"the value of jump {i + 1} of ls.steps")
            if i and not times[i] > times[i - 1]:
                raise ModelError(head + f"the jump times of ls.steps must increase: jump {i + 1} at t = "
                                 f"{times[i]:g} is not after jump {i} at t = {times[i - 1]:g}")
        return times, values

    @property
    def times(self) -> Tuple[float, ...]:
        """The jump times (checked)."""
        return tuple(float(t) for t in self.checked()[0])

    @property
    def values(self) -> Tuple[float, ...]:
        """The start value and each jump's value (checked)."""
        return tuple(float(v) for v in self.checked()[1])

    def __call__(self, t):
        """The value at ``t``: a number or array for numbers, an expression for a CasADi symbol.

        Parameters
        ----------
        t : float, array_like or casadi.SX / casadi.MX
            The time(s), s.
        """
        times, values = self.checked()
        if isinstance(t, (ca.SX, ca.MX)):
            out = type(t)(values[0])
            for tk, vk in zip(times, values[1:]):
                out = ca.if_else(t >= float(tk), float(vk), out)
            return out
        return values[np.searchsorted(times, np.asarray(t, float), "right")]


def steps(start, jumps) -> Steps:
    """An input that jumps at given times and is constant between them, integrated exactly.

    Give it to :func:`lpre_sym.simulate` as an input
    (``inputs={"u": ls.steps(0.0, [(0.5, 1.0)])}``): every integration
    path splits its steps at the jump times ``T`` (the fixed-step methods
    split the step that contains ``T`` in two and restart the multistep
    methods after it; the adaptive methods land on ``T``; CVODES and IDAS
    integrate piece by piece), so the method keeps its order, where a
    callable input with the same values is sampled across the jump (first
    order). With exact delays the jumps of a delayed input propagate as
    breaking points ``T + Σ k_i τ_i``, which the steps land on too.

    The value is right-continuous (at ``T`` it is the new value). A jump at
    or before the run's start sets the start value; one after its end has
    no effect.

    Parameters
    ----------
    start : float
        The value before the first jump.
    jumps : sequence of (float, float)
        ``(T, value)`` pairs in increasing ``T`` (s): at ``T`` the input
        becomes ``value``.

    Returns
    -------
    Steps
        Also a callable of ``t`` (numbers, arrays or CasADi symbols).

    Raises
    ------
    ModelError
        When a run uses it (naming the input) or it is called: a value or
        time that is not a finite number, or times that do not increase.

    Examples
    --------
    >>> import math, lpre_sym as ls
    >>> m = ls.Model("lag"); x = m.state("x", 0.0); u = m.input("u", 0.0)
    >>> m.ode(x, (u - x) / 0.1)
    >>> res = ls.simulate(m, 1.0, method="rk4", h=1e-3, inputs={"u": ls.steps(0.0, [(0.5, 1.0)])})
    >>> abs(float(res["x"][-1]) - (1 - math.exp(-5))) < 1e-10
    True
    """
    return Steps(start, jumps)


def _number(v, what: str) -> float:
    f = _as_real(v)
    if f is None:
        raise ModelError(f"{what} must be a number; got {_shown(v)}")
    if not math.isfinite(f):
        raise ModelError(f"{what} is {f}; give a finite number")
    return f


# -- the jumps of a run ------------------------------------------------------------------------------------


def snap_tolerance(t0: float, t_end: float, tau_max: float = 0.0) -> float:
    """The time within which a history read or a landing counts as at a jump: rounding of the times only."""
    return 1e-13 * max(1.0, abs(t0), abs(t_end), abs(tau_max))


def run_jumps(inputs, t0: float, t_last: float, tol: float) -> np.ndarray:
    """The jump times of a run's step inputs inside ``(t0, t_last]`` (those within ``tol`` of ``t0`` or before
    it set the start value, those after ``t_last`` do nothing), sorted, times within ``tol`` merged."""
    found = [inp.steps[0] for inp in inputs if getattr(inp, "steps", None) is not None]
    if not found:
        return np.zeros(0)
    allt = np.sort(np.concatenate(found))
    allt = allt[(allt > t0 + tol) & (allt <= t_last + tol)]
    if allt.size < 2:
        return allt
    return allt[np.concatenate([[True], np.diff(allt) > tol])]


def on_grid(jumps: np.ndarray, t0: float, h: float, n_steps: int):
    """``(k, snapped)``: for each jump the index of the grid point ``t0 + k h`` it is on (within ``1e-9 h``),
    or -1, and the jumps with those on the grid moved onto it."""
    k = np.rint((jumps - t0) / h).astype(np.int64)
    uni = t0 + h * k
    on = (np.abs(jumps - uni) <= 1e-9 * h) & (k >= 0) & (k <= n_steps)
    return np.where(on, k, -1), np.where(on, uni, jumps)


def jumping_delays(s, stepped):
    """``(delay name, input name)`` of each delayed expression of ``s`` that jumps with a step input (the
    inputs ``stepped``, indices): it depends on one directly, or through the algebraic variables."""
    through_z = {i for i in stepped if s.nz and ca.depends_on(s.g, s.u[i])}
    return [(s.d_names[k], s.u_names[i]) for k in range(s.nd) for i in stepped
            if ca.depends_on(s.e[k], s.u[i]) or (i in through_z and ca.depends_on(s.e[k], s.z))]
