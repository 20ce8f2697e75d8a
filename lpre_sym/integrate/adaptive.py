"""Step control of the embedded pairs: what an adaptive run reports, shared by its Python and C loops.

The controller itself (the error norm, the step factor) is described by
:func:`lpre_sym.integrate.dde_adaptive.run_adaptive`; ``"dopri5-adaptive"`` is
the recommended pair (its docstring says where Merson's and Bogacki–Shampine's
estimates fail, measured by ``tests/test_dopri5.py``).
"""

from __future__ import annotations

from ..errors import SimulationError

__all__ = []


def _step_exponent(tab):
    """The step controller's exponent ``1/(min(p, q) + 1)``: the estimate is taken as O(h^(q+1)) with ``q`` the
    tableau's ``error_order`` (the embedded solution's order unless stated; never above the order ``p``)."""
    return 1.0 / (min(int(tab.order), int(tab.error_order)) + 1)


def _adaptive_notes(notes, newton_bad, nd, breaks, tau_min, degree=3):
    if newton_bad:
        notes.append(f"Newton iterations for the algebraic variables did not converge in {newton_bad} step(s)")
    if nd:
        kind = ("a quintic Hermite history (each step's start, midpoint from a half step, and end)" if degree == 5
                else "a cubic Hermite history")
        notes.append(f"exact delays: method of steps over {kind}, steps landing on "
                     f"{breaks.size} breaking point(s), at most the shortest delay {tau_min:g} s")


def _adaptive_failure(s, mname, why, t, steps, rejected, part):
    return SimulationError(
        f"model {s.name!r}, {mname}: {why} at t = {t:.6g} after {steps} accepted and {rejected} "
        "rejected steps: the model is stiff for an explicit method, or non-smooth; use a fixed-step "
        "method with a stable h", part)


def _why(hc, h_min, max_steps):
    return (f"the step collapsed to h = {hc:.3g} < h_min = {h_min:.3g}" if hc < h_min
            else f"the step budget max_steps = {max_steps} was used up")

