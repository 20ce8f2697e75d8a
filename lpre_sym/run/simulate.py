"""Transients: :func:`simulate`, the one entry that checks the request and hands it to an integrator.

The integration method is an :class:`~lpre_sym.integrate.integrators.Integrator`
(:func:`~lpre_sym.integrate.integrators.integrator` by name): the fixed-step
Runge–Kutta and multistep methods iterate their step in the CasADi graph
(``mapaccum``, no Python per step) or compiled, the embedded pairs
(``"merson-adaptive"``, ``"bs32-adaptive"``) control the local error, CVODES
and IDAS go through ``casadi.integrator``. Exact delays are simulated as
delay differential equations (the method of steps over a dense Hermite
history, steps landing on the breaking points) by the fixed-step Runge–Kutta
methods (h at most the shortest delay) and by the pairs.

Before a fixed-step run the undelayed model is linearised at the start point
(algebraic variables eliminated) and a :class:`~lpre_sym.errors.StepSizeWarning`
names every eigenvalue whose ``hλ`` lies outside the method's stability
region, and every unstable eigenvalue the region covers (it would look
stable), with the largest stable step (paper 2).
"""

from __future__ import annotations

import math
from typing import Dict, List, Mapping, Optional

import numpy as np

from ..analysis.auto import approximate
from ..core.start import start_at_rest
from ..core.validate import _as_real, check_int, check_mapping, check_real
from ..errors import DelayError, LpreError, ModelError, SimulationError, SpecError, suggest as _suggest
from ..export.jit import jit_stepper
from ..integrate.base import Run, Transient
from ..integrate.inputs import _parse_inputs, _sample
from ..integrate.integrators import integrator, refuse_exact_delays
from ..integrate.step_check import check_mode
from ..model import Model, System
from ..results.transient import SimulationResult

__all__ = ["simulate"]


def _parameter_vector(s: System, delay_system: System, params, notes):
    """The model's parameter values with ``params`` (name -> number) in their place.

    A parameter that sets a delay time is refused (``delay_system``: the model before its delays were
    approximated): the exact-delay histories, the register buffers and the approximants are sized or
    built from the delay times of the model's own values.
    """
    p = s.p0.copy()
    if not params:
        return p
    unknown = [n for n in params if n not in s.p_names]
    if unknown:
        raise ModelError(f"params: {', '.join(repr(n) for n in unknown)} "
                         f"{'is' if len(unknown) == 1 else 'are'} not parameter(s) of model {s.name!r} "
                         f"(parameters: {', '.join(s.p_names) or 'none'})" + _suggest(unknown[0], s.p_names))
    ds = delay_system
    sets_delay: Dict[str, List[str]] = {}
    for k, idx in enumerate(ds.delay_parameters()):
        for j in sorted(idx):
            sets_delay.setdefault(ds.p_names[j], []).append(ds.d_names[k])
    changed = []
    for name, val in params.items():
        v = _as_real(val)
        if v is None or not math.isfinite(v):
            raise ModelError(f"params: the value of parameter {name!r} must be a finite number; got {val!r}")
        i = s.p_names.index(name)
        if v == p[i]:
            continue
        if name in sets_delay:
            raise DelayError(f"params: parameter {name!r} sets the delay time of "
                             f"{', '.join(repr(d) for d in sets_delay[name])}, whose history (or approximant) is "
                             "built for the model's own value; build the model with that value instead (e.g. "
                             "ls.load_model(..., " + name + "=...) or a new Model)")
        changed.append(f"{name} = {v:g} (model: {p[i]:g})")
        p[i] = v
    if changed:
        notes.append("parameters: " + ", ".join(changed))
    return p


