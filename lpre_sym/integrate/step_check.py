"""The step check of fixed-step runs (paper 2): eigenvalues a step h puts outside the stability region.

Before a fixed-step run (and when C code is generated) the undelayed model is
linearised at the start point (algebraic variables eliminated) and a
:class:`~lpre_sym.errors.StepSizeWarning` names every eigenvalue whose
``hλ`` lies outside the method's stability region, and every unstable
eigenvalue the region covers (it would look stable), with the largest stable
step. The messages are memoised on the frozen system.

``check`` (of :func:`lpre_sym.simulate`, :func:`lpre_sym.codegen`,
:func:`lpre_sym.fmu`) chooses how:

* ``"auto"`` (default): the exact check (every eigenvalue, a dense
  ``eigvals``) up to :data:`EXACT_CHECK_MAX` states, the bounds check above;
* ``True``: the exact check at any size;
* ``False``: no check.

The bounds check costs about what a few steps cost (sparse passes over the
state matrix, kept sparse: :func:`lpre_sym.core.spectral.eliminate_sparse`,
and 40 Arnoldi matrix-vector products; :func:`lpre_sym.core.spectral.spectral_bounds`):

* PROVEN part: the Gershgorin discs of the balanced state matrix contain every
  eigenvalue. When every disc scaled by h lies in the method's stability region
  (sampled on its boundary; the maximum modulus principle makes the boundary
  decide) and the proven spectral abscissa is ≤ 0, nothing is reported but a note.
* ESTIMATED part, otherwise: the Arnoldi Ritz values of largest magnitude. A
  Ritz value whose hλ lies outside the region gives the StepSizeWarning; the
  advised step is computed for the Ritz values' directions moved out to the
  proven radius bound (never smaller than the spectral radius), so it errs
  towards too small a step. Where only that safe bound, not a Ritz value, falls
  outside, a note says so and names ``check=True``.
"""

from __future__ import annotations

import numpy as np

from ..core.kernels import kernels
from ..core.linalg import COND_MAX, index1_condition
from ..core.memo import memo
from ..core.spectral import eliminate_sparse, spectral_bounds
from ..errors import SpecError, StepSizeWarning, warn
from ..model import System
from .regions import _EXACT_ADVICE_MAX, step_advice
from .registry import method as _method

__all__ = ["EXACT_CHECK_MAX", "check_mode"]

#: ``check="auto"``: the exact step check (every eigenvalue) up to this many states, the bounds above (a
#: dense eigvals of 400 states is of order 0.1 s; of 2,000, tens of seconds).
EXACT_CHECK_MAX = _EXACT_ADVICE_MAX


def check_mode(check, who: str):
    """``check`` of simulate / codegen / fmu checked: True, False or "auto" (SpecError naming it otherwise).

    Examples
    --------
    >>> check_mode("auto", "simulate"), check_mode(False, "codegen")
    ('auto', False)
    """
    if isinstance(check, (bool, np.bool_)):
        return bool(check)
    if isinstance(check, str) and check == "auto":
        return "auto"
    raise SpecError(f"{who}: `check` must be True (the exact step check), False (none) or 'auto' (exact up to "
                    f"{EXACT_CHECK_MAX} states, spectral bounds above); got {check!r}")


def _sparse_state_matrix(s: System, x0, z0, u0, p):
    """The undelayed state matrix at the start point as scipy CSR (z eliminated by a sparse LU); None where it
    is not finite, LinAlgError where dg/dz is singular."""
    nx = s.nx
    _, J, _ = kernels(s).steady_sparse(np.concatenate([np.ravel(x0), np.ravel(z0)]), u0, p)
    J = J.tocsc()
    if not np.all(np.isfinite(J.data)):
        return None
    if s.nz:
        gz = J[nx:, nx:]
        if not index1_condition(gz) <= COND_MAX:
            raise np.linalg.LinAlgError(f"model {s.name!r}: the algebraic Jacobian is singular at the start point")
        return eliminate_sparse(J[:nx, :nx], J[:nx, nx:], J[nx:, :nx], gz)
    return J[:nx, :nx].tocsr()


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


