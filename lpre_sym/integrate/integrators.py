"""Integration methods as objects: the one protocol that simulate, jit, codegen, fmu and the CLI call.

SciPy's ``integrate._ivp`` keeps a method as a class over its coefficients
and a registry by name; here every name of the method registry
(:data:`lpre_sym.integrate.registry.METHODS`) is an :class:`Integrator` of its
family, and so are ``NAME-adaptive`` for every tableau with an embedded error
estimate and the SUNDIALS integrators:

===================  =============================================================================
family               what runs
===================  =============================================================================
``runge-kutta``      a fixed-step explicit Runge–Kutta method: the step in the CasADi graph
                     (mapaccum or compiled), exact delays by the method of steps or shift registers
``multistep``        a fixed-step linear multistep method with its Runge–Kutta starter
``embedded-pair``    a Runge–Kutta pair with error control, exact delays by the method of steps
``sundials``         CasADi's CVODES (ODEs) or IDAS (DAEs)
===================  =============================================================================

An integrator says what it supports (:attr:`Integrator.features`); a
request for anything else is refused by :meth:`Integrator.require` with a
message that lists, from the registry, the methods that do support it. Adding
a tableau to the registry (:func:`lpre_sym.integrate.registry.register`) adds
its integrators everywhere: no caller dispatches on method names.
"""

from __future__ import annotations

from typing import Any, Dict, FrozenSet, Optional, Tuple

import numpy as np

from ..errors import DelayError, InputSamplingWarning, SpecError, warn
from .base import Run, Transient
from .dde_adaptive import run_adaptive
from .dde_fixed import simulate_fixed
from .explicit import Stepper, build_stepper
from .fixed import check_run_size, run_stepper
from .inputs import _stage_function, _u_function
from .linear_multistep import LinearMultistep
from .multistep import delays_refused, multistep_stepper
from .piecewise import run_jumps, snap_tolerance
from .registry import ADAPTIVE_SUFFIX, METHODS, pair_names
from .sundials import _integrator, _integrator_pieces
from .tableaux import ButcherTableau

__all__ = ["Integrator", "integrator", "integrator_names", "choose_delay_history", "FEATURES"]

#: What an integrator may support, as the phrase a message uses ("the methods that ...").
FEATURES: Dict[str, str] = {
    "fixed_step": "take a fixed step",
    "exact_delays": "keep exact delays",
    "dae": "take algebraic variables",
    "limits": "apply the physical limits",
    "step_lag": "take step_lag",
    "substeps": "take substeps (multirate)",
    "past": "take a given past of the delays",
    "jit": "run compiled (jit=True)",
    "codegen": "generate C code and co-simulation FMUs",
    "error_control": "control the local error (rtol, atol)",
    "stiff": "integrate stiff models",
}

#: The SUNDIALS integrators CasADi provides: name -> whether it takes algebraic variables.
SUNDIALS: Dict[str, bool] = {"cvodes": False, "idas": True}


