"""What every integrator produces: :class:`Transient`, the computed arrays before they become a result.

The integrators of this layer return a :class:`Transient` (and attach the
part computed so far to a :class:`~lpre_sym.errors.SimulationError`);
:func:`lpre_sym.simulate` turns it into a :class:`lpre_sym.SimulationResult`
with the model's units. The protocol the integrators share is
:class:`lpre_sym.integrate.integrators.Integrator`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional

import casadi as ca
import numpy as np

from ..core.kernels import kernels

__all__ = ["Transient", "Run"]


@dataclass
class Transient:
    """The arrays of a computed transient, as the integrators return them.

    The fields are those of :class:`lpre_sym.SimulationResult`, which
    documents them and adds the units and the user's access by name.
    """

    t: np.ndarray
    values: Dict[str, np.ndarray]
    names: Dict[str, List[str]]
    cost: Dict[str, int]
    method: str
    h: Optional[float]
    notes: List[str] = field(default_factory=list)
    status: Optional[np.ndarray] = None
    model: str = ""


@dataclass
class Run:
    """One transient to compute: what :func:`lpre_sym.simulate` checked and every integrator reads.

    Attributes
    ----------
    system : System
        The frozen model (delays exact, or already approximated).
    method : str
        The integrator's name.
    t0, t_end, h : float
        The span and the step (the first step of the adaptive methods, the
        output spacing of the SUNDIALS integrators).
    x0, z0, u0, p : numpy.ndarray
        Start states, algebraic guesses, inputs at t0 and parameters.
    inputs : list
        The inputs of :func:`lpre_sym.integrate.inputs._parse_inputs`; ``tsym`` their time symbol.
    t_out : numpy.ndarray or None
        Output times.
    past : callable, dict or None
        The past of the delayed expressions (None: constant).
    step_lag, substeps
        Paper 2's step-lagging and multirate groups (fixed-step Runge–Kutta only).
    newton_iters, newton_tol : int, float
        The unrolled Newton iterations of the algebraic variables (and implicit formulas).
    rtol, atol, max_steps, h_min
        The error control of the adaptive methods and the integrators.
    jit, warn : bool
        Compile the loop; run the step check.
    check : True, False or "auto"
        How the step check runs (:mod:`lpre_sym.integrate.step_check`).
    delay_history : str or None
        ``"dense"``, ``"register"`` or None (the rule of
        :func:`lpre_sym.integrate.integrators.choose_delay_history`).
    notes : list of str
        Filled by the run.
    names : dict
        The result's names by kind.
    compile_stepper : callable or None
        ``compile_stepper(stepper)`` the compiled library of a fixed-step stepper
        (:func:`lpre_sym.jit_stepper`), given by the layer that exports C.
    """

    system: Any
    method: str
    t0: float
    t_end: float
    h: float
    x0: np.ndarray
    z0: np.ndarray
    u0: np.ndarray
    p: np.ndarray
    inputs: list
    tsym: Any = None
    t_out: Optional[np.ndarray] = None
    past: Any = None
    step_lag: Any = ()
    substeps: Optional[dict] = None
    newton_iters: int = 4
    newton_tol: float = 1e-8
    rtol: float = 1e-6
    atol: float = 1e-8
    max_steps: int = 1_000_000
    h_min: Optional[float] = None
    jit: bool = False
    warn: bool = True
    check: Any = "auto"
    delay_history: Optional[str] = None
    notes: List[str] = field(default_factory=list)
    names: Dict[str, List[str]] = field(default_factory=dict)
    compile_stepper: Optional[Callable] = None

    @property
    def varying(self) -> bool:
        """Some input is not a constant."""
        return any(i.const is None for i in self.inputs)

    @property
    def smooth_varying(self) -> bool:
        """Some input varies other than by steps (:func:`lpre_sym.steps`): the stages need their own times."""
        return any(i.const is None and i.steps is None for i in self.inputs)


def _on_grid(t_out, t0, h) -> bool:
    """Every output time on the step grid: ``np.allclose(k, round(k), atol=1e-9)`` for ``k = (t_out - t0) / h``
    (finite), without allclose's generality (a tenth of its time)."""
    k = (t_out - t0) / h
    r = np.round(k)
    return bool(np.all(np.abs(k - r) <= 1e-9 + 1e-5 * np.abs(r)))


def _outputs_at(s, x, z, u, p, d):
    """The outputs of ``s`` at one point."""
    if s.ny == 0:
        return np.zeros(0)
    return np.array(kernels(s).outputs(x, z, u, p, d)).ravel()


def _mat(v, rows, cols):
    """A CasADi result as a (rows, cols) array, also when rows == 0."""
    if rows == 0:
        return np.zeros((0, cols))
    a = v.full() if isinstance(v, ca.DM) else np.array(v, dtype=float)   # .full() is the fast copy
    return a.reshape(rows, cols, order="F") if a.shape != (rows, cols) else a
