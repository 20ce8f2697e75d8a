"""``lpre-sym simulate`` and ``lpre-sym regions``: a transient (with its step chosen from the step advice),
and the stability / accuracy regions of the methods."""

from __future__ import annotations

import argparse
import math
import re
import warnings
from typing import Dict

import numpy as np

from ..errors import ModelError, StepChoiceError, StepSizeWarning, UsageError
from ..integrate.piecewise import steps as piecewise_steps
from .common import (_FIGURES, _delays_option, _finite_float, _json_text, _load, _method_help, _model_args, _num,
                     _out_path, _params, _print_json, _publish, _suffix)


_MAX_DEFAULT_STEPS = 10_000_000


_SIMULATE_STEP = """A transient of MODEL from its start values (or --from-steady), inputs held (--input) or stepped (--step).

The step of a fixed-step method: without --h, the largest 1-2-5 number not above 1e-3 s and not above
the step advice's h_accurate (paper 2's accuracy region, 10 %) for the eigenvalues of the model linearised
at the start point (delays held at their start values); a run that would need more than 1e7 steps stops
and asks for --h or another method. A given --h that puts some h·λ outside the method's stability region
(or hides an unstable eigenvalue inside it) stops with exit code 4 unless --allow-unstable is given."""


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
    """The input v0 until the first step time, then each step's value: :func:`lpre_sym.steps`, which every
    method integrates exactly (its steps split at the jump times)."""
    return piecewise_steps(v0, steps)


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
    from ..core.start import start_at_rest
    from ..integrate.regions import step_advice
    from ..integrate.step_check import _jacobian_eigs
    from ..run.simulate import _start

    s = model.system()
    try:
        x0, z0, u0, given = _start(s, start)
        for n, v in inputs0.items():
            if n in s.u_names:
                u0[s.u_names.index(n)] = v
        x0, z0 = start_at_rest(s, x0, z0, u0, s.p0, given)   # the start point simulate will take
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
    """``lpre-sym simulate``: a transient of :func:`lpre_sym.simulate`.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..integrate.integrators import integrator
    from ..run.simulate import simulate
    m = _load(args)
    t_end = args.t_end
    integ = integrator(args.method)
    mname = integ.name
    held = _params(args.input, numbers_only=True, flag="--input")
    steps = _steps(args.step, t_end)
    bad = [n for n in list(held) + list(steps) if n not in m.inputs]
    if bad:
        from ..errors import suggest as _suggest
        raise ModelError(f"{bad[0]!r} is not an input of model {m.name!r} (inputs: {', '.join(m.inputs) or 'none'})"
                         + _suggest(bad[0], m.inputs))
    mo = m
    if args.delays and m.delays:
        from ..analysis.auto import approximate
        mo = approximate(m, args.delays)
    v0 = {n: held.get(n, m.start[n]) for n in m.inputs}
    start = None
    if args.from_steady:
        from ..analysis.steady import steady_state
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
        from ..errors import suggest as _suggest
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
            from ..plots import savefig_atomic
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


def cmd_regions(args):
    """``lpre-sym regions``: the step advice, or the regions' figure or table.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..integrate.regions import step_advice, stiffness
    from ..integrate.registry import method
    meth = method(args.method)
    eigs = None
    if args.model:
        from ..analysis.linear import linearize
        from ..analysis.auto import approximate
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
        from ..plots import plot_regions, savefig_atomic
        if eigs is not None and h is None:
            h = _nice_floor(adv.h_stable) if math.isfinite(adv.h_stable) and adv.h_stable > 0 else None
        fig = plot_regions(kind="both", eigenvalues=eigs if h is not None else None, h=h, highlight=meth.name,
                           tol=args.tol, damping_tol=args.damping_tol)
        savefig_atomic(fig, args.out, overwrite=args.force, bbox_inches="tight")
        print(f"wrote {args.out}")
    elif not args.model:
        from ..integrate.regions import methods_table
        for r in methods_table():
            print(f"  {r['name']:<8} order {r['order']}  N_f = {r['stages']}  {r['description']}")
    return 0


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
