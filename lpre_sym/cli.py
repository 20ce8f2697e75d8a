"""The ``lpre-sym`` command.

Subcommands: ``approximants``, ``modes``, ``simulate``, ``regions``,
``codegen``, ``sweep``. Those that work on a model take a model file (a
Python file defining ``build(**params) -> Model``) or a bundled model's
name; ``--param NAME=VALUE`` passes any build argument or parameter value
(numbers stay numbers, anything else is a string: ``--param regime=idle``).
Errors print one line on stderr naming the culprit (``--debug`` shows
the traceback); warnings print one line each, without a source location.

Exit codes
----------
0    success
1    internal error (a bug: please report it with --debug output)
2    bad command line (unknown option, missing argument, bad or non-finite number, empty --out)
3    bad model or input (model file, spec, parameter, value)
4    numerical failure (no steady state, transient blew up, unstable step, spectrum not certified)
5    C compiler error
6    file error: the output exists and was not written by this command (use --force), or cannot be written
7    an optional package is missing (the message says what to install)
130  interrupted (Ctrl-C)

JSON output (``--json``) is strict: NaN is written as null, ±infinity as the
strings "inf" and "-inf", complex numbers as {"re": ..., "im": ...}.

The default step of ``simulate`` with a fixed-step method (no ``--h``) is the
largest 1-2-5 number not above 1e-3 s and not above the step advice's
``h_accurate`` (paper 2's accuracy region, 10 %) for the eigenvalues of the
model linearised at the start point (the delays held at their start values);
a run that would need more than 10⁷ steps stops and asks for ``--h`` or
another method. A given ``--h`` that puts some ``hλ`` outside the method's
stability region (or hides an unstable eigenvalue inside it) stops with exit
code 4 unless ``--allow-unstable`` is given.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import warnings
from typing import Callable, Dict, List, Optional, Tuple, Union

import numpy as np

from .errors import (CompilerError, ConvergenceError, LpreError, MissingDependencyError, ModelError, OutputExistsError,
                     SimulationError, SpectrumError, StepChoiceError, StepSizeWarning, UsageError)
from .version import __version__

EXIT_CODES = """exit codes:
  0    success
  1    internal error (a bug: rerun with --debug and report it)
  2    bad command line (unknown option, missing argument, bad or non-finite number, empty --out)
  3    bad model or input (model file, approximant spec, parameter, value)
  4    numerical failure (no steady state, transient blew up, unstable step, spectrum not certified)
  5    C compiler error
  6    file error: the output exists and this command did not write it (use --force), or it cannot be written
  7    an optional package is missing (the message says what to install)
  130  interrupted (Ctrl-C)

JSON output is strict: NaN is null, ±infinity the strings "inf" / "-inf", complex numbers {"re": .., "im": ..}."""

_MAX_DEFAULT_STEPS = 10_000_000

_SIMULATE_STEP = """A transient of MODEL from its start values (or --from-steady), inputs held (--input) or stepped (--step).

The step of a fixed-step method: without --h, the largest 1-2-5 number not above 1e-3 s and not above
the step advice's h_accurate (paper 2's accuracy region, 10 %) for the eigenvalues of the model linearised
at the start point (delays held at their start values); a run that would need more than 1e7 steps stops
and asks for --h or another method. A given --h that puts some h·λ outside the method's stability region
(or hides an unstable eigenvalue inside it) stops with exit code 4 unless --allow-unstable is given."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{message} (see {self.prog} --help)")