def _start(s: System, start):
    """(x0, z0, held inputs, the names whose start was given) from ``start``."""
    x0, z0, u0 = s.x0.copy(), s.z0.copy(), s.u0.copy()
    if start is None:
        return x0, z0, u0, frozenset()
    if hasattr(start, "x") and hasattr(start, "z") and hasattr(start, "system"):
        vals = start.as_dict() if hasattr(start, "as_dict") else dict(start.values)
    elif isinstance(start, Mapping):
        vals = dict(start)
        pool = s.x_names + s.z_names + s.u_names
        bad = [n for n in vals if n not in pool]
        if bad:
            raise ModelError(f"start: {', '.join(repr(b) for b in bad)} not a state, algebraic variable or input "
                             f"of model {s.name!r}" + _suggest(bad[0], pool))
    else:
        raise ModelError(f"start must be a dict of values by name or an OperatingPoint, got {type(start).__name__}")
    for names, arr in ((s.x_names, x0), (s.z_names, z0), (s.u_names, u0)):
        for i, n in enumerate(names):
            if n in vals:
                arr[i] = check_real(vals[n], f"start[{n!r}]", "simulate", error=ModelError)
    return x0, z0, u0, frozenset(vals)


def _real(v, name, *, positive=False, nonneg=False, allow_none=False):
    """:func:`~lpre_sym.errors.check_real` for simulate, a plain finite float let through at once."""
    if type(v) is float and v - v == 0.0 and (v > 0.0 if positive else v >= 0.0 if nonneg else True):
        return v
    return check_real(v, name, "simulate", positive=positive, nonneg=nonneg, allow_none=allow_none)


def _int(v, name, minimum):
    """:func:`~lpre_sym.errors.check_int` for simulate, a plain int let through at once."""
    if type(v) is int and v >= minimum:
        return v
    return check_int(v, name, "simulate", minimum=minimum)



