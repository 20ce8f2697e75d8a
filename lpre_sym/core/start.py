"""The one start rule: where a run, an export and an operating point put the states that start at rest.

A delay replaced by an approximant (:func:`lpre_sym.approximate`) adds states
``<delay>.x1 … <delay>.xn`` whose value is not a physical start value but the
memory of the link: under a constant past of its input e_k they sit at the
link's equilibrium ξ = −A⁻¹B·e_k. :func:`start_at_rest` sets them there for the
start point of the run — the given states, the inputs at t0 and the
parameters of the run — exactly as the exact-delay runs hold the delayed
expressions at their value at t0 (a constant past), so that a model started at
its equilibrium stays there with exact and with approximated delays.
"""

from __future__ import annotations

from typing import Collection

import numpy as np

from ..errors import DelayError
from .kernels import consistent_z, kernels

__all__ = ["start_at_rest"]


def start_at_rest(s, x0, z0, u0, p, given: Collection[str] = ()):
    """The start states with every state that starts at rest set to its value at rest.

    Applied by every path that starts a transient or fills an operating point
    (``simulate`` with every method and ``jit``, the generated C's
    ``NAME_init``, the FMUs' initialization, ``linearize`` and the spectra
    given an operating point as a dict): the states of the approximants
    (:attr:`System.rest_index`) are set to the equilibrium of their constant
    past, the delayed expression e_k evaluated at (x0, z, u0, p) with every
    other delay equal to its undelayed value. When e_k depends on algebraic
    variables, z is their value at rest there, solved by Newton's method on g
    with every delay at its undelayed value and the approximants at rest
    (``consistent_z(..., at_rest=True)``, the rule the exact delays' start
    and the generated C's ``NAME_init`` follow). States named in ``given`` (a start the user
    wrote: a dict entry, an operating point's value, ``Model.set_values``) are
    used as given.

    Parameters
    ----------
    s : System
        The frozen model.
    x0, z0, u0, p : array_like
        Start states, algebraic guesses, the inputs at t0 and the parameters, in declaration order.
    given : collection of str, optional
        Names of states whose start value was given and is kept.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The start states and the algebraic values (consistent where the rule solved them, else ``z0``).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("lag"); x = m.state("x", 0.0); u = m.input("u", 1.0)
    >>> m.ode(x, u - m.delay(x, 0.3, name="d"))
    >>> s = ls.approximate(m, "pade:1").system()
    >>> x0, _ = start_at_rest(s, [2.0, 0.0], [], [1.0], [])
    >>> x0.round(12).tolist()      # d.x1 at rest for the constant past x = 2
    [2.0, 2.0]
    """
    x = np.array(x0, dtype=float).ravel()
    z = np.array(z0, dtype=float).ravel()
    u, p = np.asarray(u0, dtype=float).ravel(), np.asarray(p, dtype=float).ravel()
    at_rest = [k for k, i in enumerate(s.rest_index) if s.x_names[i] not in given]
    if not at_rest:
        return x, z
    idx = np.asarray(s.rest_index, dtype=int)[at_rest]
    kern = kernels(s)
    if kern.rest_uses_z:
        z = consistent_z(s, x, z, u, p, at_rest=True)
    x[idx] = _rest_values(s, kern, x, z, u, p)[at_rest]
    return x, z


def _rest_values(s, kern, x, z, u, p) -> np.ndarray:
    """The rest values of every state that starts at rest, finite or an error naming the state."""
    vals = np.asarray(kern.rest(x, z, u, p)).ravel()
    if not np.all(np.isfinite(vals)):
        bad = s.x_names[s.rest_index[int(np.flatnonzero(~np.isfinite(vals))[0])]]
        raise DelayError(f"model {s.name!r}: the approximant state {bad!r} has no finite value at rest: its "
                         "delayed expression is not finite at the start point; give start values (or inputs) "
                         "where it can be evaluated")
    return vals
