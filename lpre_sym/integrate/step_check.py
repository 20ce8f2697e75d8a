"""The step check of fixed-step runs (paper 2): eigenvalues a step h puts outside the stability region.

Before a fixed-step run (and when C code is generated) the undelayed model is
linearised at the start point (algebraic variables eliminated) and a
:class:`~lpre_sym.errors.StepSizeWarning` names every eigenvalue whose
``hλ`` lies outside the method's stability region, and every unstable
eigenvalue the region covers (it would look stable), with the largest stable
step. The messages are memoised on the frozen system.
"""

from __future__ import annotations

import numpy as np

from ..core.kernels import kernels
from ..core.memo import memo
from ..errors import StepSizeWarning, warn
from ..model import System
from .regions import step_advice
from .registry import method as _method

__all__ = []


def _jacobian_eigs(s: System, x0, z0, u0, p, idx=None):
    """Eigenvalues of the undelayed model linearised at the start point, z eliminated by the core
    (of the diagonal block of states ``idx`` when given); None where the matrix is not finite,
    LinAlgError where dg/dz is singular."""
    A, ok = kernels(s).state_matrix(x0, z0, u0, p)
    if not ok:
        raise np.linalg.LinAlgError(f"model {s.name!r}: the algebraic Jacobian is singular at the start point")
    if not np.all(np.isfinite(A)):
        return None
    if idx is not None:
        A = A[np.ix_(idx, idx)]
    return np.linalg.eigvals(A) if A.size else np.zeros(0, complex)


def _fmt(lam):
    lam = complex(lam)
    return f"{lam.real:.4g}" if lam.imag == 0 else f"{lam.real:.4g}{lam.imag:+.4g}j"


def _step_check(s, method_name, h, x0, z0, u0, p, notes, substeps=None):
    """Warn (StepSizeWarning) and note the eigenvalues a fixed step h treats wrongly (paper 2).

    The messages are memoised per (model, method, h, start point, substeps): a repeated run with
    nothing changed costs a dictionary lookup."""
    key = (method_name, float(h), *(np.asarray(v, float).tobytes() for v in (x0, z0, u0, p)),
           repr(sorted((substeps or {}).items())))
    msgs = memo(s, "step_check", key, lambda: _step_messages(s, method_name, h, x0, z0, u0, p, substeps), 8)
    for note, warning in msgs:
        notes.append(note)
        if warning is not None:
            warn(warning, StepSizeWarning)


def _step_messages(s, method_name, h, x0, z0, u0, p, substeps):
    out = []
    if substeps:
        # multirate: each group's diagonal block against its own step, the rest against h
        taken = []
        for prefix, k in substeps.items():
            idx = [i for i, n in enumerate(s.x_names) if n.startswith(prefix) and i not in taken]
            taken += idx
            out += _step_check_block(s, method_name, h / k, x0, z0, u0, p, idx, f" (states {prefix}*, h/{k})")
        rest = [i for i in range(s.nx) if i not in taken]
        if rest:
            out += _step_check_block(s, method_name, h, x0, z0, u0, p, rest, " (the other states)")
        out.append(("multirate step check: diagonal blocks of the Jacobian only", None))
        return tuple(out)
    return tuple(_step_check_block(s, method_name, h, x0, z0, u0, p, None, ""))


def _step_check_block(s, method_name, h, x0, z0, u0, p, idx, where):
    try:
        eigs = _jacobian_eigs(s, x0, z0, u0, p, idx)
    except np.linalg.LinAlgError:
        return [("step check skipped: the algebraic Jacobian is singular at the start point", None)]
    if eigs is None or eigs.size == 0:
        return []
    # the classification at this h is one vectorised evaluation; the advice (largest stable step,
    # a scan per eigenvalue) only when there is something to report
    tab = _method(method_name)
    inside = np.asarray(tab.stable(h * eigs), dtype=bool)
    unstable = eigs.real > 0
    if not np.any(~unstable & ~inside) and not np.any(unstable & inside):
        return []
    adv = step_advice(eigs, method=method_name)
    chk = adv.check(h)
    msgs = []
    if chk.outside_stability:
        msgs.append(f"h = {h:g}: h·λ of eigenvalue(s) {', '.join(_fmt(v) for v in chk.outside_stability)} lies "
                    f"outside the stability region of {adv.method.label}: the transient will show a numerical "
                    f"instability that looks physical; the largest stable step is h = {adv.h_stable:.4g}")
    if chk.hidden_unstable:
        msgs.append(f"h = {h:g}: the unstable eigenvalue(s) {', '.join(_fmt(v) for v in chk.hidden_unstable)} "
                    f"fall inside the stability region of {adv.method.label}: the physically unstable system will "
                    "look stable; use a smaller step or a method whose region does not reach into the right "
                    f"half-plane (largest stable step for the stable eigenvalues h = {adv.h_stable:.4g})")
    return [(m + where, f"model {s.name!r}{where}: {m}") for m in msgs]

