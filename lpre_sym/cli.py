"""The ``lpre-sym`` command.

Subcommands: ``approximants``, ``modes``, ``simulate``, ``regions``,
``codegen``, ``sweep``. Those that work on a model take a model file (a
Python file defining ``build(**params) -> Model``) or a bundled model's
name. Errors print one line on stderr naming the culprit (``--debug`` shows
the traceback).

Exit codes
----------
0  success
1  internal error (a bug: please report it with --debug output)
2  bad command line (unknown option, missing argument)
3  bad model or input (model file, spec, parameter, value)
4  numerical failure (no steady state, transient blew up, spectrum not certified)
5  C compiler or file-system error (nothing was overwritten)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Dict, List, Optional

import numpy as np

from .errors import CompilerError, ConvergenceError, LpreError, SimulationError, SpectrumError

EXIT_CODES = """exit codes:
  0  success
  1  internal error (a bug: rerun with --debug and report it)
  2  bad command line (unknown option, missing argument)
  3  bad model or input (model file, approximant spec, parameter, value)
  4  numerical failure (no steady state, transient blew up, spectrum not certified)
  5  C compiler or file-system error (nothing the user wrote is overwritten)"""


class UsageError(LpreError, ValueError):
    """A bad command line."""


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


def _params(items: Optional[List[str]]) -> Dict[str, float]:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise UsageError(f"--param {it!r}: expected NAME=VALUE")
        name, val = it.split("=", 1)
        name = name.strip()
        if not name:
            raise UsageError(f"--param {it!r}: empty parameter name")
        out[name] = _finite_float(val, f"--param {name}")
    return out


def _load(args):
    from .model import load_model
    return load_model(args.model, **_params(getattr(args, "param", None)))


def _c(z: complex) -> dict:
    return {"re": float(np.real(z)), "im": float(np.imag(z))}


def _print_json(obj):
    json.dump(obj, sys.stdout, indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
    sys.stdout.write("\n")


# -- approximants ---------------------------------------------------------------

def cmd_approximants(args):
    from .approximants import error_table, select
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
    from .linear import linearize, modes
    from .transform import approximate
    m = _load(args)
    f_max = _finite_float(str(args.f_max), "--f-max", positive=True)
    window = None
    if args.exact:
        from .spectrum import exact_spectrum
        eigs, info = exact_spectrum(m, f_max=f_max, re_min=args.re_min, return_info=True)
        window = info["window"]
        label = "exact"
    else:
        spec = args.approx or ("auto" if m.delays else None)
        mo = approximate(m, spec, f_max=f_max, phase_tol=args.phase_tol) if spec else m
        eigs = linearize(mo).eigenvalues()
        label = (", ".join(f"{k}: {v}" for k, v in mo.meta.get("approximation", {}).items())
                 if spec else "no delays")
    ms = modes(eigs, f_max, oscillatory=not args.real)
    # the verdict is on the exact system and the whole half-plane Re λ >= 0, certified (not the band)
    from .certificate import stability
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
                     "modes": [{"freq_hz": mo_.freq, "decrement": mo_.decrement, "eigenvalue": _c(mo_.eigenvalue)}
                               for mo_ in ms],
                     "eigenvalues": [_c(e) for e in eigs], "stability": verdict})
        return 0 if cert is not None else 4
    print(f"model {m.name}: modes in 0…{f_max:g} Hz ({label})")
    if window is not None:
        print(f"  window searched: {window['re_min']:.6g} <= Re λ <= {window['re_max']:.6g} 1/s, "
              f"0 <= f <= {f_max:g} Hz (every root there, certified complete)")
    print(f"  {'f, Hz':>9} {'δ':>9} {'Re λ':>11} {'Im λ':>11}")
    for mo_ in ms:
        print(f"  {mo_.freq:>9.3f} {mo_.decrement:>9.4f} {mo_.eigenvalue.real:>11.4f} {mo_.eigenvalue.imag:>11.4f}")
    if cert is None:
        print(f"  stability of the exact system: not certified — {why}")
        return 4
    print("  exact system, whole half-plane: " + str(cert).replace("\n", "\n  "))
    return 0


# -- simulate -------------------------------------------------------------------

def cmd_simulate(args):
    from .simulate import simulate
    m = _load(args)
    t_end = _finite_float(str(args.t_end), "--t-end", positive=True)
    h = _finite_float(str(args.h), "--h", positive=True)
    inputs = _params(args.input) if args.input else None
    res = simulate(m, t_end, method=args.method, h=h, inputs=inputs, delays=args.approx)
    names = args.show or list(res.values)  # res.names groups them by kind
    if args.json:
        _print_json({"model": m.name, "method": args.method, "h": h, "t": res.t,
                     "values": {n: res[n] for n in names}, "cost": dict(res.cost)})
        return 0
    n = len(res.t)
    idx = sorted(set(np.linspace(0, n - 1, min(n, args.rows)).astype(int)))
    cols = names[:8]
    print(f"model {m.name}: {args.method}, h = {h:g} s, {res.cost.get('steps')} steps, "
          f"{res.cost.get('rhs_evals')} right-hand-side evaluations")
    print("  " + f"{'t':>10}" + "".join(f"{c[-12:]:>14}" for c in cols))
    for i in idx:
        print("  " + f"{res.t[i]:>10.5g}" + "".join(f"{res[c][i]:>14.6g}" for c in cols))
    if len(names) > len(cols):
        print(f"  ({len(names) - len(cols)} more columns: use --json or --show NAME)")
    return 0


# -- regions ---------------------------------------------------------------------

def cmd_regions(args):
    from .methods import method, step_advice, stiffness
    meth = method(args.method)
    eigs = None
    if args.model:
        from .linear import linearize
        from .transform import approximate
        m = _load(args)
        mo = approximate(m, args.approx or "auto") if m.delays else m
        eigs = linearize(mo).eigenvalues()
        adv = step_advice(eigs, method=meth.name, tol=args.tol, damping_tol=args.damping_tol)
        print(adv)
        print(f"stiffness ρ = {stiffness(eigs):.4g}")
    h = _finite_float(str(args.h), "--h", positive=True) if args.h is not None else None
    if args.out:
        from .plots import plot_regions, savefig_atomic
        fig = plot_regions(kind="both", eigenvalues=eigs, h=h)
        savefig_atomic(fig, args.out, overwrite=args.force)
        print(f"wrote {args.out}")
    elif not args.model:
        from .methods import methods_table
        for r in methods_table():
            print(f"  {r['name']:<8} order {r['order']}  N_f = {r['stages']}  {r['description']}")
    return 0


# -- codegen ---------------------------------------------------------------------

def cmd_codegen(args):
    from .codegen import codegen
    m = _load(args)
    h = _finite_float(str(args.h), "--h", positive=True)
    # documented default for a model with delays: exact delays as ring buffers
    files = codegen(m, args.out, method=args.method, h=h, delays=args.approx or ("exact" if m.delays else None))
    for k, v in files.items():
        print(f"{k:>8}: {v}")
    return 0


# -- sweep -----------------------------------------------------------------------

def cmd_sweep(args):
    from .sweep import sweep, sweep_cli_args
    from .model import load_model
    m = load_model(args.model, **_params(args.set))
    grid = sweep_cli_args(args.param or [])
    sw = sweep(m, grid, approx=args.approx or ("auto" if m.delays else None), f_max=args.f_max)
    print(sw)
    if args.out:
        sw.save(args.out)
        print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="lpre-sym", description="Low-frequency dynamics of propulsion systems (lpre_sym).",
                epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.add_argument("--version", action="version", version="lpre_sym " + __import__("lpre_sym").__version__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    a = sub.add_parser("approximants", help="error table of the delay approximants (paper 1's comparison)")
    a.add_argument("--wt-max", type=str, help="(ωτ)max for one table")
    a.add_argument("--tau", action="append", help="a delay in s (repeatable); with --f-max")
    a.add_argument("--f-max", default="50", help="Hz (default 50)")
    a.add_argument("--spec", action="append", help="approximant spec (repeatable)")
    a.add_argument("--phase-tol", type=float, default=10.0, help="degrees, for the choice per delay")
    a.add_argument("--amp-tol", type=float, default=0.05)
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_approximants)

    def model_args(q, param=True):
        q.add_argument("model", help="model file (build(**params) -> Model) or bundled model name")
        if param:
            q.add_argument("--param", action="append", metavar="NAME=VALUE", help="parameter value (repeatable)")

    mo = sub.add_parser("modes", help="modes (frequency, decrement) up to f_max")
    model_args(mo)
    g = mo.add_mutually_exclusive_group()
    g.add_argument("--approx", help="approximant scheme (default: auto)")
    g.add_argument("--exact", action="store_true", help="the exact spectrum of the delay system")
    mo.add_argument("--f-max", default="50", help="Hz (default 50)")
    mo.add_argument("--phase-tol", type=float, default=10.0, help="degrees, for --approx auto")
    mo.add_argument("--re-min", type=float, default=None,
                    help="left edge of the exact-spectrum window, 1/s, negative (default -10*f_max)")
    mo.add_argument("--real", action="store_true", help="list real roots too")
    mo.add_argument("--json", action="store_true")
    mo.set_defaults(func=cmd_modes)

    si = sub.add_parser("simulate", help="a transient")
    model_args(si)
    si.add_argument("--t-end", required=True, help="s")
    si.add_argument("--h", default="1e-3", help="step, s (default 1e-3)")
    si.add_argument("--method", default="euler", help="euler, rk2, heun, rk4, merson, merson-adaptive, cvodes, idas")
    si.add_argument("--approx", help="simulate the approximated model (default: exact delays)")
    si.add_argument("--input", action="append", metavar="NAME=VALUE", help="input held at VALUE (repeatable)")
    si.add_argument("--show", action="append", metavar="NAME", help="columns to print")
    si.add_argument("--rows", type=int, default=11)
    si.add_argument("--json", action="store_true")
    si.set_defaults(func=cmd_simulate)

    r = sub.add_parser("regions", help="stability/accuracy regions and step advice")
    r.add_argument("model", nargs="?", help="model file or bundled name (optional)")
    r.add_argument("--param", action="append", metavar="NAME=VALUE")
    r.add_argument("--method", default="euler")
    r.add_argument("--h", help="step for the hλ overlay, s")
    r.add_argument("--approx", help="approximant scheme for a model with delays (default auto)")
    r.add_argument("--tol", type=float, default=0.10)
    r.add_argument("--damping-tol", type=float, default=0.01)
    r.add_argument("--out", help="figure file (png, pdf, svg)")
    r.add_argument("--force", action="store_true", help="replace an existing figure")
    r.set_defaults(func=cmd_regions)

    c = sub.add_parser("codegen", help="self-contained C code")
    model_args(c)
    c.add_argument("--out", required=True, help="directory")
    c.add_argument("--approx", help="approximant scheme (default: exact delays as ring buffers)")
    c.add_argument("--method", default="rk4")
    c.add_argument("--h", default="1e-3")
    c.set_defaults(func=cmd_codegen)

    sw = sub.add_parser("sweep", help="stability map over parameters")
    sw.add_argument("model")
    sw.add_argument("--param", action="append", metavar="NAME=START:STOP:N", help="grid axis (repeatable)")
    sw.add_argument("--set", action="append", metavar="NAME=VALUE", help="fixed parameter value")
    sw.add_argument("--approx")
    sw.add_argument("--f-max", type=float, default=50.0)
    sw.add_argument("--out", help="npz, csv or json")
    sw.set_defaults(func=cmd_sweep)
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except SystemExit as exc:  # --help / --version
        return int(exc.code or 0)
    except BaseException as exc:  # noqa: BLE001 - the command line never shows a traceback
        if isinstance(exc, KeyboardInterrupt):
            print("lpre-sym: interrupted", file=sys.stderr)
            return 130
        if debug:
            import traceback
            traceback.print_exc()
        code = _exit_code(exc)
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if code == 1:
            msg = f"internal error ({type(exc).__name__}: {msg}); rerun with --debug and report it"
        print(f"lpre-sym: error: {msg}", file=sys.stderr)
        return code


def _exit_code(exc) -> int:
    if isinstance(exc, UsageError):
        return 2
    if isinstance(exc, (CompilerError, OSError)):
        return 5
    if isinstance(exc, (ConvergenceError, SimulationError, SpectrumError)):
        return 4
    if isinstance(exc, (LpreError, ValueError, KeyError)):
        return 3
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
