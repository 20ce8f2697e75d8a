"""Paper 2's step-lagging: which equations update which algebraic variables, when some lag a step.

"Step-lagging" (Russian "передергивание на шаг") takes some algebraic
variables from the previous step to avoid a joint solve; :func:`lag_partition`
splits the algebraic block so that both parts stay structurally solvable.
"""

from __future__ import annotations

import itertools
from typing import List, Tuple

import casadi as ca
import numpy as np

from ..errors import ModelError, suggest as _suggest
from ..model import as_system

__all__ = ["lag_partition"]


def _perfect(sp: np.ndarray) -> bool:
    if sp.shape[0] != sp.shape[1]:
        return False
    if sp.shape[0] == 0:
        return True
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    match = maximum_bipartite_matching(csr_matrix(sp.astype(float)), perm_type="column")
    return bool(np.all(match >= 0))


def lag_partition(system, step_lag) -> Tuple[List[int], List[int], List[int], List[int]]:
    """Split the algebraic block for step-lagging.

    Returns ``(ia, ea, ib, eb)``: the indices of the solved algebraic
    variables ``ia`` and the equations ``ea`` that determine them (with the
    lagged variables at their previous-step value), and of the lagged
    variables ``ib`` and the equations ``eb`` that update them at the end of
    the step (with ``ia`` fixed). ``step_lag`` is a sequence of names (the
    updating equations are then chosen automatically: a structurally
    nonsingular split, preferring the equations declared last) or a dict
    ``{variable: equation}``.

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> m = Model("s"); X = m.state("X", 1.0); p1 = m.algebraic("p1", 1); p2 = m.algebraic("p2", 1)
    >>> m.ode(X, -X + p1); m.alg(p1 - p2 - X, name="force"); m.alg(p1 + p2**2 - 3, name="flow")
    >>> lag_partition(m.system(), ["p2"])
    ([0], [0], [1], [1])
    """
    s = as_system(system, "step_lag")
    if isinstance(step_lag, str):
        step_lag = [step_lag]
    explicit = dict(step_lag) if isinstance(step_lag, dict) else None
    names = list(step_lag)
    bad = [n for n in names if n not in s.z_names]
    if bad:
        pool = s.z_names
        raise ModelError(f"step_lag: {', '.join(repr(b) for b in bad)} "
                         f"{'is' if len(bad) == 1 else 'are'} not algebraic variable(s) of model {s.name!r} "
                         f"(algebraic variables: {', '.join(pool) or 'none'})" + _suggest(bad[0], pool))
    ib = [s.z_names.index(n) for n in names]
    if len(set(ib)) != len(ib):
        raise ModelError("step_lag: a variable is listed twice")
    ia = [i for i in range(s.nz) if i not in ib]
    if not ib:
        return list(range(s.nz)), list(range(s.nz)), [], []
    sp = np.array(ca.DM(ca.jacobian(s.g, s.z).sparsity(), 1)) != 0
    if explicit is not None:
        eqs = []
        for n in names:
            e = explicit[n]
            if e not in s.g_names:
                raise ModelError(f"step_lag: equation {e!r} for {n!r} is not an algebraic equation of model "
                                 f"{s.name!r} (equations: {', '.join(s.g_names)})" + _suggest(e, s.g_names))
            eqs.append(s.g_names.index(e))
        ea = [j for j in range(s.nz) if j not in eqs]
        if not (_perfect(sp[np.ix_(ea, ia)]) and _perfect(sp[np.ix_(eqs, ib)])):
            raise ModelError(f"step_lag {explicit}: with these equations the split algebraic blocks are "
                             "structurally singular; pick equations that involve the variables they update")
        return ia, ea, ib, eqs
    count = 0
    for eb in itertools.combinations(range(s.nz - 1, -1, -1), len(ib)):
        count += 1
        if count > 20000:
            break
        ea = [j for j in range(s.nz) if j not in eb]
        if _perfect(sp[np.ix_(ea, ia)]) and _perfect(sp[np.ix_(list(eb), ib)]):
            return ia, ea, ib, sorted(eb)
    raise ModelError(f"step_lag {names}: no split of the algebraic equations of model {s.name!r} leaves both "
                     "blocks solvable; give step_lag as a dict {variable: equation}")

