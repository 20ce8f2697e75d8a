"""Results of a one-parameter continuation: :class:`Branch` (an equilibrium branch) and its
:class:`BranchEvent`\\ s (Hopf, fold and zero-root points)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import numpy as np

__all__ = ["Branch", "BranchEvent"]


def _jsonable(v):
    """Strict-JSON form of a value: complex as {"re", "im"}, NaN as None, ±inf as strings."""
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, (complex, np.complexfloating)):
        return {"re": _jsonable(float(v.real)), "im": _jsonable(float(v.imag))}
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return None
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return f
    return v


@dataclass(frozen=True)
class BranchEvent:
    """A special point of an equilibrium branch, located by Newton on its defining system.

    Attributes
    ----------
    kind : str
        ``"hopf"`` (a pair ±iω on the imaginary axis), ``"fold"`` (a turning point of the branch:
        a real root at 0 and the parameter's direction reverses) or ``"zero"`` (a real root crosses 0
        without a turn: a branch point, or a zero root of a trivial branch).
    parameter : float
        The parameter's value at the event.
    omega : float
        The crossing frequency, rad/s (0.0 for fold and zero).
    state : dict
        name -> value of the equilibrium at the event: states, algebraic variables, inputs.
    lyapunov : float or None
        The first Lyapunov coefficient of a Hopf point (negative: supercritical), when computed.
    name : str
        The parameter's name.
    eigenvalue : complex
        i·omega.
    eigenvector : numpy.ndarray or None
        The null vector: of M(iω) over [δx; δz; δd] for Hopf, of the steady Jacobian F_w over
        [δx; δz] for fold and zero (complex arrays).
    residual : float
        The norm of the defining system's residual at the returned point.
    index : int
        The event lies between branch points ``index`` and ``index + 1``.
    note : str
        Why a quantity is missing (e.g. the Lyapunov coefficient), or ``""``.
    """

    kind: str
    parameter: float
    omega: float
    state: Dict[str, float]
    lyapunov: Optional[float]
    name: str
    eigenvalue: complex
    eigenvector: Optional[np.ndarray] = field(default=None, compare=False)
    residual: float = 0.0
    index: int = 0
    note: str = ""

    def to_dict(self) -> dict:
        """The event as strict-JSON-ready values (the eigenvector left out)."""
        return _jsonable(dict(kind=self.kind, name=self.name, parameter=self.parameter, omega=self.omega,
                              eigenvalue=complex(self.eigenvalue), lyapunov=self.lyapunov, state=self.state,
                              residual=self.residual, index=self.index, note=self.note))

    def __str__(self):
        f = f", ω = {self.omega:.6g} rad/s" if self.kind == "hopf" else ""
        return f"{self.kind} at {self.name} = {self.parameter:.10g}{f}"


@dataclass
class Branch:
    """An equilibrium branch of the exact delay system in one parameter (see :func:`lpre_sym.continuation`).

    Attributes
    ----------
    name : str
        The continued parameter.
    parameter : numpy.ndarray
        (k,) its value at each branch point (not monotone where the branch turns at a fold).
    states : dict
        name -> (k,) values along the branch of every state and algebraic variable (inputs constant).
    rightmost : numpy.ndarray
        (k, r) complex: the r rightmost exact roots with Im λ ≥ 0 at each point, tracked point to
        point by Newton on det M(λ), sorted by real part (largest first); NaN where fewer.
    stable : numpy.ndarray
        (k,) bool: no root with Re λ ≥ 0. Certified by :func:`lpre_sym.stability` (the whole
        half-plane Re λ ≥ 0) where ``certified`` is True — at both ends and on both sides of every
        change of the verdict; elsewhere the verdict of the tracked roots, which the certificates on
        either side bracket.
    certified : numpy.ndarray
        (k,) bool: where ``stable`` rests on a certificate.
    unstable : numpy.ndarray
        (k,) int: the number of roots with Re λ ≥ 0 (conjugates counted), -1 where not certified.
    events : list of BranchEvent
        In the order met along the branch.
    orbits : list or None
        With ``orbits=True``: one ``OrbitBranch`` per Hopf event (in the order of ``events``), the
        periodic orbits born there continued to the end of the interval; else None.
    region : str
        The region the certified verdicts cover.
    notes : list of str
        What was re-seeded, inconsistent or left out.
    """

    name: str
    parameter: np.ndarray
    states: Dict[str, np.ndarray]
    rightmost: np.ndarray
    stable: np.ndarray
    certified: np.ndarray
    unstable: np.ndarray
    events: List[BranchEvent]
    orbits: Any = None
    region: str = "Re λ ≥ 0 (the whole closed right half-plane), certified by lpre_sym.stability"
    notes: List[str] = field(default_factory=list)
    model: str = ""

    def __len__(self):
        return int(self.parameter.size)

    def to_dict(self) -> dict:
        """The branch as strict-JSON-ready values (what ``lpre-sym continuation --json`` prints)."""
        return _jsonable(dict(model=self.model, name=self.name, parameter=self.parameter, states=self.states,
                              rightmost=self.rightmost, stable=self.stable, certified=self.certified,
                              unstable=self.unstable, events=[e.to_dict() for e in self.events],
                              region=self.region, notes=self.notes))

    def __repr__(self):
        ev = ", ".join(str(e) for e in self.events) or "no events"
        return f"<Branch of {self.model!r} in {self.name!r}: {len(self)} points; {ev}>"