class Integrator:
    """One integration method behind the protocol every path calls.

    Attributes
    ----------
    name : str
        The name ``simulate(method=...)`` takes.
    label : str
        For messages and plots.
    family : str
        ``"runge-kutta"``, ``"multistep"``, ``"embedded-pair"`` or ``"sundials"``.
    coefficients : ButcherTableau, LinearMultistep or None
        The method's data (None for SUNDIALS).
    features : frozenset of str
        What it supports (keys of :data:`FEATURES`).
    """

    family = ""
    features: FrozenSet[str] = frozenset()

    def __init__(self, name: str, coefficients=None, label: Optional[str] = None):
        self.name = name
        self.coefficients = coefficients
        self.label = label or getattr(coefficients, "label", None) or name

    @property
    def fixed_step(self) -> bool:
        """True for the fixed-step families (their step is ``h``)."""
        return "fixed_step" in self.features

    @property
    def order(self) -> Optional[int]:
        """The order of accuracy (None where the integrator chooses it, SUNDIALS)."""
        return getattr(self.coefficients, "order", None)

    def supports(self, feature: str) -> bool:
        """True iff the integrator supports ``feature``.

        Parameters
        ----------
        feature : str
            A key of :data:`FEATURES`, e.g. ``"jit"`` (any other string gives False).
        """
        return feature in self.features

    def require(self, feature: str, what: str, error=SpecError) -> None:
        """Refuse a request unless the integrator supports ``feature``.

        The message lists the methods that support it, read from the registry.

        Parameters
        ----------
        feature : str
            A key of :data:`FEATURES`; its phrase ends the message.
        what : str
            The request, as the message starts (e.g. ``"simulate: step_lag"``).
        error : type
            The exception class raised (default :class:`SpecError`).
        """
        if feature not in self.features:
            others = integrator_names(feature)
            raise error(f"{what}: method {self.name!r} does not {FEATURES[feature]}; the methods that do: "
                        f"{', '.join(others) or 'none'}")

    def stepper(self, system, h: float, *, step_lag=(), substeps=None, newton_iters: int = 4,
                newton_tol: float = 1e-8, input_mode: str = "hold") -> Stepper:
        """The fixed step as a pure CasADi Function (fixed-step families only).

        Parameters
        ----------
        system : Model or System
            The model to step.
        h : float
            The step, s.
        step_lag : sequence of str or dict, keyword-only
            Algebraic variables that take the previous step's value during the step (Runge–Kutta only;
            see :func:`lpre_sym.integrate.explicit.build_stepper`).
        substeps : dict, optional, keyword-only
            ``{prefix: k}`` multirate groups (Runge–Kutta only; see
            :func:`lpre_sym.integrate.explicit.build_stepper`).
        newton_iters : int, keyword-only
            Newton iterations per algebraic solve (and implicit formula), unrolled in the graph.
        newton_tol : float, keyword-only
            Tolerance on the last Newton increment behind ``status == 1``.
        input_mode : {"hold", "stages"}, keyword-only
            Layout of the step's ``u``: one column held over the step, or one column per input time
            of the step (:attr:`Stepper.u_times`).
        """
        raise SpecError(f"method {self.name!r} has no fixed step to build: it is not a fixed-step method; "
                        f"the fixed-step methods: {', '.join(integrator_names('fixed_step'))}")

    def run(self, run: Run) -> Transient:
        """Compute the transient ``run`` asks for.

        Parameters
        ----------
        run : Run
            The checked request (:class:`lpre_sym.integrate.base.Run`): model, span, step, start
            values, inputs and options.
        """
        raise NotImplementedError  # pragma: no cover - every family implements it

    def __repr__(self):
        return f"<Integrator {self.name!r} ({self.family})>"


