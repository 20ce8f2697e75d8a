"""C code for embedding, and compiled (JIT) simulation.

:func:`codegen` writes a self-contained C99 module for one model — ``NAME.c``,
``NAME.h`` and ``example_main.c`` — that needs only the C standard library
and ``<math.h>``: CasADi's generated code of the model's fixed-step stepper
(:mod:`lpre_sym.integrate.explicit`), a pure SX graph holding the integration method,
the fixed-iteration Newton of the algebraic equations, the physical limits and
the exact-delay history, wrapped in a small C API.

Three emitters write the step. A linear multistep method (:mod:`lpre_sym.integrate.multistep`) is
C code of its own: per step either the starter's stages or the multistep
formula (an implicit one by Newton iterations with a dense LU), with the
past points, past derivatives and the starter's counters in the history.
For the Runge–Kutta methods: without exact delays, multirate groups or
step-lagging, the Runge–Kutta stages, the physical limits, the finiteness check
and the Newton iterations of a DAE are plain C loops around CasADi's generated
right-hand side (and Newton step, and outputs), with common subexpressions
merged (``cse``); otherwise CasADi's code of the stepper's whole step graph is
called directly. Either way a NaN or Inf of a state is reported (code
NONFINITE) before the limits are applied, which would clamp it to a bound.

Exact delays are ring buffers in C: the stepper's history is a shift register
(each step drops the oldest sample of each delay and appends a new one); the
generator recognises that structure in the graph and replaces the shifting by
a moving head index, so one step reads only the samples it uses and writes one
new sample per buffer. A history the generator does not recognise as a shift
register is kept as a double buffer instead (the header says which). With τ
off the step grid the registers' stencil reaches across the kinks at the
breaking points, which costs order (RK4: second order).

``delay_history="dense"`` emits the method of steps of :mod:`lpre_sym.integrate.history`
instead, what :func:`lpre_sym.simulate` runs by default: the delay step of
:func:`lpre_sym.integrate.dde_step.build_dde_step` (delayed values at the stage times as
inputs, so the graph does not grow with τ/h) around a ring of ``(t, e, de/dt)``
points in the instance, sized at generation from τ and h and read by the cubic
Hermite C of :mod:`lpre_sym.integrate.history`; each step writes one point and is split at
the breaking points it contains, so the method keeps its order (constant past,
inputs held over each step), the results those of ``simulate`` to rounding.
With ``tau_max={delay: bound}`` those delays are read from the parameters at
``NAME_init`` (checked against h and the bound; the ring sized for the bound)
and their breaking points computed there in C by the rule of
:func:`lpre_sym.integrate.history.breaking_points`, so one build runs at any such τ.

:func:`jit_stepper` generates, compiles with the system C compiler and loads
that module with :mod:`ctypes`, caching the shared library by a hash of the
stepper graph, names, defaults and compiler (and loading a cached library
only if it matches the size and sha256 recorded when it was built); it backs
``simulate(..., jit=True)``. :func:`codegen` writes its files as one set
(all or none replaced).
"""
from __future__ import annotations

import math
import os
from typing import Dict, List, Optional

import numpy as np

from ...analysis.auto import approximate
from ...core.kernels import consistent_z
from ...core.validate import check_int, check_real
from ...errors import ArgumentTypeError, DelayError, LpreError, ModelError, SpecError, StepSizeWarning, warn
from ...integrate.explicit import Stepper
from ...integrate.integrators import choose_delay_history, integrator
from ...integrate.regions import step_advice
from ...integrate.step_check import EXACT_CHECK_MAX, _jacobian_eigs, _step_check, check_mode
from ...model import Model, System, as_system
from ...model.dsl import _check_model_name
from .files import _check_identifier, _write
from .target import MAX_RING_DOUBLES, _dense_target, _ring_doubles, _target_from_stepper, _Target

__all__ = ["codegen"]

_FLOAT_NEWTON_TOL = 1e-5   # about 100 float ulps: the convergence test of single-precision builds

