"""Sensitivities of exact characteristic roots to parameters: :func:`lpre_sym.sensitivity`."""

from __future__ import annotations

import numpy as np

from ..errors import SpecError, SpectrumError, UnknownNameError, suggest
from ..model import as_system
from .bifurcation import defining, null_vectors
from .linear import _as_op

__all__ = ["sensitivity"]


def sensitivity(model, roots, names, op=None) -> np.ndarray:
    """dλ/dp of simple exact roots λ of the delay system, by automatic differentiation.

    For a simple root λ of det M(λ; w, p) = 0 with right and left null vectors v, u
    (M v = 0, u^H M = 0),

        dλ/dp_j = −(u^H (dM/dp_j) v) / (u^H (∂M/∂λ) v),

    where dM/dp_j is the *total* derivative: the operating point moves with the parameter,
    dw/dp_j = −F_w⁻¹ F_{p_j}, and the delays τ_k(p) with it. Every derivative is CasADi's exact one
    through the model's graph (:mod:`lpre_sym.analysis.bifurcation`).

    Parameters
    ----------
    model : Model or System
    roots : complex or array_like of complex
        Roots of the model at ``op`` (e.g. from :func:`lpre_sym.exact_spectrum`).
    names : str or list of str
        Parameter names.
    op : OperatingPoint or dict, optional
        Default: ``steady_state(model)``.

    Returns
    -------
    numpy.ndarray
        (nroots, nparams) complex.

    Raises
    ------
    UnknownNameError
        A name that is not a parameter.
    SpectrumError
        A value that is not a root (σ_min of M(λ) above 1e-6 of its largest), or a multiple root
        (u^H M'(λ) v vanishes: dλ/dp does not exist).
    SpecError
        ``roots`` not finite numbers.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x"); a = m.parameter("a", -1.0)
    >>> m.ode(x, a * x)                                     # λ = a
    >>> ls.sensitivity(m, [-1.0], ["a"]).real.round(12).tolist()
    [[1.0]]
    """
    s = as_system(model, "sensitivity")
    names = [names] if isinstance(names, str) else list(names)
    for nm in names:
        if not isinstance(nm, str) or nm not in s.p_names:
            raise UnknownNameError(f"sensitivity: {nm!r} is not a parameter of model {s.name!r}"
                                   + (suggest(nm, s.p_names) if isinstance(nm, str) else ""))
    try:
        lam = np.atleast_1d(np.asarray(roots, dtype=complex)).ravel()
    except (TypeError, ValueError):
        raise SpecError(f"sensitivity: `roots` must be complex numbers; got {roots!r}") from None
    if not np.all(np.isfinite(lam)):
        raise SpecError("sensitivity: every root in `roots` must be finite")
    op = _as_op(s, op)
    D = defining(s)
    w = np.concatenate([op.x, op.z])
    u, p = np.asarray(op.u, float), np.asarray(op.p, float)
    cols = [s.p_names.index(nm) for nm in names]
    N = D.N
    if N:
        _, Fw, Fp = D.F(w, u, p)
        dw = -np.linalg.solve(Fw, Fp[:, cols]) if np.linalg.cond(Fw) < 1e14 else None
        if dw is None:
            raise SpectrumError(f"sensitivity: the steady-state Jacobian of model {s.name!r} is singular at op "
                                "(a fold or a zero root): the operating point does not move smoothly with "
                                "the parameters")
    else:
        dw = np.zeros((0, len(cols)))
    out = np.empty((lam.size, len(cols)), complex)
    for i, z in enumerate(lam):
        v, uu, rel = null_vectors(D.M(w, u, p, z))
        if rel > 1e-6:
            raise SpectrumError(f"sensitivity: λ = {z:.6g} is not a root of model {s.name!r} at op (σ_min/σ_max "
                                f"of M(λ) is {rel:.1e}); pass roots from ls.exact_spectrum at the same op")
        q, dq = D.bilinear(w, u, p, z.real, z.imag, uu.real, uu.imag, v.real, v.imag)
        dq = np.asarray(dq.full())
        dq = dq[0] + 1j * dq[1]                         # d(u^H M v) over [w; p; Re λ]
        dlam = dq[N + s.np_]
        if abs(dlam) <= 1e-9 * max(1.0, float(np.max(np.abs(dq)))):
            raise SpectrumError(f"sensitivity: λ = {z:.6g} is a multiple root of model {s.name!r} "
                                "(u^H M'(λ) v = 0): dλ/dp does not exist there")
        total = dq[N + np.asarray(cols)] + dq[:N] @ dw
        out[i] = -total / dlam
    return out
