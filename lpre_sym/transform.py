"""Graph-level delay replacement: ``approximate(model, scheme)``.

Each delay symbol d_k = e_k(t − τ_k) is replaced, by substitution in the
CasADi expression graph, by the output of a rational approximant of
e^{−sτ_k} driven by e_k:

    τ_k dξ_k/dt = A ξ_k + B e_k,      d_k ≈ C ξ_k + D e_k,

with (A, B, C, D) the approximant's well-conditioned realisation in the
variable z = sτ (see :meth:`lpre_sym.approximants.Approximant.realization`).
The new states are named ``<delay>.x1 … <delay>.xn`` and start at the
equilibrium of the link for the start value of e_k (a constant past).
"""

from __future__ import annotations

from typing import Dict, Mapping, Optional, Sequence, Union

import casadi as ca
import numpy as np

from .errors import DelayError, SpecError
from .model import Model, _suggest

__all__ = ["approximate", "resolve_scheme"]

Scheme = Union[str, Mapping[str, str]]


def resolve_scheme(model: Model, scheme: Scheme, *, f_max: float = 50.0, phase_tol: float = 10.0,
                   amp_tol: float = 0.05, candidates: Optional[Sequence[str]] = None) -> Dict[str, str]:
    """The approximant spec chosen for each delay of ``model``, by delay name.

    ``scheme`` is one spec for every delay, ``"auto"`` (the cheapest
    approximant within the tolerances over 0 ≤ ωτ ≤ 2π f_max τ, per delay),
    or a dict by delay name with ``"*"`` for the rest; a value ``"exact"``
    keeps that delay.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0)
    >>> m.ode(x, -m.delay(x, 0.01, name="d1"))
    >>> resolve_scheme(m, {"*": "pade:2"})
    {'d1': 'pade:2'}
    """
    delays = model.delays
    names = [d.name for d in delays]
    if isinstance(scheme, str):
        mapping = {"*": scheme}
    elif isinstance(scheme, Mapping):
        mapping = dict(scheme)
        unknown = [k for k in mapping if k != "*" and k not in names]
        if unknown:
            raise DelayError(f"approximation scheme names unknown delay(s) {', '.join(map(repr, unknown))}; "
                             f"model {model.name!r} has delays {', '.join(map(repr, names)) or 'none'}"
                             + _suggest(unknown[0], names))
    else:
        raise SpecError(f"approximation scheme must be a spec string or a dict by delay name, got {scheme!r}")
    out = {}
    auto = []
    for d in delays:
        spec = mapping.get(d.name, mapping.get("*"))
        if spec is None:
            raise DelayError(f"no approximant given for delay {d.name!r}; add it to the scheme or give a "
                             "default with the key '*'")
        if not isinstance(spec, str):
            raise SpecError(f"approximant for delay {d.name!r} must be a spec string, got {spec!r}")
        spec = spec.strip().lower()
        if spec == "auto":
            auto.append(d)
        out[d.name] = spec
    if auto:
        from .approximants import select
        kw = {} if candidates is None else {"candidates": candidates}
        chosen = select([d.tau for d in auto], f_max, phase_tol=phase_tol, amp_tol=amp_tol, **kw)
        for d, spec in zip(auto, chosen):
            out[d.name] = spec
    return out