def _finite_float(text: str, what: str, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise UsageError(f"{what}: {text!r} is not finite; give a finite number")
    if positive and v <= 0:
        raise UsageError(f"{what}: {v} must be positive")
    if nonneg and v < 0:
        raise UsageError(f"{what}: {v} must not be negative")
    return v


def _num(what: str, **kw):
    """An argparse ``type`` for a finite number (a bad one is a command-line error, exit 2)."""
    def conv(text):
        try:
            return _finite_float(text, what, **kw)
        except UsageError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    conv.__name__ = what
    return conv


def _out_path(text: str) -> str:
    if not str(text).strip():
        raise argparse.ArgumentTypeError("--out: empty path; give a file name (or directory for codegen)")
    return text


_INT = re.compile(r"^[+-]?[0-9]+$")


def _value(text: str, what: str):
    """A build argument from the command line: an int, a finite float, or else the string itself."""
    t = text.strip()
    if _INT.match(t):
        return int(t)
    try:
        v = float(t)
    except ValueError:
        if not t:
            raise UsageError(f"{what}: empty value; give NAME=VALUE") from None
        return t  # a string argument (regime=idle, variant=C)
    if not math.isfinite(v):
        raise UsageError(f"{what}: {text!r} is not finite; give a finite number")
    return v


def _params(items: Optional[List[str]], *, numbers_only: bool = False, flag: str = "--param") -> Dict[str, object]:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise UsageError(f"{flag} {it!r}: expected NAME=VALUE")
        name, val = it.split("=", 1)
        name = name.strip()
        if not name:
            raise UsageError(f"{flag} {it!r}: empty name")
        if name in out:
            raise UsageError(f"{flag} {it!r}: {name!r} is given twice")
        out[name] = (_finite_float(val, f"{flag} {name}") if numbers_only else _value(val, f"{flag} {name}"))
    return out


def _load_params(spec, params):
    from .model import load_model
    try:
        return load_model(spec, **params)
    except ModelError as exc:  # a string given for a numeric model parameter: name the option
        text = [k for k, v in params.items() if isinstance(v, str) and f"parameter {k!r}" in str(exc)]
        if text:
            raise ModelError(f"--param {text[0]}={params[text[0]]}: the model takes a number there "
                             f"({exc})") from None
        raise
    except LpreError:
        raise
    except (TypeError, ValueError) as exc:  # a string given for a numeric model parameter
        text = [f"{k}={v}" for k, v in params.items() if isinstance(v, str)]
        if text:
            raise ModelError(f"--param {text[0]}: the model takes a number there ({exc})") from None
        raise


def _load(args):
    return _load_params(args.model, _params(getattr(args, "param", None)))


def _c(z: complex) -> dict:
    return {"re": float(np.real(z)), "im": float(np.imag(z))}


def _strict(obj):
    """JSON-ready data without NaN/Infinity (null and "inf"/"-inf" instead)."""
    if isinstance(obj, dict):
        return {str(k): _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _strict(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": _strict(obj.real), "im": _strict(obj.imag)}
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "tolist"):
        return _strict(obj.tolist())
    return str(obj)


def _json_text(obj) -> str:
    return json.dumps(_strict(obj), indent=2, allow_nan=False) + "\n"


# With --json, stdout carries the JSON document only: main() points sys.stdout at stderr while the
# command (and the model file's code) runs, and keeps the real stdout here for _print_json.
_JSON_OUT: list = []


def _print_json(obj):
    (_JSON_OUT[-1] if _JSON_OUT else sys.stdout).write(_json_text(obj))


def _run(args) -> int:
    """Run the subcommand; with --json anything the model code prints goes to stderr."""
    if not getattr(args, "json", False):
        return int(args.func(args) or 0)
    import contextlib

    _JSON_OUT.append(sys.stdout)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            return int(args.func(args) or 0)
    finally:
        _JSON_OUT.pop()


def _publish(path: str, write, *, force: bool, binary: bool = False) -> str:
    """Write a file atomically; an existing file is replaced only with ``force``."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise IsADirectoryError(f"--out {path!r} is a directory; give a file name")
    if not force and os.path.lexists(path):
        raise OutputExistsError(f"{path!r} exists and this command did not write it; pass --force to replace it")
    from .core.io import atomic_write

    try:
        return atomic_write(path, write, binary=binary, overwrite=force)
    except FileExistsError:
        raise OutputExistsError(f"{path!r} exists and this command did not write it; pass --force to "
                              "replace it") from None


_FIGURES = ("png", "pdf", "svg")


def _suffix(path: str) -> str:
    return os.path.splitext(path)[1].lstrip(".").lower()


# -- approximants ---------------------------------------------------------------

def cmd_approximants(args):
    from .delays.approximants import error_table, select
    specs = args.spec or ["taylor0:1", "taylor0:2", "taylor0:3", "taylor0:4", "taylor:1", "taylor:2", "taylor:3",
                          "taylor:4", "pade:1", "pade:2", "pade:3", "pade:4", "product0:2", "product0:3",
                          "product0:4", "product:2", "product:3", "product:4", "chain:2*pade:1",
                          "chain:4*pade:1", "chain:8*pade:1", "chain:4*taylor0:1", "chain:8*taylor0:1",
                          "chain:4*taylor0:2", "chain:2*pade:2"]
    f_max = _finite_float(str(args.f_max), "--f-max", positive=True)
    taus = [_finite_float(t, "--tau", positive=True) for t in (args.tau or [])]
    if args.wt_max is not None:
        wt_list = [("(ωτ)max", _finite_float(str(args.wt_max), "--wt-max", positive=True))]
    elif taus:
        wt_list = [(f"τ={t:g} s", 2 * math.pi * f_max * t) for t in taus]
    else:
        wt_list = [("(ωτ)max", 2 * math.pi * f_max * t) for t in (0.0049, 0.011, 0.032, 0.0019, 0.0023)]
        wt_list = [(f"τ={t:g} s", w) for t, (_, w) in zip((0.0049, 0.011, 0.032, 0.0019, 0.0023), wt_list)]
    report = []
    for label, wt in wt_list:
        rows = error_table(specs, wt)
        report.append({"case": label, "wt_max": wt, "rows": rows})
    if taus:
        chosen = select(taus, f_max, phase_tol=args.phase_tol, amp_tol=args.amp_tol)
    else:
        chosen = None
    if args.json:
        _print_json({"f_max": f_max, "tables": report, "selected": chosen})
        return 0
    for rep in report:
        print(f"{rep['case']}   (ωτ)max = {rep['wt_max']:.4g}")
        print(f"  {'spec':<20} {'order':>5} {'stable':>6} {'max|ΔA|':>10} {'max|Δφ| deg':>12}")
        for r in rep["rows"]:
            print(f"  {r['spec']:<20} {r['order']:>5} {('yes' if r['stable'] else 'NO'):>6} "
                  f"{r['max_dA']:>10.4f} {r['max_dphi_deg']:>12.3f}")
        print()
    if chosen:
        print(f"cheapest approximant per delay for f_max = {f_max:g} Hz, |Δφ| <= {args.phase_tol:g}°, "
              f"|ΔA| <= {args.amp_tol:g}:")
        for t, s in zip(taus, chosen):
            print(f"  τ = {t:g} s  ->  {s}")
    return 0


# -- modes ------------------------------------------------------------------------

def cmd_modes(args):
    from .analysis.auto import approximate
    from .analysis.linear import linearize
    from .results.modes import modes
    m = _load(args)
    f_max = _finite_float(str(args.f_max), "--f-max", positive=True)
    window = None
    if args.exact:
        from .analysis.spectrum import exact_spectrum
        eigs, info = exact_spectrum(m, f_max=f_max, re_min=args.re_min, return_info=True)
        window = info["window"]
        label = "exact"
    else:
        spec = args.delays or ("auto" if m.delays else None)
        mo = approximate(m, spec, f_max=f_max, phase_tol=args.phase_tol) if spec else m
        eigs = linearize(mo).eigenvalues()
        label = (", ".join(f"{k}: {v}" for k, v in mo.meta.get("approximation", {}).items())
                 if spec else "no delays")
    exact, re_chk, why_unchecked = (None, None, None) if args.exact else _exact_for_check(m, mo, f_max)
    ms = modes(eigs, f_max, oscillatory=not args.real, exact=exact, re_min=re_chk)
    # the verdict is on the exact system and the whole half-plane Re λ >= 0, certified (not the band)
    from .analysis.certificate import stability
    try:
        cert, why = stability(m), None
    except SpectrumError as exc:
        cert, why = None, str(exc)
    if args.json:
        verdict = ({"certified": False, "reason": why} if cert is None else
                   {"certified": True, "stable": cert.stable, "kind": cert.kind, "margin": cert.margin,
                    "bound": cert.bound, "count": cert.count, "roots": [_c(z) for z in cert.roots],
                    "complete": cert.complete, "text": str(cert)})
        _print_json({"model": m.name, "treatment": label, "f_max": f_max, "window": window,
                     "modes": [_mode_json(mo_) for mo_ in ms],
                     "eigenvalues": [_c(e) for e in eigs], "stability": verdict})
        return 0 if cert is not None else 4
    print(f"model {m.name}: modes in 0…{f_max:g} Hz ({label})")
    if window is not None:
        print(f"  window searched: {window['re_min']:.6g} <= Re λ <= {window['re_max']:.6g} 1/s, "
              f"0 <= f <= {f_max:g} Hz (every root there, certified complete)")
    if exact is not None:
        print(f"  checked against the exact roots in 0…{1.1 * f_max:g} Hz, Re λ ≥ {re_chk:g} 1/s: "
              f"a mode matches an exact root within {ms.match_tol:.0%} (relative distance in λ); "
              "reproduced = |Δf| ≤ 1 %, |Δδ| ≤ max(0.05, 3 %)")
        print(ms)
    else:
        if why_unchecked:
            print(f"  not checked against the exact roots: {why_unchecked}")
        print(f"  {'f, Hz':>9} {'δ':>9} {'Re λ':>11} {'Im λ':>11}")
        for mo_ in ms:
            print(f"  {mo_.freq:>9.3f} {mo_.decrement:>9.4f} {mo_.eigenvalue.real:>11.4f} "
                  f"{mo_.eigenvalue.imag:>11.4f}")
    if cert is None:
        print(f"  stability of the exact system: not certified — {why}")
        return 4
    print("  exact system, whole half-plane: " + str(cert).replace("\n", "\n  "))
    return 0


def _exact_for_check(m, mo, f_max):
    """(exact roots, their window's left edge, why not) to check an approximated model's modes against."""
    if not m.delays:
        return None, None, None
    rep = mo.meta.get("auto_report")
    if rep is not None:
        return rep.exact, 1.1 * rep.re_min, None
    from .analysis.spectrum import exact_spectrum
    re_chk = -11.0 * f_max
    try:
        return exact_spectrum(m, f_max=1.1 * f_max, re_min=re_chk), re_chk, None
    except SpectrumError as exc:
        return None, None, str(exc)


def _mode_json(mo_):
    d = {"freq_hz": mo_.freq, "decrement": mo_.decrement, "eigenvalue": _c(mo_.eigenvalue)}
    if mo_.multiplicity > 1:
        d["multiplicity"] = mo_.multiplicity
    if mo_.match is not None or mo_.artefact is not None:
        d["match"] = None if mo_.match is None else _c(mo_.match)
        d["artefact"] = mo_.artefact
    return d


# -- simulate -------------------------------------------------------------------

_STEP = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*=\s*([^@]+?)\s*@\s*(.+?)\s*$")


def _steps(items, t_end):
    """``--step NAME=VALUE@T`` (repeatable) -> {name: [(T, VALUE), ...]} sorted by time."""
    out: Dict[str, list] = {}
    for it in items or []:
        mt = _STEP.match(it)
        if not mt:
            raise UsageError(f"--step {it!r}: expected NAME=VALUE@T (the input NAME jumps to VALUE at time T, s)")
        name = mt.group(1)
        v = _finite_float(mt.group(2), f"--step {name}: VALUE")
        t = _finite_float(mt.group(3), f"--step {name}: T", nonneg=True)
        if t > t_end:
            raise UsageError(f"--step {it!r}: T = {t:g} s is after --t-end {t_end:g}")
        out.setdefault(name, []).append((t, v))
    for name, lst in out.items():
        lst.sort()
        times = [t for t, _ in lst]
        if len(set(times)) != len(times):
            raise UsageError(f"--step: two steps of {name!r} at the same time")
    return out


def _step_input(v0, steps):
    """u(t) = v0 until the first step time, then each step's value (traceable with CasADi)."""
    import casadi as ca

    def u(t):
        out = v0
        for t_k, v_k in steps:
            out = ca.if_else(t >= t_k, v_k, out) if isinstance(t, (ca.SX, ca.MX)) else (
                np.where(np.asarray(t) >= t_k, v_k, out))
        return out
    return u


def _nice_floor(h: float) -> float:
    """The largest 1, 2 or 5 × 10^k not above h."""
    e = math.floor(math.log10(h))
    for m in (5.0, 2.0, 1.0):
        if m * 10.0 ** e <= h * (1 + 1e-12):
            return m * 10.0 ** e
    return 10.0 ** (e - 1) * 5.0


def _fmt_eig(lam) -> str:
    lam = complex(lam)
    return f"{lam.real:.4g}" if lam.imag == 0 else f"{lam.real:.4g}{lam.imag:+.4g}j"


def _choose_step(model, method, h_given, start, inputs0, t_end, allow_unstable):
    """(h, how) for a fixed-step method: the step advice at the start point (see the module docstring)."""
    from .integrate.regions import step_advice
    from .integrate.step_check import _jacobian_eigs
    from .run.simulate import _start

    s = model.system()
    try:
        x0, z0, u0 = _start(s, start)
        for n, v in inputs0.items():
            if n in s.u_names:
                u0[s.u_names.index(n)] = v
        eigs = _jacobian_eigs(s, x0, z0, u0, s.p0)
    except np.linalg.LinAlgError:
        eigs = None
    if eigs is None or eigs.size == 0:
        if h_given is None:
            return 1e-3, "default: no eigenvalues at the start point to advise on"
        return h_given, "given"
    adv = step_advice(eigs, method=method)
    if h_given is None:
        cap = adv.h_accurate if math.isfinite(adv.h_accurate) and adv.h_accurate > 0 else 1e-3
        h = _nice_floor(min(1e-3, cap))
        chk = adv.check(h)
        if chk.outside_stability or chk.hidden_unstable:
            h = _nice_floor(min(h, adv.h_stable)) if math.isfinite(adv.h_stable) and adv.h_stable > 0 else h
        n = t_end / h
        if n > _MAX_DEFAULT_STEPS:
            raise StepChoiceError(
                f"the step advice for {method} asks for h <= {adv.h_accurate:.3g} s (eigenvalue "
                f"{_fmt_eig(adv.limiting)}), {n:.3g} steps up to --t-end {t_end:g}; give --h explicitly, or use a "
                "higher-order method (--method rk4) or an integrator (--method idas)")
        return h, (f"from the step advice: h_accurate = {adv.h_accurate:.3g} s, h_stable = {adv.h_stable:.3g} s "
                   f"for {method}")
    chk = adv.check(h_given)
    problems = []
    if chk.outside_stability:
        problems.append(f"h·λ of {', '.join(_fmt_eig(v) for v in chk.outside_stability)} lies outside the "
                        f"stability region of {method} (largest stable step {adv.h_stable:.3g} s)")
    if chk.hidden_unstable:
        problems.append(f"the unstable eigenvalue(s) {', '.join(_fmt_eig(v) for v in chk.hidden_unstable)} "
                        f"fall inside the stability region of {method}: the run would look stable")
    if problems and not allow_unstable:
        hint = (f"give --h {_nice_floor(adv.h_stable):g} or less, " if chk.outside_stability
                and math.isfinite(adv.h_stable) and adv.h_stable > 0 else "give a smaller --h, ")
        raise StepChoiceError(f"--h {h_given:g} gives a numerically wrong transient: {'; '.join(problems)}; "
                              f"{hint}omit --h to take the step advice, or pass --allow-unstable to run anyway")
    return h_given, "given" + (" (unstable, --allow-unstable)" if problems else "")


def _csv_text(res, names) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["t"] + list(names))
    cols = [np.asarray(res[n], dtype=float) for n in names]
    for i, t in enumerate(res.t):
        w.writerow([repr(float(t))] + [repr(float(c[i])) for c in cols])
    return buf.getvalue()


def cmd_simulate(args):
    from .integrate.integrators import integrator
    from .run.simulate import simulate
    m = _load(args)
    t_end = args.t_end
    integ = integrator(args.method)
    mname = integ.name
    held = _params(args.input, numbers_only=True, flag="--input")
    steps = _steps(args.step, t_end)
    bad = [n for n in list(held) + list(steps) if n not in m.inputs]
    if bad:
        from .errors import suggest as _suggest
        raise ModelError(f"{bad[0]!r} is not an input of model {m.name!r} (inputs: {', '.join(m.inputs) or 'none'})"
                         + _suggest(bad[0], m.inputs))
    mo = m
    if args.delays and m.delays:
        from .analysis.auto import approximate
        mo = approximate(m, args.delays)
    v0 = {n: held.get(n, m.start[n]) for n in m.inputs}
    start = None
    if args.from_steady:
        from .analysis.steady import steady_state
        start = steady_state(mo, inputs=v0)
    inputs = dict(held)
    for n, lst in steps.items():
        inputs[n] = _step_input(v0[n], lst)
    if integ.fixed_step:
        h, how = _choose_step(mo, mname, args.h, start, v0, t_end, args.allow_unstable)
    else:
        h, how = (args.h if args.h is not None else 1e-3), "given" if args.h is not None else "default"
    out = args.out
    if out is not None and _suffix(out) not in ("csv", "json") + _FIGURES:
        raise UsageError(f"--out {out!r}: write .csv, .json or a figure (.png, .pdf, .svg)")
    with warnings.catch_warnings():
        if args.allow_unstable:
            warnings.simplefilter("ignore", category=StepSizeWarning)
        res = simulate(mo, t_end, method=mname, h=h, inputs=inputs or None, start=start)
    names = args.show or res._columns()
    bad = [n for n in names if n not in res.values]
    if bad:
        from .errors import suggest as _suggest
        raise ModelError(f"--show {bad[0]!r}: not a variable of model {m.name!r}" + _suggest(bad[0], res.values))
    if out is not None:
        sfx = _suffix(out)
        if sfx == "csv":
            text = _csv_text(res, names)
            _publish(out, lambda f: f.write(text), force=args.force)
        elif sfx == "json":
            text = _json_text({"model": m.name, "method": mname, "h": h, "t": res.t,
                               "values": {n: res[n] for n in names}, "units": {n: res.units.get(n) for n in names}})
            _publish(out, lambda f: f.write(text), force=args.force)
        else:
            from .plots import savefig_atomic
            fig = res.plot([n for n in names if n in res.values][:12])
            savefig_atomic(fig, out, overwrite=args.force, bbox_inches="tight")
    if args.json:
        _print_json({"model": m.name, "method": mname, "h": h, "h_choice": how, "t": res.t,
                     "values": {n: res[n] for n in names}, "units": {n: res.units.get(n) for n in names},
                     "cost": dict(res.cost), "notes": list(res.notes)})
        return 0
    n = len(res.t)
    idx = sorted(set(np.linspace(0, n - 1, min(n, args.rows)).astype(int)))
    cols = names[:8]
    print(f"model {m.name}: {mname}, h = {h:g} s ({how}), {res.cost.get('steps')} steps, "
          f"{res.cost.get('rhs_evals')} right-hand-side evaluations")
    units = res.units
    print("  " + f"{'t':>10}" + "".join(f"{c[-12:]:>14}" for c in cols))
    print("  " + f"{'[s]':>10}" + "".join(f"{('[' + units[c] + ']') if units.get(c) else '':>14}" for c in cols))
    for i in idx:
        print("  " + f"{res.t[i]:>10.5g}" + "".join(f"{res[c][i]:>14.6g}" for c in cols))
    if len(names) > len(cols):
        print(f"  ({len(names) - len(cols)} more columns: use --json, --out FILE.csv or --show NAME)")
    if out is not None:
        print(f"wrote {out}")
    return 0


# -- regions ---------------------------------------------------------------------

def cmd_regions(args):
    from .integrate.regions import step_advice, stiffness
    from .integrate.registry import method
    meth = method(args.method)
    eigs = None
    if args.model:
        from .analysis.linear import linearize
        from .analysis.auto import approximate
        m = _load(args)
        mo = approximate(m, args.delays or "auto") if m.delays else m
        eigs = linearize(mo).eigenvalues()
        adv = step_advice(eigs, method=meth.name, tol=args.tol, damping_tol=args.damping_tol)
        print(adv)
        print(f"stiffness ρ = {stiffness(eigs):.4g}")
    h = args.h
    if h is not None and eigs is None:
        raise UsageError("--h: the hλ overlay needs a MODEL (its eigenvalues)")
    if args.out:
        from .plots import plot_regions, savefig_atomic
        if eigs is not None and h is None:
            h = _nice_floor(adv.h_stable) if math.isfinite(adv.h_stable) and adv.h_stable > 0 else None
        fig = plot_regions(kind="both", eigenvalues=eigs if h is not None else None, h=h, highlight=meth.name,
                           tol=args.tol, damping_tol=args.damping_tol)
        savefig_atomic(fig, args.out, overwrite=args.force, bbox_inches="tight")
        print(f"wrote {args.out}")
    elif not args.model:
        from .integrate.regions import methods_table
        for r in methods_table():
            print(f"  {r['name']:<8} order {r['order']}  N_f = {r['stages']}  {r['description']}")
    return 0


# -- codegen ---------------------------------------------------------------------

def cmd_codegen(args):
    from .export.c.generate import codegen
    m = _load(args)
    h = _finite_float(str(args.h), "--h", positive=True)
    # documented default for a model with delays: exact delays as ring buffers
    files = codegen(m, args.out, method=args.method, h=h, delays=args.delays or ("exact" if m.delays else None),
                    delay_history=args.delay_history, tau_max=_tau_max(args))
    for k, v in files.items():
        print(f"{k:>8}: {v}")
    return 0


# -- sweep -----------------------------------------------------------------------

def cmd_sweep(args):
    from .results.sweep import _jsonable
    from .run.sweep import MAX_POINTS, sweep, sweep_cli_args
    max_points = MAX_POINTS if args.max_points is None else args.max_points
    grid = sweep_cli_args(args.param or [], max_points=max_points)   # a grid too large: refused before loading
    m = _load_params(args.model, _params(args.set, flag="--set"))
    out = args.out
    if out is not None:
        sfx = _suffix(out)
        if sfx not in ("npz", "csv", "json") + _FIGURES:
            raise UsageError(f"--out {out!r}: write .npz, .csv, .json or a figure (.png, .pdf, .svg)")
        if os.path.isdir(out):
            raise IsADirectoryError(f"--out {out!r} is a directory; give a file name")
        if os.path.lexists(out) and not args.force:
            raise OutputExistsError(f"{out!r} exists and this command did not write it; pass --force to replace it")
    sw = sweep(m, grid, delays=args.delays or ("auto" if m.delays else None), f_max=args.f_max,
               on_error=args.on_error, max_points=max_points)
    if out is not None:
        if _suffix(out) in _FIGURES:
            sw.plot(path=out, overwrite=args.force)
        else:
            sw.save(out, overwrite=args.force)
    if args.json:
        _print_json({k: _jsonable(v) for k, v in sw.as_dict().items()})
        return 0
    units = sw.units
    print(f"model {sw.model_name}: {sw.npoints} points over {', '.join(sw.names)}; {int(sw.stable.sum())} stable, "
          f"{int((sw.converged & ~sw.stable).sum())} unstable, {int((~sw.converged).sum())} failed "
          f"(band 0…{sw.f_max:g} Hz, {sw.approx or 'no delays'})")
    heads = [n + (f" [{units[n]}]" if units.get(n) else "") for n in sw.names]
    print("  " + "".join(f"{h[-14:]:>15}" for h in heads) + f"{'stable':>8}{'max Re λ':>12}{'δ least':>10}  status")
    idx = np.arange(sw.npoints)
    if sw.npoints > args.rows:
        idx = np.unique(np.linspace(0, sw.npoints - 1, args.rows).astype(int))
    for i in idx:
        print("  " + "".join(f"{v:>15.6g}" for v in sw.points[i]) + f"{('yes' if sw.stable[i] else 'no'):>8}"
              f"{sw.rightmost[i]:>12.5g}{sw.margin[i]:>10.4g}  {sw.reason(i)}")
    if len(idx) < sw.npoints:
        print(f"  ({sw.npoints - len(idx)} more rows: use --json or --out FILE.csv)")
    if out is not None:
        print(f"wrote {out}")
    return 0


# -- fmu -------------------------------------------------------------------------

def _tau_max(args):
    """--tau-max DELAY=SECONDS (repeatable) as codegen's / fmu's tau_max (None when not given)."""
    items = getattr(args, "tau_max", None)
    return _params(items, numbers_only=True, flag="--tau-max") if items else None


def cmd_fmu(args):
    from .export.fmu.build import fmu
    m = _load(args)
    h = _finite_float(str(args.h), "--h", positive=True)
    out = fmu(m, args.out, kind=args.kind, delays=args.delays, method=args.method, h=h, overwrite=args.force,
              delay_history=args.delay_history, tau_max=_tau_max(args))
    print(f"wrote {out}")
    return 0


def _delays_option(q, help_text: str):
    """``--delays SPEC``, the API's ``delays=`` (``--approx``, its earlier spelling, is the same option)."""
    q.add_argument("--delays", "--approx", dest="delays", metavar="SPEC", help=help_text)


def _model_args(q, param=True):
    q.add_argument("model", help="model file (build(**params) -> Model) or bundled model name")
    if param:
        q.add_argument("--param", action="append", metavar="NAME=VALUE",
                       help="build argument or parameter value, number or string (repeatable)")


def _method_help(feature: Optional[str], lead: str) -> str:
    """A --method help text listing the registry's methods (none are named by hand)."""
    from .integrate.integrators import integrator_names

    return f"{lead}: {', '.join(integrator_names(feature))}"


def _add_approximants(sub):
    a = sub.add_parser("approximants", help="error table of the delay approximants (paper 1's comparison)")
    a.add_argument("--wt-max", type=str, help="(ωτ)max for one table")
    a.add_argument("--tau", action="append", help="a delay in s (repeatable); with --f-max")
    a.add_argument("--f-max", default=50.0, type=_num("--f-max", positive=True), help="Hz (default 50)")
    a.add_argument("--spec", action="append", help="approximant spec (repeatable)")
    a.add_argument("--phase-tol", type=_num("--phase-tol", positive=True), default=10.0,
                   help="degrees, for the choice per delay")
    a.add_argument("--amp-tol", type=_num("--amp-tol", positive=True), default=0.05)
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_approximants)


def _add_modes(sub):
    mo = sub.add_parser("modes", help="modes (frequency, decrement) up to f_max")
    _model_args(mo)
    g = mo.add_mutually_exclusive_group()
    g.add_argument("--delays", "--approx", dest="delays", metavar="SPEC", help="approximant scheme (default: auto)")
    g.add_argument("--exact", action="store_true", help="the exact spectrum of the delay system")
    mo.add_argument("--f-max", default=50.0, type=_num("--f-max", positive=True), help="Hz (default 50)")
    mo.add_argument("--phase-tol", type=_num("--phase-tol", positive=True), default=10.0,
                    help="degrees, for --delays auto")
    mo.add_argument("--re-min", type=_num("--re-min"), default=None,
                    help="left edge of the exact-spectrum window, 1/s, negative (default -10*f_max)")
    mo.add_argument("--real", action="store_true", help="list real roots too")
    mo.add_argument("--json", action="store_true")
    mo.set_defaults(func=cmd_modes)


def _add_simulate(sub):
    si = sub.add_parser("simulate", help="a transient", formatter_class=argparse.RawDescriptionHelpFormatter,
                        description=_SIMULATE_STEP)
    _model_args(si)
    si.add_argument("--t-end", required=True, type=_num("--t-end", positive=True), help="s")
    si.add_argument("--h", type=_num("--h", positive=True),
                    help="step, s (default: from the step advice for fixed-step methods, see above)")
    si.add_argument("--method", default="euler", help=_method_help(None, "the integration method (default euler)"))
    _delays_option(si, "simulate the approximated model (default: exact delays)")
    si.add_argument("--input", action="append", metavar="NAME=VALUE", help="input held at VALUE (repeatable)")
    si.add_argument("--step", action="append", metavar="NAME=VALUE@T",
                    help="input NAME jumps to VALUE at time T, s (repeatable)")
    si.add_argument("--from-steady", action="store_true", help="start from the steady state at the initial inputs")
    si.add_argument("--allow-unstable", action="store_true", help="run even when --h is outside the stability region")
    si.add_argument("--show", action="append", metavar="NAME", help="columns to print / write")
    si.add_argument("--rows", type=int, default=11)
    si.add_argument("--out", type=_out_path, help="write the transient: FILE.csv, FILE.json or a figure FILE.png")
    si.add_argument("--force", action="store_true", help="replace an existing --out file")
    si.add_argument("--json", action="store_true")
    si.set_defaults(func=cmd_simulate)


def _add_regions(sub):
    r = sub.add_parser("regions", help="stability/accuracy regions and step advice")
    r.add_argument("model", nargs="?", help="model file or bundled name (optional)")
    r.add_argument("--param", action="append", metavar="NAME=VALUE")
    r.add_argument("--method", default="euler", help="the method to advise on (highlighted in the figure)")
    r.add_argument("--h", type=_num("--h", positive=True), help="step for the hλ overlay, s")
    _delays_option(r, "approximant scheme for a model with delays (default auto)")
    r.add_argument("--tol", type=_num("--tol", positive=True), default=0.10)
    r.add_argument("--damping-tol", type=_num("--damping-tol", positive=True), default=0.01)
    r.add_argument("--out", type=_out_path, help="figure file (png, pdf, svg)")
    r.add_argument("--force", action="store_true", help="replace an existing figure")
    r.set_defaults(func=cmd_regions)


def _delay_history_options(q, dense_help: str, tau_help: str):
    q.add_argument("--delay-history", choices=("register", "dense"), default="register", help=dense_help)
    q.add_argument("--tau-max", action="append", metavar="DELAY=SECONDS", help=tau_help)


def _add_codegen(sub):
    c = sub.add_parser("codegen", help="self-contained C code")
    _model_args(c)
    c.add_argument("--out", required=True, type=_out_path, help="directory")
    _delays_option(c, "approximant scheme (default: exact delays as ring buffers)")
    c.add_argument("--method", default="rk4", help=_method_help("codegen", "fixed-step method (default rk4)"))
    c.add_argument("--h", default=1e-3, type=_num("--h", positive=True))
    _delay_history_options(c, "exact delays: ring buffers of shift registers (register, default), or the method of "
                              "steps' Hermite history with steps split at breaking points (dense: the method's order "
                              "kept with tau off the step grid; h at most the shortest delay)",
                           "with --delay-history dense: this delay is set at run time from the parameters given to "
                           "NAME_init, up to SECONDS (repeatable)")
    c.set_defaults(func=cmd_codegen)


def _add_sweep(sub):
    sw = sub.add_parser("sweep", help="stability map over parameters")
    sw.add_argument("model")
    sw.add_argument("--param", action="append", metavar="NAME=START:STOP:N", help="grid axis (repeatable)")
    sw.add_argument("--set", action="append", metavar="NAME=VALUE", help="fixed build argument or parameter value")
    _delays_option(sw, "approximant scheme (default: auto for a model with delays)")
    sw.add_argument("--f-max", type=_num("--f-max", positive=True), default=50.0)
    sw.add_argument("--on-error", choices=("raise", "mask"), default="raise",
                    help="failed points: stop (raise) or keep them as failed rows (mask)")
    sw.add_argument("--rows", type=int, default=20, help="rows of the printed table")
    sw.add_argument("--max-points", type=int, default=None, help="most grid points (default 10^7)")
    sw.add_argument("--out", type=_out_path, help="npz, csv, json, or a figure (png, pdf, svg)")
    sw.add_argument("--force", action="store_true", help="replace an existing --out file")
    sw.add_argument("--json", action="store_true")
    sw.set_defaults(func=cmd_sweep)


def _add_fmu(sub):
    fm = sub.add_parser("fmu", help="an FMI 2.0 FMU (co-simulation or model exchange)")
    _model_args(fm)
    fm.add_argument("--out", required=True, help="the .fmu file")
    fm.add_argument("--kind", default="cs", help="cs (co-simulation, default) or me (model exchange)")
    _delays_option(fm, "approximant scheme or auto (default: exact delays; required for --kind me)")
    fm.add_argument("--method", default=None,
                    help=_method_help("codegen", "fixed-step method of a co-simulation FMU (default rk4; not used "
                                                 "by --kind me)"))
    fm.add_argument("--h", default="1e-3", help="fixed step, s")
    fm.add_argument("--force", action="store_true", help="replace an existing file lpre_sym did not write")
    _delay_history_options(fm, "exact delays of a co-simulation FMU: register (ring buffers, default) or dense (the "
                               "method of steps, as codegen --delay-history dense)",
                           "with --delay-history dense: the parameters setting this delay stay tunable before "
                           "initialization, up to SECONDS (repeatable)")
    fm.set_defaults(func=cmd_fmu)


def build_parser() -> argparse.ArgumentParser:
    """The ``lpre-sym`` argument parser: one sub-parser per command (errors are one line, exit 2).

    Examples
    --------
    >>> args = build_parser().parse_args(["modes", "lpre_engine", "--delays", "pade:4"])
    >>> args.command, args.delays
    ('modes', 'pade:4')
    """
    p = _Parser(prog="lpre-sym", description="Low-frequency dynamics of propulsion systems (lpre_sym).",
                epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--version", action="version", version="lpre_sym " + __version__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in (_add_approximants, _add_modes, _add_simulate, _add_regions, _add_codegen, _add_sweep, _add_fmu):
        add(sub)
    return p


# library hints in Python syntax, as the command line spells them
_HINTS: List[Tuple[re.Pattern, Union[str, Callable[[re.Match], str]]]] = [
    (re.compile(r"\boverwrite=True\b"), "--force"),
    (re.compile(r"\bexact=True\b"), "--exact"),
    (re.compile(r"\bon_error='(\w+)'"), r"--on-error \1"),
    (re.compile(r"\bmethod='([\w-]+)'"), r"--method \1"),
    (re.compile(r"\b(?:delays|approx)='([^']+)'"), r"--delays \1"),
    (re.compile(r"\b(?:delays|approx)=SPEC\b"), "--delays SPEC"),
    (re.compile(r"\bls\.approximate\(model, '([^']+)'\)"), r"--delays \1"),
    (re.compile(r"`(f_max|phase_tol|re_min|t_end|h)`"), lambda mt: "--" + mt.group(1).replace("_", "-")),
]


def cli_hint(message: str) -> str:
    """A library message with its Python-syntax hints rewritten as command-line options.

    Examples
    --------
    >>> cli_hint("'a.png' exists; pass overwrite=True to replace it")
    "'a.png' exists; pass --force to replace it"
    >>> cli_hint("CVODES integrates ODEs only; use method='idas'")
    'CVODES integrates ODEs only; use --method idas'
    """
    for rx, rep in _HINTS:
        message = rx.sub(rep, message)
    return message


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"lpre-sym: warning: {cli_hint(_one_line(message))}", file=sys.stderr)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    parser = build_parser()
    saved = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help / --version
            return int(exc.code or 0) if not isinstance(exc.code, str) else 2
        if not getattr(args, "command", None):
            parser.print_help()
            return 2
        try:
            return _run(args)
        except SystemExit as exc:  # model code that exits while it runs: an error, never a silent 0
            raise ModelError(f"the model's code called sys.exit({'' if exc.code is None else repr(exc.code)}) "
                             "while the command ran; a model must not exit") from None
    except BaseException as exc:  # noqa: BLE001 - the command line never shows a traceback
        if isinstance(exc, KeyboardInterrupt):
            print("lpre-sym: interrupted", file=sys.stderr)
            return 130
        if debug:
            import traceback
            traceback.print_exc()
        code = _exit_code(exc)
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, OSError) and not isinstance(exc, LpreError) and exc.strerror and exc.filename:
            msg = f"{exc.filename!r}: {exc.strerror}" if msg.startswith("[Errno") else msg
        if code == 1:
            msg = f"internal error ({type(exc).__name__}: {msg}); rerun with --debug and report it"
        print(f"lpre-sym: error: {cli_hint(msg)}", file=sys.stderr)
        return code
    finally:
        warnings.showwarning = saved


def _exit_code(exc) -> int:
    if isinstance(exc, UsageError):
        return 2
    if isinstance(exc, MissingDependencyError):
        return 7
    if isinstance(exc, CompilerError) and not isinstance(exc, OSError):
        return 5
    if isinstance(exc, OSError):
        return 6
    if isinstance(exc, (ConvergenceError, SimulationError, SpectrumError, StepChoiceError)):
        return 4
    if isinstance(exc, (LpreError, ValueError, KeyError)):
        return 3
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