def _step_check(s, method_name, h, x0, z0, u0, p, notes, substeps=None, check="auto"):
    """Warn (StepSizeWarning) and note the eigenvalues a fixed step h treats wrongly (paper 2).

    ``check``: "auto", True (exact) or False (nothing; see the module docstring). The messages are
    memoised per (model, method, h, start point, substeps, check): a repeated run with nothing changed
    costs a dictionary lookup."""
    if check is False:
        return
    key = (method_name, float(h), *(np.asarray(v, float).tobytes() for v in (x0, z0, u0, p)),
           repr(sorted((substeps or {}).items())), check)
    msgs = memo(s, "step_check", key, lambda: _step_messages(s, method_name, h, x0, z0, u0, p, substeps, check),
                8)
    for note, warning in msgs:
        notes.append(note)
        if warning is not None:
            warn(warning, StepSizeWarning)


def _step_messages(s, method_name, h, x0, z0, u0, p, substeps, check="auto"):
    out = []
    if substeps:
        # multirate: each group's diagonal block against its own step, the rest against h
        taken = []
        for prefix, k in substeps.items():
            idx = [i for i, n in enumerate(s.x_names) if n.startswith(prefix) and i not in taken]
            taken += idx
            out += _step_check_block(s, method_name, h / k, x0, z0, u0, p, idx, f" (states {prefix}*, h/{k})",
                                     check)
        rest = [i for i in range(s.nx) if i not in taken]
        if rest:
            out += _step_check_block(s, method_name, h, x0, z0, u0, p, rest, " (the other states)", check)
        out.append(("multirate step check: diagonal blocks of the Jacobian only", None))
        return tuple(out)
    return tuple(_step_check_block(s, method_name, h, x0, z0, u0, p, None, "", check))


def _step_check_block(s, method_name, h, x0, z0, u0, p, idx, where, check="auto"):
    n = s.nx if idx is None else len(idx)
    if check == "auto" and n > EXACT_CHECK_MAX:
        return _bounds_check_block(s, method_name, h, x0, z0, u0, p, idx, where)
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



def _bounds_check_block(s, method_name, h, x0, z0, u0, p, idx, where):
    """The bounds step check of a large model (see the module docstring): (note, warning or None) pairs."""
    try:
        A = _sparse_state_matrix(s, x0, z0, u0, p)
    except np.linalg.LinAlgError:
        return [("step check skipped: the algebraic Jacobian is singular at the start point", None)]
    if A is None or A.shape[0] == 0:
        return []
    if idx is not None:
        A = A[idx][:, idx]
    b = spectral_bounds(A)
    tab = _method(method_name)
    n = A.shape[0]
    head = f"step check by spectral bounds ({n} states > EXACT_CHECK_MAX = {EXACT_CHECK_MAX}; check=True: exact)"
    if b.abscissa <= 0 and b.discs_inside(tab.stable, h):
        return [(f"{head}: h = {h:g} is stable for every eigenvalue (Gershgorin discs, |λ| ≤ {b.radius:.4g}, "
                 f"inside the stability region of {tab.label})" + where, None)]
    reps = b.representatives()
    adv = step_advice(reps, method=method_name)
    ritz = b.ritz[np.abs(b.ritz) > 0]
    outside = ritz[(ritz.real <= 0) & ~np.asarray(tab.stable(h * ritz), dtype=bool)] if ritz.size else ritz
    hs = adv.h_stable
    if outside.size:
        m = (f"h = {h:g}: h·λ of the estimated eigenvalue(s) {', '.join(_fmt(v) for v in outside[:4])} (Arnoldi) "
             f"lies outside the stability region of {adv.method.label}: the transient will show a numerical "
             f"instability that looks physical; a step safe for the largest eigenvalues (their directions at the "
             f"proven spectral radius bound {b.radius:.4g}) is h = {hs:.4g}; check=True runs the exact check")
        return [(m + where, f"model {s.name!r}{where}: {m}")]
    why = ("the discs reach the right half-plane (abscissa bound "
           f"{b.abscissa:.4g}), so unstable eigenvalues are not ruled out" if b.abscissa > 0 else
           "the discs are not all inside the stability region")
    return [(f"{head}: the largest eigenvalues (Arnoldi, |λ| ≈ {np.max(np.abs(ritz), initial=0.0):.4g}) are "
             f"inside the stability region of {tab.label} at h = {h:g}; not proven: {why}; h ≤ {hs:.4g} is stable "
             f"for their directions up to the proven radius {b.radius:.4g}" + where, None)]