def approximate(model: Model, scheme: Scheme = "pade:4", *, f_max: float = 50.0, phase_tol: float = 10.0,
                amp_tol: float = 0.05, candidates: Optional[Sequence[str]] = None) -> Model:
    """Replace the delays of a model by rational approximants, in the graph.

    Parameters
    ----------
    model : Model
        Left unchanged.
    scheme : str or dict
        A spec for every delay (``"pade:4"``, ``"chain:4*pade:1"``, …), a
        dict by delay name with ``"*"`` for the rest, or ``"auto"``
        (also allowed as a dict value). ``"exact"`` keeps a delay.
    f_max, phase_tol, amp_tol, candidates
        For ``"auto"``: the band 0 … f_max (Hz), the allowed phase error
        (degrees) and amplitude error, and the candidate specs.

    Returns
    -------
    Model
        A new model; ``meta["approximation"]`` records the spec per delay.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0)
    >>> m.ode(x, -m.delay(x, 0.01, name="d1"))
    >>> ls.approximate(m, "pade:2").states
    ['x', 'd1.x1', 'd1.x2']
    """
    from .approximants import approximant

    model.check()
    specs = resolve_scheme(model, scheme, f_max=f_max, phase_tol=phase_tol, amp_tol=amp_tol,
                           candidates=candidates)
    s = model.system()
    new = model.copy()
    delays = model.delays
    # start values of every delayed expression under a constant past
    start_env = _start_values(s)

    kept = []
    repl_syms, repl_exprs = [], []
    new_states = []  # (name, sym, rhs_expr_before_subst, start)
    for k, d in enumerate(delays):
        spec = specs[d.name]
        if spec == "exact":
            kept.append(d.name)
            continue
        a = approximant(spec)
        a.check_stable(d.name)
        A, B, C, D = (np.asarray(v, dtype=float) for v in a.realization())
        n = A.shape[0]
        ek = d.expr
        if repl_syms:
            ek = ca.substitute(ek, ca.vertcat(*repl_syms), ca.vertcat(*repl_exprs))
        syms = []
        for i in range(n):
            nm = f"{d.name}.x{i + 1}"
            if nm in new._vars or nm in new._outputs:
                raise DelayError(f"delay {d.name!r}: the approximant state name {nm!r} is already taken; "
                                 "rename that variable or the delay")
            syms.append(ca.SX.sym(nm))
        xi = ca.vertcat(*syms)
        rhs = (ca.mtimes(ca.DM(A), xi) + ca.DM(B).reshape((n, 1)) * ek) / d.tau_expr
        out = ca.mtimes(ca.DM(C).reshape((1, n)), xi) + float(np.ravel(D)[0]) * ek
        e0 = start_env[k]
        xi0 = np.linalg.lstsq(A, -B.reshape(n) * e0, rcond=None)[0] if n else np.zeros(0)
        for i in range(n):
            new_states.append((syms[i].name(), syms[i], rhs[i], float(xi0[i])))
        repl_syms.append(d.symbol)
        repl_exprs.append(out)

    if repl_syms:
        rs, re_ = ca.vertcat(*repl_syms), ca.vertcat(*repl_exprs)

        def sub(ex):
            return ca.substitute(ex, rs, re_)
    else:
        def sub(ex):
            return ex

    new._odes = {n: sub(r) for n, r in model._odes.items()}
    new._algs = [(n, sub(r)) for n, r in model._algs]
    new._outputs = {n: sub(r) for n, r in model._outputs.items()}
    new._delays = [dict(dd, expr=sub(dd["expr"])) for dd in model._delays if dd["name"] in kept]
    for d in delays:
        if d.name not in kept:
            del new._vars[d.name]
            del new._by_hash[d.symbol.element_hash()]
    from .model import _Var
    for nm, sym, rhs, x0 in new_states:
        new._vars[nm] = _Var("state", nm, sym, x0, None, "approximant state")
        new._by_hash[sym.element_hash()] = nm
    for nm, sym, rhs, x0 in new_states:
        new._odes[nm] = sub(rhs)
    new._touch()
    new.meta = dict(model.meta)
    new.meta["approximation"] = dict(specs)
    new.check()
    return new


def _start_values(s) -> np.ndarray:
    """Values of each delayed expression at the start point with a constant past."""
    if s.nd == 0:
        return np.zeros(0)
    vals = s.delay_values(s.x0, s.z0, s.u0, s.p0)
    if not np.all(np.isfinite(vals)):
        bad = [s.d_names[i] for i in np.flatnonzero(~np.isfinite(vals))]
        raise DelayError(f"the delayed expression of {', '.join(map(repr, bad))} is not finite at the start "
                         "values; give start values where it can be evaluated")
    return vals
