"""Paper 2's check of artificially inflated small factors: :func:`inflation_check`.

Paper 2 (Nei, 2022) inflates small dynamic factors (spool mass,
compressibility volume) so that a larger step is possible, and verifies the
choice with control runs at a step 5 … 10 times smaller and the inflated
factors reduced by the same ratio: no significant change in the
low-frequency components confirms it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import numpy as np

from ..errors import ModelError, SpecError, suggest as _suggest
from ..model import Model
from ..results.transient import SimulationResult
from .simulate import simulate

__all__ = ["inflation_check", "InflationReport"]


@dataclass
class InflationReport:
    """Result of :func:`inflation_check`.

    Attributes
    ----------
    differences : dict
        name -> largest absolute difference of the low-pass filtered transients.
    relative : dict
        name -> that difference over the variable's range in the reference run.
    worst : str
        The variable with the largest relative difference.
    max_relative : float
    ok : bool
        ``max_relative <= tol``.
    base, reference : SimulationResult
        The run as given, and the control run (h and inflated factors divided).
    factor, f_cut, tol : float
    """

    differences: Dict[str, float]
    relative: Dict[str, float]
    worst: str
    max_relative: float
    ok: bool
    base: SimulationResult
    reference: SimulationResult
    factor: float
    f_cut: float
    tol: float

    def __str__(self):
        return (f"inflation check (step and inflated factors / {self.factor:g}, low-pass {self.f_cut:g} Hz): "
                f"largest relative difference {100 * self.max_relative:.3g} % in {self.worst!r} -> "
                f"{'OK' if self.ok else 'SIGNIFICANT'} (tolerance {100 * self.tol:g} %)")


def _lowpass(t, v, f_cut):
    from scipy.signal import butter, sosfiltfilt

    fs = 1.0 / (t[1] - t[0])
    if f_cut >= 0.45 * fs or v.size < 16:
        return v
    sos = butter(2, f_cut / (0.5 * fs), output="sos")
    return sosfiltfilt(sos, v)


def inflation_check(build, t_end, *, factor=5, inflated=(), params=None, f_cut=50.0, tol=0.05, names=None,
                    method="euler", h=1e-3, **sim_kw) -> InflationReport:
    """Paper 2's check of artificially inflated small factors.

    Reruns the transient with the step and the inflated parameters (spool
    mass, compressibility volume, …) both divided by ``factor``, and reports
    the largest difference of the low-frequency content (both runs low-pass
    filtered at ``f_cut`` on the base grid).

    Parameters
    ----------
    build : callable or Model
        ``build(**params) -> Model``, or a model (its parameters are changed
        with ``with_parameters``).
    t_end : float
    factor : float, keyword-only
        The reduction ratio (the paper: 5 … 10).
    inflated : sequence of str, keyword-only
        Names of the inflated parameters.
    params : dict, keyword-only
        Parameter values (or build arguments) of the base run.
    f_cut : float, keyword-only
        Cut-off of the low-frequency content (Hz).
    tol : float, keyword-only
        Relative difference (to each variable's range) under which the
        inflation is judged harmless.
    names : sequence of str, keyword-only
        Variables compared (default: states and outputs).
    method, h, **sim_kw
        Passed to :func:`simulate`.

    Examples
    --------
    >>> from lpre_sym.model import Model
    >>> def build(m_s=1e-3):
    ...     m = Model("spool"); x = m.state("x", 0.0); v = m.state("v", 0.0); k = m.parameter("m_s", m_s)
    ...     m.ode(x, v); m.ode(v, (1 - x - 2 * v) / k); return m
    >>> rep = inflation_check(build, 2.0, factor=5, inflated=["m_s"], params={"m_s": 0.01}, h=1e-3, f_cut=5.0)
    >>> rep.ok
    True
    """
    params = dict(params or {})
    factor = float(factor)
    if not factor > 1:
        raise SpecError(f"factor must be above 1; got {factor}")

    def make(pv):
        if isinstance(build, Model):
            return build.with_parameters(**pv) if pv else build
        if callable(build):
            return build(**pv)
        raise ModelError(f"build must be a Model or a callable returning one, got {type(build).__name__}")

    base_model = make(params)
    known = base_model.parameters
    bad = [n for n in inflated if n not in known and n not in params]
    if bad:
        raise ModelError(f"inflated: {', '.join(repr(b) for b in bad)} not parameter(s) of model "
                         f"{base_model.name!r}" + _suggest(bad[0], known))
    ref_params = dict(params)
    for n in inflated:
        ref_params[n] = float(params.get(n, known.get(n))) / factor
    ref_model = make(ref_params)
    base = simulate(base_model, t_end, method=method, h=h, **sim_kw)
    ref = simulate(ref_model, t_end, method=method, h=h / factor, **sim_kw)
    if names is None:
        names = base.names["states"] + base.names["outputs"]
        names = [n for n in names if n in ref.values]
    t = base.t
    diffs: Dict[str, float] = {}
    rel: Dict[str, float] = {}
    for n in names:
        a = _lowpass(t, base[n], f_cut)
        b = _lowpass(t, np.interp(t, ref.t, ref[n]), f_cut)
        dmax = float(np.max(np.abs(a - b)))
        span = float(np.ptp(b)) or max(float(np.max(np.abs(b))), 1e-300)
        diffs[n], rel[n] = dmax, dmax / span
    worst = max(rel, key=lambda n: rel[n]) if rel else ""
    mr = rel.get(worst, 0.0)
    return InflationReport(diffs, rel, worst, mr, mr <= tol, base, ref, factor, float(f_cut), float(tol))