#: The most samples the shift registers of ``delay_history="register"`` may hold, all delays together
#: (about τ/h each): every sample is a symbol of the step graph built at generation and a value of the
#: instance, and the graph's memory and the generator's time grow with them (about 0.3 GB and a second
#: per million samples to build the stepper, ten times that to emit its C).
MAX_REGISTER_SAMPLES = 10**6


def _prepare(model, *, method, h, delays, newton_iters, name=None, real="double", delay_history=None,
             tau_max=None):
    """(target, stepper) from a Model, System or Stepper, approximating or keeping delays as asked
    (``delay_history="dense"``: the target of :func:`_dense_target` and no stepper)."""
    _check_options(model, real, delay_history, tau_max)
    if name is not None:
        _check_identifier(name, "name=")
    if isinstance(model, Stepper):   # its history is the shift registers it was built with
        _check_identifier(model.system.name if name is None else name, "the model's name")
        hl = dict(getattr(model, "hist_len", {}) or {})
        tau = np.ravel(np.asarray(getattr(model, "tau", model.system.tau0), float))
        _check_register_size(model.system.name, {dn: (tau[k], int(hl.get(dn, 0)))
                                                  for k, dn in enumerate(model.system.d_names)}, float(model.h))
        t = _target_from_stepper(model, name)
        t.real = real
        return t, model
    if not isinstance(model, (Model, System)):
        raise ArgumentTypeError(f"expected an lpre_sym Model, System or Stepper, got {type(model).__name__}")
    if name is None:
        _check_identifier(model.name, "the model's name")
    integ = integrator(method)
    integ.require("codegen", "codegen")
    model, mode, notes = _resolved_delays(model, delays)
    # single precision cannot resolve the default Newton tolerance (1e-8 < float epsilon 1.2e-7)
    tol = {} if real == "double" else {"newton_tol": _FLOAT_NEWTON_TOL}
    s = as_system(model, "codegen")
    if mode == "exact" and delay_history is None:
        delay_history, note = choose_delay_history(s, integ, float(h), "dense" if tau_max else None,
                                                   what="codegen")
        notes += [note] if note else []
    if real == "float" and s.nz:
        notes.append(f"single precision: Newton tolerance {_FLOAT_NEWTON_TOL:g} (relative increment)")
    if delay_history == "dense" and mode == "exact":
        t = _dense_target(model, integ.coefficients, float(h), newton_iters, tol, name, tau_max)
        t.real = real
        t.notes = tuple(notes)
        return t, None
    if tau_max:
        raise SpecError("tau_max (delays set at run time) needs the exact delays of the dense history "
                        "(delays='exact', delay_history='dense'); this model has no exact delay left")
    if mode == "exact":   # before the graph: it holds a symbol per sample
        tau = np.asarray(s.tau0, float).ravel()
        _check_register_size(s.name, {dn: (tau[k], float(tau[k]) / h + 1.0) for k, dn in enumerate(s.d_names)
                                      if math.isfinite(tau[k]) and tau[k] > 0}, float(h))
    st = integ.stepper(s, h, newton_iters=newton_iters, **tol)
    t = _target_from_stepper(st, name)
    t.real = real
    t.notes = tuple(notes) + t.notes
    return t, st


def _check_register_size(model_name: str, samples: Dict[str, tuple], h: float):
    """Refuse shift registers of more than :data:`MAX_REGISTER_SAMPLES` samples in all (``samples``: delay
    name -> (τ, samples)), naming the longest delay, with the dense history's size as the way out."""
    total = sum(n for _, n in samples.values())
    if total <= MAX_REGISTER_SAMPLES:
        return
    dn, (tau, n) = max(samples.items(), key=lambda kv: kv[1][1])
    ring = _ring_doubles(float(tau), h, len(samples))
    way = (f"use delay_history='dense' (its ring holds {ring:.3g} values and the step graph does not grow with "
           f"tau/h; it needs h <= the shortest delay)" if ring <= MAX_RING_DOUBLES else
           f"use a larger h, or approximate the delay: delays={{{dn!r}: 'pade:4'}} (the dense history's ring "
           f"would hold {ring:.3g} values, above its cap of {MAX_RING_DOUBLES:.3g} as well)")
    raise DelayError(f"model {model_name!r}: the shift registers of delay_history='register' would hold "
                     f"{total:.4g} samples, above the cap of {MAX_REGISTER_SAMPLES:.3g} "
                     f"(lpre_sym.export.c.generate.MAX_REGISTER_SAMPLES: each is a symbol of the step graph); "
                     f"the delay {dn!r} (tau = {float(tau):g} s at h = {h:g} s) alone needs {n:.4g}: {way}")


