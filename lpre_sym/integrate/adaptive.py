"""Step control of the embedded pairs: what an adaptive run reports, shared by its Python and C loops."""

from __future__ import annotations

from ..errors import SimulationError

__all__ = []


def _adaptive_notes(notes, newton_bad, nd, breaks, tau_min):
    if newton_bad:
        notes.append(f"Newton iterations for the algebraic variables did not converge in {newton_bad} step(s)")
    if nd:
        notes.append(f"exact delays: method of steps over a cubic Hermite history, steps landing on "
                     f"{breaks.size} breaking point(s), at most the shortest delay {tau_min:g} s")


def _adaptive_failure(s, mname, why, t, steps, rejected, part):
    return SimulationError(
        f"model {s.name!r}, {mname}: {why} at t = {t:.6g} after {steps} accepted and {rejected} "
        "rejected steps: the model is stiff for an explicit method, or non-smooth; use a fixed-step "
        "method with a stable h", part)


def _why(hc, h_min, max_steps):
    return (f"the step collapsed to h = {hc:.3g} < h_min = {h_min:.3g}" if hc < h_min
            else f"the step budget max_steps = {max_steps} was used up")