def simulate(model, t_end, *, method="euler", h=1e-3, inputs=None, delays=None, step_lag=(), substeps=None,
             t_out=None, start=None, past=None, t0=0.0, jit=False, rtol=1e-6, atol=1e-8, warn=True,
             newton_iters=4, newton_tol=1e-8, max_steps=1_000_000, h_min=None, f_max=50.0,
             delay_history=None, params=None, check="auto") -> SimulationResult:
    """Simulate a transient.

    Parameters
    ----------
    model : Model
    t_end : float
        End time (s).
    method : str, keyword-only
        ``"euler"``, ``"rk2"``, ``"heun"``, ``"rk4"``, ``"merson"``, ``"rk2-pc"`` (fixed step),
        the multistep methods ``"ab2"``, ``"ab3"``, ``"ab4"``, ``"implicit-euler"``,
        ``"trapezoid"``, ``"bdf2"`` (fixed step, delay-free models, ``jit=True`` too; see
        :mod:`lpre_sym.integrate.multistep`),
        ``"bs32"``, ``"dopri5"`` (fixed step), ``"dopri5-adaptive"`` (Dormand–Prince 5(4), the pair of
        SciPy's RK45, with error control: the recommended adaptive method, whose global error follows
        ``rtol`` on nonlinear problems, exact delays included), ``"merson-adaptive"`` (Merson with error
        control; its estimate is right only for linear problems, so its error drifts from the
        tolerance as the tolerance tightens), ``"bs32-adaptive"`` (Bogacki–Shampine 3(2), many times
        the steps at tight tolerances; both measured by ``tests/test_dopri5.py``), ``"cvodes"`` (ODEs),
        ``"idas"`` (DAEs and ODEs).
    h : float, keyword-only
        The fixed step; the first step of the adaptive methods; the default
        output spacing of the integrators.
    inputs : dict, keyword-only
        ``name -> number or callable(t)``. A callable is traced with a CasADi
        symbol when it accepts one (``np.sin``, ``lambda t: 1 + 0.1*ca.sin(t)``)
        so that integrators see the exact input; otherwise it is sampled
        (at the stage times for fixed-step methods, on a grid of spacing
        ``h/10`` linearly interpolated otherwise) with an
        :class:`~lpre_sym.errors.InputSamplingWarning` and a note.
        An input that jumps, ``ls.steps(v0, [(T1, v1), ...])``
        (:func:`lpre_sym.steps`), is integrated exactly: every method
        splits its steps at the jump times, where a callable is sampled
        across the jump (first order); a jump at or before ``t0`` sets the
        start value, one after ``t_end`` does nothing.
    delays : None or approximant spec, keyword-only
        None: exact delays, simulated as a delay differential equation
        (:mod:`lpre_sym.integrate.history`: a numeric Hermite history, steps landing on the
        breaking points, so the method keeps its order with τ off the step
        grid) by every fixed-step method and by the adaptive methods.
        A spec (``"pade:4"``, ``"auto"``, a dict by delay name): the model is
        first passed through :func:`lpre_sym.approximate`.
    step_lag : sequence of str or dict, keyword-only
        Algebraic variables that take the previous step's value (paper 2's
        step-lagging), fixed-step methods only.
    substeps : dict, keyword-only
        ``{prefix: k}`` multirate integration (fixed-step methods only).
    t_out : array_like, keyword-only
        Output times (within [t0, t_end]); default: every step of a fixed-step
        run, the accepted steps of ``"merson-adaptive"``, a grid of spacing
        ``h`` for the integrators. Fixed-step values are linearly
        interpolated onto ``t_out`` (noted); a fixed-step run stores only the
        steps next to the output times while it runs (its memory does not
        grow with the number of steps), and ``status`` then holds, per output
        time, the largest code of the steps since the previous one.
    start : dict or OperatingPoint, keyword-only
        Start values by name (states, algebraic guesses, inputs' held values).
        The states of approximated delays (``delays=SPEC``, or a model from
        :func:`lpre_sym.approximate`) that ``start`` does not name start at
        rest for the constant past of the start point — the given states, the
        inputs at t0, the run's parameters — the rule of
        :func:`lpre_sym.core.start.start_at_rest`, so that a model started at
        its equilibrium stays there with exact and with approximated delays.
    past : callable or dict, keyword-only
        The past of the delayed expressions (see
        :meth:`lpre_sym.Stepper.initial_history`); default constant.
    t0 : float, keyword-only
    jit : bool, keyword-only
        Compile the step to C (:func:`lpre_sym.jit_stepper`); states,
        algebraic variables and outputs (delay-dependent ones included) come
        from the compiled loop. The stepper, the step check and the compiled
        library are memoised per model, method, h and options, the inputs'
        Functions by their structure, and the exact-delay runs' plans (breaking
        points, start point, the C loop's arguments) by the call's values, all
        on the model's frozen system (an edited model starts afresh), so a
        repeated call costs little more than the C loop.
        With exact delays (h at most the shortest delay): the delay step and,
        for a constant past, the whole fixed-step loop with its Hermite
        history (:mod:`lpre_sym.integrate.history`); with the adaptive methods the whole
        loop (step control, landing on ``t_out`` and breaking points, the
        history, the output) in C, taking the same steps as ``jit=False``.
    rtol, atol : float, keyword-only
        Tolerances of the adaptive methods and the integrators.
    warn : bool, keyword-only
        Run the step-size check before a fixed-step run (False: none, whatever ``check``).
    check : True, False or "auto", keyword-only
        How the step check runs: ``"auto"`` exact (every eigenvalue) up to
        :data:`lpre_sym.integrate.step_check.EXACT_CHECK_MAX` states and by
        spectral bounds (Gershgorin discs, Arnoldi estimates; about the cost of
        a few steps) above; ``True`` exact at any size; ``False`` none (see
        :mod:`lpre_sym.integrate.step_check`).
    newton_iters, newton_tol : keyword-only
        The unrolled Newton iterations for the algebraic variables.
    max_steps : int, keyword-only
        Step budget of ``"merson-adaptive"``.
    h_min : float, keyword-only
        Smallest step of ``"merson-adaptive"`` (default ``1e-12·max(1, |t_end|)``).
    f_max : float, keyword-only
        With ``delays="auto"``: the band (Hz) whose modes the approximants
        must reproduce (see :func:`lpre_sym.approximate`).
    delay_history : None, "dense" or "register", keyword-only
        Exact delays in a fixed-step run, by the rule codegen, fmu and
        jit_stepper follow (:func:`lpre_sym.integrate.integrators.choose_delay_history`):
        None (default) ``"dense"`` wherever it can run — a Runge–Kutta method,
        ``h`` at most the shortest delay — else ``"register"`` with a note.
        ``"dense"``: the delay differential equation of
        :mod:`lpre_sym.integrate.history`; ``"register"``: the shift registers
        inside the step (:func:`lpre_sym.build_stepper`), which lose order when
        a delay is not a multiple of h. The generated C and the FMUs compile
        the same history, step for step.
    params : dict, keyword-only
        ``name -> number``: parameter values for this run in place of the
        model's, without rebuilding it (the step, its compiled library and
        the step check are the model's, called with these values; the
        result's ``notes`` list the values changed). A parameter that sets a
        delay time is refused (``DelayError``): the delay's history or
        approximant is built for the model's own value.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        A value became NaN/Inf (the message gives time, step and the first
        variable; ``.result`` holds the transient up to there), the adaptive
        step collapsed, or an integrator failed.
    DelayError
        Exact delays with an integrator (use an adaptive method, or pass ``delays=SPEC``).
    ModelError, SpecError
        Unknown input names, bad options.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> from lpre_sym import simulate
    >>> m = ls.Model("lag"); x = m.state("x", 0.0); u = m.input("u", 1.0)
    >>> m.ode(x, (u - x) / 0.1)
    >>> res = simulate(m, 1.0, method="rk4", h=1e-3)
    >>> round(float(res["x"][-1]), 6) == round(1 - math.exp(-10), 6)
    True

    The same model with another time constant, without rebuilding it:

    >>> m2 = ls.Model("lag2"); x2 = m2.state("x", 0.0); T = m2.parameter("T", 0.1)
    >>> m2.ode(x2, (1.0 - x2) / T)
    >>> res = simulate(m2, 1.0, method="rk4", h=1e-3, params={"T": 0.5})
    >>> round(float(res["x"][-1]), 6) == round(1 - math.exp(-2), 6), res.notes[-1]
    (True, 'parameters: T = 0.5 (model: 0.1)')
    """
    if not isinstance(model, Model):
        raise ModelError(f"simulate expects an lpre_sym Model, got {type(model).__name__}")
    if delay_history not in (None, "dense", "register"):
        raise SpecError(f"delay_history must be None (dense where it can run), 'dense' or 'register'; got "
                        f"{delay_history!r}")
    integ = integrator(method)
    opts = _checked_options(t0=t0, t_end=t_end, h=h, rtol=rtol, atol=atol, newton_iters=newton_iters,
                            newton_tol=newton_tol, max_steps=max_steps, h_min=h_min, f_max=f_max, jit=jit, warn=warn)
    check = check_mode(check, "simulate")
    inputs = check_mapping(inputs, "inputs", "simulate", error=ModelError) or None
    params = check_mapping(params, "params", "simulate", error=ModelError) or None
    notes: List[str] = []
    user_model = model
    delay_system = model.system() if params else None
    if delays is not None:
        if model.delays:
            model = approximate(model, delays, f_max=opts["f_max"])
            notes.append(f"delays replaced by approximants: {model.meta.get('approximation', delays)}")
        else:
            notes.append("delays= ignored: the model has no delays")
    s = model.system()
    _check_features(integ, s, step_lag, substeps)
    x0, z0, u_start, given = _start(s, start)
    ins, tsym = _parse_inputs(s, inputs, u_start)
    t0 = opts["t0"]
    u0 = np.array([i.const if i.const is not None else _sample(i, np.array([t0]))[0] for i in ins]) if ins \
        else np.zeros(0)
    p = _parameter_vector(s, delay_system, params, notes) if params and delay_system is not None else s.p0.copy()
    x0, z0 = start_at_rest(s, x0, z0, u0, p, given)
    run = Run(system=s, method=integ.name, t0=t0, t_end=opts["t_end"], h=opts["h"], x0=x0, z0=z0, u0=u0, p=p,
              inputs=ins, tsym=tsym, t_out=_checked_t_out(t_out, t0, opts["t_end"]), past=past, step_lag=step_lag,
              substeps=substeps, newton_iters=opts["newton_iters"], newton_tol=opts["newton_tol"],
              rtol=opts["rtol"], atol=opts["atol"], max_steps=opts["max_steps"], h_min=opts["h_min"],
              jit=bool(opts["jit"]), warn=bool(opts["warn"]) and check is not False, check=check,
              delay_history=delay_history, notes=notes,
              names={kind: list(ns) for kind, ns in _names(s)}, compile_stepper=jit_stepper)
    try:
        transient = integ.run(run)
    except SimulationError as exc:
        if isinstance(exc.result, Transient):
            exc.result = _as_result(exc.result, user_model)
        raise
    return _as_result(transient, user_model)


