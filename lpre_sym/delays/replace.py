"""Graph-level delay replacement: each delay symbol replaced by an approximant's states.

Each delay symbol d_k = e_k(t − τ_k) is replaced, by substitution in the
CasADi expression graph, by the output of a rational approximant of
e^{−sτ_k} driven by e_k:

    τ_k dξ_k/dt = A ξ_k + B e_k,      d_k ≈ C ξ_k + D e_k,

with (A, B, C, D) the approximant's well-conditioned realisation in the
variable z = sτ (see :meth:`lpre_sym.Approximant.realization`).
The new states are named ``<delay>.x1 … <delay>.xn`` and start at rest: at the
equilibrium of the link for the value of e_k at the start point (a constant
past), by the start rule of :func:`lpre_sym.core.start.start_at_rest`, which
every run, export and operating point applies.
The choice ``"auto"`` (approximants chosen by the modes) is the analysis
layer's: :func:`lpre_sym.approximate`.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping, Tuple, Union

import casadi as ca
import numpy as np

from ..errors import DelayError, SpecError, suggest as _suggest
from ..model import Model
from ..model.dsl import _Var
from .approximants import approximant

__all__ = ["parse_scheme", "replace_delays", "Scheme"]

Scheme = Union[str, Mapping[str, str]]


def parse_scheme(model: Model, scheme: Scheme) -> Tuple[Dict[str, str], List[str]]:
    """The spec of each delay by name (lower case; ``"auto"`` and ``"exact"`` as given), and the names of
    the delays whose spec is ``"auto"``.

    ``scheme`` is one spec for every delay or a dict by delay name with ``"*"`` for the rest.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0)
    >>> m.ode(x, -m.delay(x, 0.01, name="d1") - m.delay(x, 0.02, name="d2"))
    >>> parse_scheme(m, {"d1": "auto", "*": "Pade:2"})
    ({'d1': 'auto', 'd2': 'pade:2'}, ['d1'])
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
            auto.append(d.name)
        out[d.name] = spec
    return out, auto


def replace_delays(model: Model, specs: Mapping[str, str]) -> Model:
    """A new model with each delay of ``model`` replaced by the approximant ``specs[name]`` (``"exact"`` keeps it).

    Each delay symbol d_k = e_k(t − τ_k) is replaced, by substitution in the
    expression graph, by the output of the approximant's realisation driven by
    e_k; its states ``<delay>.x1 … <delay>.xn`` start at the equilibrium of
    the link for the start value of e_k (a constant past). ``model`` is left
    unchanged; ``meta["approximation"]`` of the result records ``specs``.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0)
    >>> m.ode(x, -m.delay(x, 0.01, name="d1"))
    >>> replace_delays(m, {"d1": "pade:2"}).states
    ['x', 'd1.x1', 'd1.x2']
    """
    s = model.system()
    new = model.copy()
    delays = model.delays
    # start values of every delayed expression under a constant past
    start_env = _start_values(s)

    kept = []
    repl_syms: List[Any] = []
    repl_exprs: List[Any] = []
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
        # at rest the link holds xi = -A^-1 B e for its constant input e (its gain at s = 0 is 1)
        xi_unit = np.linalg.lstsq(A, -B.reshape(n), rcond=None)[0] if n else np.zeros(0)
        xi0 = xi_unit * start_env[k]
        e_rest = s.undelayed_e()[k]
        if model._rest:   # links of an earlier approximation inside e_k: at rest too
            earlier = [n for n in model._rest if ca.depends_on(e_rest, model._vars[n].sym)]
            if earlier:
                e_rest = ca.substitute(e_rest, ca.vertcat(*[model._vars[n].sym for n in earlier]),
                                       ca.vertcat(*[model._rest[n] for n in earlier]))
        for i in range(n):
            new_states.append((syms[i].name(), syms[i], rhs[i], float(xi0[i])))
            new._rest[syms[i].name()] = float(xi_unit[i]) * e_rest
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
