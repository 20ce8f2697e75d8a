"""``lpre-sym approximants``: paper 1's error table of the delay approximants, and the choice per delay."""

from __future__ import annotations

import math

from .common import _finite_float, _num, _print_json


def cmd_approximants(args):
    """``lpre-sym approximants``: the error tables of the approximants and the choice per delay.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..delays.approximants import error_table, select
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