def _check_options(model, real, delay_history, tau_max):
    """The options of codegen that do not depend on the model, checked before any work."""
    if real not in ("double", "float"):
        raise SpecError(f"real must be 'double' or 'float' (single precision); got {real!r}")
    if delay_history not in (None, "register", "dense"):
        raise SpecError(f"delay_history must be None (dense where it can run), 'register' (shift registers) or "
                        f"'dense' (the method of steps' Hermite history); got {delay_history!r}")
    if tau_max is not None and delay_history == "register":
        raise SpecError("tau_max (delays set at run time) needs delay_history='dense' and delays='exact'; "
                        f"got delay_history={delay_history!r}")
    if tau_max and real == "float":
        raise SpecError("tau_max (delays set at run time) needs real='double': the breaking-point table computed "
                        "in C merges sums within 1e-12, beyond single precision")
    if isinstance(model, Stepper) and delay_history == "dense":   # (None: the Stepper's own registers)
        raise SpecError("delay_history='dense' builds its own delay step: pass the Model or System, not a Stepper "
                        "(whose history is a shift register)")


def _resolved_delays(model, delays):
    """(the model to generate, "exact" or None for its delays, notes): the delays approximated as asked."""
    d_names = [d.name for d in model.delays] if isinstance(model, Model) else list(model.d_names)
    notes: List[str] = []
    if isinstance(delays, dict) or (isinstance(delays, str) and delays.strip().lower() != "exact"):
        if not isinstance(model, Model):
            raise DelayError("approximating delays needs the Model, not its System")
        model = approximate(model, delays)
        spec = model.meta.get("approximation", {})
        notes.append("delays approximated: " + ", ".join(f"{k} = {v}" for k, v in spec.items()))
        return model, ("exact" if model.delays else None), notes   # a dict may keep some delays exact
    if isinstance(delays, str):
        return model, "exact", notes
    if delays is None:
        if d_names:
            raise DelayError(
                f"model {model.name!r} has delays {', '.join(map(repr, d_names))}: pass delays='exact' for "
                "ring buffers in C, or an approximant spec such as delays='pade:4'")
        return model, None, notes
    raise DelayError(f"delays must be None, 'exact', an approximant spec or a dict by delay name; got {delays!r}")