def _checked_options(*, t0, t_end, h, rtol, atol, newton_iters, newton_tol, max_steps, h_min, f_max, jit, warn):
    """simulate's numeric and flag arguments, checked (each error names the argument)."""
    t0, t_end = _real(t0, "t0"), _real(t_end, "t_end")
    if not t_end > t0:
        raise SpecError(f"`t_end` must be after t0 = {t0:g}; got {t_end:g}")
    out = dict(t0=t0, t_end=t_end, h=_real(h, "h", positive=True), rtol=_real(rtol, "rtol", positive=True),
               atol=_real(atol, "atol", nonneg=True), newton_iters=_int(newton_iters, "newton_iters", 0),
               newton_tol=_real(newton_tol, "newton_tol", positive=True), max_steps=_int(max_steps, "max_steps", 1),
               h_min=None if h_min is None else _real(h_min, "h_min", positive=True, allow_none=True),
               f_max=_real(f_max, "f_max", positive=True), jit=jit, warn=warn)
    for flag, val in (("jit", jit), ("warn", warn)):
        if not isinstance(val, (bool, np.bool_)):
            raise SpecError(f"simulate: `{flag}` must be True or False; got {val!r}")
    return out


def _check_features(integ, s: System, step_lag, substeps) -> None:
    """Refuse, naming the methods that would take it, what the integrator does not support."""
    refuse_exact_delays(integ, s)
    if step_lag:
        integ.require("step_lag", "simulate: step_lag")
    if substeps:
        integ.require("substeps", "simulate: substeps")
    if s.nz and not integ.supports("dae"):
        integ.require("dae", f"simulate: model {s.name!r} has algebraic variables ({', '.join(s.z_names)})")