def choose_delay_history(s, integ: "Integrator", h: float, requested: Optional[str] = None, *,
                         substeps=None, what: str = "simulate") -> Tuple[str, Optional[str]]:
    """The history of a fixed-step run's exact delays, and the note that says why when it is not the dense one.

    One rule for :func:`lpre_sym.simulate`, :func:`lpre_sym.codegen`, :func:`lpre_sym.fmu` and
    :func:`lpre_sym.jit_stepper`: ``requested`` None chooses ``"dense"`` (the method of steps of
    :mod:`lpre_sym.integrate.history`, which keeps the method's order) wherever it can run — a
    Runge–Kutta method, no substeps, ``h`` at most the shortest delay — and otherwise ``"register"``
    (shift registers) with a note; ``"dense"`` asked where it cannot run is an error naming the reason;
    ``"register"`` is taken as asked.

    Parameters
    ----------
    s : System
        The model to run (its exact delays).
    integ : Integrator
        The method.
    h : float
        The step, s.
    requested : {None, "dense", "register"}, optional
        The caller's ``delay_history``.
    substeps : dict, keyword-only
        Multirate substeps of the run (they need the shift registers).
    what : str, keyword-only
        The caller's name, for the error.

    Returns
    -------
    (str, str or None)

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0); m.ode(x, -m.delay(x, 0.01, name="d"))
    >>> choose_delay_history(m.system(), integrator("rk4"), 1e-3)
    ('dense', None)
    >>> choose_delay_history(m.system(), integrator("rk4"), 0.05)[0]
    'register'
    """
    if requested not in (None, "dense", "register"):
        raise SpecError(f"{what}: delay_history must be None (the dense history where it can run), 'dense' or "
                        f"'register'; got {requested!r}")
    if requested == "register" or not s.nd:
        return requested or "dense", None
    tau_min = float(np.min(s.tau0))
    why = None
    if integ.family != "runge-kutta":
        why = f"the method {integ.name!r} is not a fixed-step Runge–Kutta method"
    elif substeps:
        why = "substeps (multirate steps) read the shift registers"
    elif not h <= tau_min * (1 + 1e-12):
        why = f"h = {h:g} is longer than the shortest delay ({tau_min:g} s)"
    if why is None:
        return "dense", None
    if requested == "dense":
        raise DelayError(f"{what}: delay_history='dense' cannot run here: {why}; use h <= {tau_min:g} with a "
                         "Runge–Kutta method, or delay_history='register'")
    return "register", (f"{why}: shift-register history (its stencils lose order with τ off the step grid); "
                        "with h at most the shortest delay and a Runge–Kutta method the run is a delay "
                        "differential equation that keeps the method's order")


def _fixed_prelude(run: Run, exact_delays: bool) -> None:
    """What every fixed-step run does first: refuse a run too long for memory, note sampled inputs."""
    check_run_size(run.system, run.method, run.h, run.t0, run.t_end, run.t_out, exact_delays)
    sampled = [i.name for i in run.inputs if i.sampled is not None]
    if sampled:
        msg = (f"input(s) {', '.join(sampled)} could not be traced with a CasADi symbol: sampled at the "
               "stage times of each step")
        run.notes.append(msg)
        warn(msg, InputSamplingWarning)


def _input_function(run: Run):
    """u(t) as a CasADi Function for the adaptive methods and the integrators (sampled inputs interpolated)."""
    ufun, interp = _u_function(run.system, run.inputs, run.tsym, run.t0, run.t_end, run.h / 10)
    if interp:
        sampled = [i.name for i in run.inputs if i.sampled is not None]
        msg = (f"input(s) {', '.join(sampled)} could not be traced with a CasADi symbol: sampled every "
               f"{run.h / 10:g} s and linearly interpolated")
        run.notes.append(msg)
        warn(msg, InputSamplingWarning)
    return ufun


class RungeKutta(Integrator):
    """A fixed-step explicit Runge–Kutta method of a :class:`ButcherTableau`."""

    family = "runge-kutta"
    features = frozenset({"fixed_step", "exact_delays", "dae", "limits", "step_lag", "substeps", "past", "jit",
                          "codegen"})

    def stepper(self, system, h, *, step_lag=(), substeps=None, newton_iters=4, newton_tol=1e-8,
                input_mode="hold"):
        return build_stepper(system, self.coefficients, h, delays="exact", step_lag=step_lag, substeps=substeps,
                             newton_iters=newton_iters, newton_tol=newton_tol, input_mode=input_mode)

    def run(self, run: Run) -> Transient:
        history, note = choose_delay_history(run.system, self, run.h, run.delay_history, substeps=run.substeps)
        dense = bool(run.system.nd) and history == "dense"
        _fixed_prelude(run, dense)
        if dense:
            return simulate_fixed(run)
        if note:
            run.notes.append(note)
        return run_stepper(run, _memo_stepper(self, run))