def codegen(model, directory, *, method: str = "rk4", h: float = 1e-3, delays=None, name: Optional[str] = None,
            newton_iters: int = 4, overwrite: bool = True, real: str = "double",
            delay_history: Optional[str] = None, tau_max=None, check="auto") -> Dict[str, str]:
    """Write self-contained C code of a model's fixed-step stepper.

    Writes ``NAME.c``, ``NAME.h`` and ``example_main.c`` into ``directory``
    (created if needed); NAME is the model's name. The code needs only the C
    standard library and ``<math.h>`` and compiles with
    ``gcc -std=c99 -Wall -Wextra -Werror -pedantic``; the header documents the
    API (``NAME_step``, ``NAME_simulate``, the instance API for exact delays),
    the sizes, names, default values, return codes and a compile command.

    Parameters
    ----------
    model : Model, System or Stepper
        The model, or a stepper already built (then method, h, delays are its own).
    directory : str or path
        Output directory.
    method : str, keyword-only
        A fixed-step method: ``"euler"``, ``"rk2"``, ``"heun"``, ``"rk4"``, ``"merson"``, ``"rk2-pc"``,
        or a multistep method of paper 2 (``"ab2"``, ``"ab3"``, ``"ab4"``, ``"implicit-euler"``,
        ``"trapezoid"``, ``"bdf2"``; delay-free or approximated models), whose instance keeps the
        past points and its RK4 starter's restarts (:mod:`lpre_sym.integrate.multistep`).
    h : float, keyword-only
        The step, s.
    delays : None, "exact", str or dict, keyword-only
        None: the model must be delay-free. ``"exact"``: delays as ring buffers
        in C, each sized from τ/h. A spec (``"pade:4"``) or a dict by delay
        name: approximate the delays first (their states become ordinary states).
    name : str, keyword-only
        C prefix and file name (default the model's name), at most
        :data:`lpre_sym.export.c.files.MAX_NAME_LENGTH` characters so that the
        file names fit the file system's (with the temporaries and the JIT
        cache's suffixes). Every identifier of the generated code is NAME plus
        a suffix, the longest :data:`lpre_sym.export.c.files.LONGEST_SUFFIX`:
        gcc, clang and MSVC tell such identifiers apart, but a compiler that
        keeps only the significant initial characters C99 guarantees for
        internal identifiers needs NAME shorter by that suffix.
    newton_iters : int, keyword-only
        Fixed Newton iterations of the algebraic solve (DAE models).
    overwrite : bool, keyword-only
        Replace files written earlier by codegen (those with the marker
        comment). A file without the marker is never overwritten.
    real : {"double", "float"}, keyword-only
        The C type of every value. ``"float"``: single precision for chips with
        a single-precision FPU (float literals, ``<tgmath.h>`` so that the
        float versions of the math functions are called, a looser Newton
        tolerance noted in the header); the times stay double (``NAME_time``:
        ``t0``, ``inst->t``, the step, the delays, the history's times and
        breaking points), so that a late ``t0`` or a long run keeps them to
        the step. The header then states paper 2's rounding limit ρ* of the
        method and the model's stiffness at its defaults. Run-time delays
        (``tau_max``) need ``"double"``.
    delay_history : {None, "dense", "register"}, keyword-only
        The history of exact delays (``delays="exact"``), by the rule
        :func:`lpre_sym.simulate` follows
        (:func:`lpre_sym.integrate.integrators.choose_delay_history`): None
        (default) the dense one wherever it can run (a Runge–Kutta method,
        ``h`` at most the shortest delay), else the shift registers, with a
        note in the header. ``"register"``: the stepper's shift registers as
        ring buffers (any h; with τ off the step grid the interpolated stencil
        costs order, second order for RK4). ``"dense"``: the method of steps of
        :mod:`lpre_sym.integrate.history`, as :func:`lpre_sym.simulate` runs
        it by default, step for step: a ring of ``(t, e, de/dt)``
        sized at generation from τ and h, read by cubic Hermite interpolation
        at every stage time, each step split at the breaking points it
        contains, so a Runge–Kutta method keeps its order (constant past,
        inputs held over each step); needs ``h`` at most the shortest delay,
        and ``NAME_set_history`` / ``NAME_get_history`` move no values (the
        history is in the instance). Either way the header says which; a
        model without exact delays (none, or all approximated) has no history
        and the option changes nothing.
    tau_max : dict, keyword-only
        ``{delay name: bound, s}`` (``delay_history="dense"`` only): these
        delays are set at run time from the parameter vector given to
        ``NAME_init``, so the parameters their τ depend on stay in ``p``
        instead of being frozen. The ring is sized for the bound, and
        ``NAME_init`` evaluates each τ, refuses one that is not finite,
        shorter than ``h`` or longer than its bound (code ``NAME_DELAY``,
        ``inst->bad_delay`` its index) and computes the breaking points from
        the τ (the rule of :func:`lpre_sym.integrate.history.breaking_points`). A delay
        without an entry keeps its value at generation.
    check : True, False or "auto", keyword-only
        The step check at the model's defaults, as :func:`lpre_sym.simulate`'s ``check``
        (see Warns below).

    Returns
    -------
    dict
        Paths ``{"c": ..., "h": ..., "example": ...}``.

    Raises
    ------
    CodegenOverwriteError
        An output file exists and was not written by codegen.
    CodegenWriteError
        The files could not be written (a full disk, no permission): the
        message names the directory and the file; no file was changed.
    DelayError
        ``delay_history="dense"`` with a step longer than the shortest delay, or
        a delay that is not positive (the message names it); before any work, a
        history too large for the generated code: shift registers of more than
        :data:`MAX_REGISTER_SAMPLES` samples in all, or a dense ring of more than
        :data:`lpre_sym.export.c.target.MAX_RING_DOUBLES` values (the message
        names the longest delay, its τ, h and the size, and what to change).
    ModelError
        A name that is not a C identifier, shadows a C header or is too long
        for a file name (pass ``name=``).

    Warns
    -----
    StepSizeWarning
        The same step check as :func:`lpre_sym.simulate`, at the model's default start:
        an eigenvalue whose ``hλ`` lies outside the method's stability region (also noted in the header).
        ``check`` chooses it as in :func:`lpre_sym.simulate`: ``"auto"`` exact up to
        :data:`lpre_sym.integrate.step_check.EXACT_CHECK_MAX` states, by spectral bounds above;
        ``False`` skips it (and ``real="float"``'s rounding check).

    Examples
    --------
    >>> import lpre_sym as ls, tempfile
    >>> m = ls.Model("decay"); x = m.state("x", 1.0); m.ode(x, -x)
    >>> files = codegen(m, tempfile.mkdtemp(), method="rk4", h=0.01)   # doctest: +SKIP
    >>> sorted(files)                                                  # doctest: +SKIP
    ['c', 'example', 'h']
    """
    _check_args("codegen", directory, "directory", h, newton_iters, name)
    check = check_mode(check, "codegen")
    t, st = _prepare(model, method=method, h=h, delays=delays, newton_iters=newton_iters, name=name, real=real,
                     delay_history=delay_history, tau_max=tau_max)
    _generation_step_check(t, st, check)
    return _write(t, directory, overwrite=overwrite)