def _checked_t_out(t_out, t0: float, t_end: float) -> Optional[np.ndarray]:
    """``t_out`` as an increasing array of finite times within [t0, t_end] (or None)."""
    if t_out is None:
        return None
    try:
        t_out = np.asarray(t_out, float).ravel()
    except (TypeError, ValueError):
        raise SpecError(f"simulate: `t_out` must be an array of times; got {t_out!r}") from None
    if t_out.size == 0 or not np.isfinite(t_out).all() or (t_out[1:] <= t_out[:-1]).any():
        raise SpecError("`t_out` must be a non-empty increasing array of finite times")
    if t_out[0] < t0 - 1e-12 or t_out[-1] > t_end + 1e-9 * max(1, abs(t_end)):
        raise SpecError(f"`t_out` must lie within [t0, t_end] = [{t0:g}, {t_end:g}]")
    return t_out


def _names(s: System):
    """The result's name lists by kind (each result gets its own copies)."""
    return s.cached("simulate.names", lambda: (("states", s.x_names), ("algebraics", s.z_names),
                                               ("outputs", s.y_names), ("inputs", s.u_names)))


def _model_units(model) -> Dict[str, Optional[str]]:
    """Unit of every declared name of ``model`` (None where not given); a copy of the one memoised on
    the model's System (rebuilt when the model changes)."""
    if isinstance(model, Model):
        try:
            s = model.system()
        except LpreError:   # (an unbalanced model's run raised already: its units from the model)
            return _units_of(model)
        return dict(s.cached("simulate.units", lambda: _units_of(model)))
    return {}


def _units_of(model) -> Dict[str, Optional[str]]:
    out = {}
    if isinstance(model, Model):
        for n in list(model._vars) + list(model.outputs):
            try:
                out[n] = model.info(n).get("unit")
            except (KeyError, AttributeError):
                out[n] = None
    return out


def _as_result(tr, model) -> SimulationResult:
    """The integrator's :class:`~lpre_sym.integrate.base.Transient` as the user's result, with the model's units."""
    fields = {k: getattr(tr, k) for k in ("t", "values", "names", "cost", "method", "h", "notes", "status", "model")}
    return SimulationResult(**fields, units=_model_units(model))