class Multistep(Integrator):
    """A fixed-step linear multistep method of a :class:`LinearMultistep`, with its Runge–Kutta starter."""

    family = "multistep"
    features = frozenset({"fixed_step", "dae", "limits", "jit", "codegen"})

    def stepper(self, system, h, *, step_lag=(), substeps=None, newton_iters=4, newton_tol=1e-8,
                input_mode="hold"):
        if step_lag or substeps:
            raise SpecError(f"step_lag and substeps are Runge–Kutta features; the multistep method {self.name!r} "
                            "does not take them")
        return multistep_stepper(system, self.coefficients, h, newton_iters=newton_iters, newton_tol=newton_tol,
                                 input_mode=input_mode)

    def run(self, run: Run) -> Transient:
        s = run.system
        if run.step_lag or run.substeps:
            raise SpecError(f"step_lag and substeps are Runge–Kutta features; the multistep method {self.name!r} "
                            "does not take them")
        if s.nd:
            raise delays_refused(s, self.name)
        if run.past is not None:
            raise SpecError(f"`past` sets the history of delays; the multistep method {self.name!r} runs "
                            "delay-free models and starts with its starter")
        _fixed_prelude(run, False)
        return run_stepper(run, _memo_stepper(self, run))


def _memo_stepper(integ: Integrator, run: Run) -> Stepper:
    """The integrator's stepper for ``run``, memoised on the system by its options."""
    from ..core.memo import memo

    input_mode = "stages" if run.smooth_varying else "hold"   # (a step input is constant over each step)
    key = (integ.name, float(run.h), repr(run.step_lag), repr(sorted((run.substeps or {}).items())),
           int(run.newton_iters), float(run.newton_tol), input_mode)
    return memo(run.system, "stepper", key, lambda: integ.stepper(
        run.system, run.h, step_lag=run.step_lag, substeps=run.substeps, newton_iters=run.newton_iters,
        newton_tol=run.newton_tol, input_mode=input_mode), 8)


class EmbeddedPair(Integrator):
    """A Runge–Kutta pair with an embedded error estimate and step control (``NAME-adaptive``).

    ``"dopri5-adaptive"`` is the recommended one; the step control and where
    Merson's and Bogacki–Shampine's estimates fall short (measured by
    ``tests/test_dopri5.py``) are described by
    :func:`lpre_sym.integrate.dde_adaptive.run_adaptive`.
    """

    family = "embedded-pair"
    features = frozenset({"exact_delays", "dae", "limits", "past", "jit", "error_control"})

    def run(self, run: Run) -> Transient:
        ufun = _input_function(run)
        jumps = run_jumps(run.inputs, run.t0, run.t_end, snap_tolerance(run.t0, run.t_end))
        return run_adaptive(run.system, self.name, self.coefficients, run.h, ufun, run.x0, run.z0, run.u0, run.p, run.t0, run.t_end,
                            run.t_out, run.rtol, run.atol, run.past, run.newton_iters, run.newton_tol,
                            run.max_steps, run.h_min, run.notes, run.names, jit=run.jit, jumps=jumps,
                            ustage=_stage_function(ufun, run.inputs) if jumps.size else None,
                            stepped=[i for i, inp in enumerate(run.inputs) if inp.steps is not None])


class Sundials(Integrator):
    """CasADi's CVODES (ODEs) or IDAS (DAEs) on the output grid (``casadi.integrator``)."""

    family = "sundials"

    def __init__(self, name: str, dae: bool):
        super().__init__(name, None, name.upper())
        self.features = frozenset({"error_control", "stiff"} | ({"dae"} if dae else set()))

    def run(self, run: Run) -> Transient:
        from ..core.kernels import consistent_z

        ufun = _input_function(run)
        s = run.system
        z0 = consistent_z(s, run.x0, run.z0, run.u0, run.p)
        jumps = run_jumps(run.inputs, run.t0, run.t_end, snap_tolerance(run.t0, run.t_end))
        if jumps.size:   # one integrator per piece between the jumps of step inputs
            return _integrator_pieces(s, self.name, run.h, ufun, _stage_function(ufun, run.inputs), jumps, run.x0,
                                      z0, run.p, run.t0, run.t_end, run.t_out, run.rtol, run.atol, run.notes,
                                      run.names)
        return _integrator(s, self.name, run.h, ufun, run.x0, z0, run.p, run.t0, run.t_end, run.t_out, run.rtol,
                           run.atol, run.notes, run.names)