def _check_args(who, path, path_name, h, newton_iters, name):
    """The argument checks of codegen and fmu, before any work."""

    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise ArgumentTypeError(f"{who}: `{path_name}` must be a path (str or pathlib.Path); got {path!r}")
    check_real(h, "h", who, positive=True)
    check_int(newton_iters, "newton_iters", who, minimum=0)
    if name is not None:
        try:
            _check_model_name(name)
        except ModelError as exc:
            raise ModelError(f"{who}: {exc}; pass another name='...'") from None


def _generation_step_check(t: _Target, st, check="auto"):
    """simulate's step check at the model's defaults: warns (StepSizeWarning) and notes it in the header."""

    if check is False:
        t.notes = t.notes + ("step check off (check=False)",)
        return
    s = st.system if st is not None else t.dense.system   # (no stepper: the dense history's target)
    x0, z0, u0, p = s.x0, s.z0, s.u0, s.p0
    notes: List[str] = []
    try:
        d0 = st.delays_at(st.initial_history(x0, z0, u0, p), 0.0) if st is not None else s.delay_values(x0, z0, u0, p)
        z0 = consistent_z(s, x0, z0, u0, p, d0)
    except LpreError as exc:
        t.notes = t.notes + (f"step check skipped: no consistent start at the defaults ({exc})",)
        return
    _step_check(s, t.method, t.h, x0, z0, u0, p, notes, (st.substeps or None) if st is not None else None,
                check=check)
    t.notes = t.notes + tuple(f"step check at the defaults: {n}" for n in notes)
    if t.real == "float" and check == "auto" and s.nx > EXACT_CHECK_MAX:
        t.notes = t.notes + (f"single precision: rounding check skipped ({s.nx} states > EXACT_CHECK_MAX; "
                             "check=True runs it)",)
    elif t.real == "float":
        try:
            eigs = _jacobian_eigs(s, x0, z0, u0, p)
        except np.linalg.LinAlgError:
            eigs = None
        if eigs is not None and eigs.size:
            r = step_advice(eigs, method=t.method).rounding(t.h, "single")
            t.notes = t.notes + (f"single precision: {r}",)
            if not r.ok:
                warn(f"model {s.name!r}, real='float': {r}", StepSizeWarning)