_FAMILY = {ButcherTableau: RungeKutta, LinearMultistep: Multistep}


def _wrap(name: str) -> Optional[Integrator]:
    if name in METHODS:
        coeffs = METHODS[name]
        return _FAMILY[type(coeffs)](name, coeffs)
    if name.endswith(ADAPTIVE_SUFFIX):
        base = METHODS.get(name[: -len(ADAPTIVE_SUFFIX)])
        if isinstance(base, ButcherTableau) and base.has_error_estimate:
            return EmbeddedPair(name, base, f"{base.label} with error control")
    if name in SUNDIALS:
        return Sundials(name, SUNDIALS[name])
    return None


def integrator_names(feature: Optional[str] = None) -> Tuple[str, ...]:
    """Every integrator's name, in registry order (the fixed-step methods, the pairs, SUNDIALS), or only
    those that support ``feature``.

    Examples
    --------
    >>> integrator_names("error_control")
    ('merson-adaptive', 'bs32-adaptive', 'dopri5-adaptive', 'cvodes', 'idas')
    """
    names = list(METHODS) + list(pair_names()) + list(SUNDIALS)
    if feature is None:
        return tuple(names)
    if feature not in FEATURES:
        raise SpecError(f"unknown integrator feature {feature!r}; features: {', '.join(FEATURES)}")
    return tuple(n for n in names if feature in integrator(n).features)


def integrator(name: Any) -> Integrator:
    """The :class:`Integrator` of a method name (case-insensitive), or of a tableau / multistep method.

    Parameters
    ----------
    name : str, ButcherTableau, LinearMultistep or Integrator
        A registered name (:func:`integrator_names`), the coefficients of a
        method, or an integrator (returned as it is).

    Raises
    ------
    SpecError
        Unknown name; the message repeats it and lists every name.

    Notes
    -----
    For error control ``"dopri5-adaptive"`` (Dormand–Prince 5(4), the pair of
    SciPy's RK45) is the recommended method: its global error follows
    ``rtol`` on nonlinear problems, exact delays included. Merson's estimate
    is O(h⁵) only for linear problems with constant coefficients, and its
    error drifts past the tolerance as it tightens; Bogacki–Shampine 3(2)
    needs many times the steps. Both measured by ``tests/test_dopri5.py``.

    Examples
    --------
    >>> integrator("RK4").family, integrator("merson-adaptive").supports("error_control")
    ('runge-kutta', True)
    >>> integrator("dopri5-adaptive").family, integrator("dopri5-adaptive").order
    ('embedded-pair', 5)
    """
    if isinstance(name, Integrator):
        return name
    if isinstance(name, (ButcherTableau, LinearMultistep)):
        return _FAMILY[type(name)](name.name, name)
    if isinstance(name, str):
        found = _wrap(name.strip().lower())
        if found is not None:
            return found
    raise SpecError(f"unknown integration method {name!r}; valid names: {', '.join(integrator_names())}")


def refuse_exact_delays(integ: Integrator, s) -> None:
    """The error for a model with exact delays given to an integrator that does not keep them."""
    if s.nd and not integ.supports("exact_delays"):
        keep = integrator_names("exact_delays")
        raise DelayError(f"model {s.name!r} has delays ({', '.join(s.d_names)}): method {integ.name!r} does not "
                         f"support exact delays; use a method that keeps them ({', '.join(keep)}), or pass "
                         "delays=SPEC (e.g. delays='pade:4') to simulate an approximated model")
