"""``lpre-sym sweep``: a stability map over a parameter grid."""

from __future__ import annotations

import os

import numpy as np

from ..errors import OutputExistsError, UsageError
from .common import _FIGURES, _delays_option, _load_params, _num, _out_path, _params, _print_json, _suffix


def cmd_sweep(args):
    """``lpre-sym sweep``: the map of :func:`lpre_sym.sweep` (``--exact``: exact delays, certified).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..results.sweep import _jsonable
    from ..run.sweep import MAX_POINTS, sweep, sweep_cli_args
    if args.exact and args.delays:
        raise UsageError("--exact and --delays exclude each other: --exact maps the exact delay system (each point "
                         "certified by lpre_sym.stability), --delays SPEC the approximated model; give one")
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
    delays = None if args.exact else (args.delays or ("auto" if m.delays else None))
    sw = sweep(m, grid, delays=delays, f_max=args.f_max, exact=args.exact, on_error=args.on_error,
               max_points=max_points)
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
          f"(band 0…{sw.f_max:g} Hz, {_treatment(sw, args.exact, bool(m.delays))})")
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


def _treatment(sw, exact: bool, has_delays: bool) -> str:
    """How the table's eigenvalues were computed, for its heading."""
    if exact:
        return ("exact delays" if has_delays else "no delays") + ", certified"
    return sw.approx or "no delays"


def _add_sweep(sub):
    sw = sub.add_parser("sweep", help="stability map over parameters")
    sw.add_argument("model")
    sw.add_argument("--param", action="append", metavar="NAME=START:STOP:N", help="grid axis (repeatable)")
    sw.add_argument("--set", action="append", metavar="NAME=VALUE", help="fixed build argument or parameter value")
    _delays_option(sw, "approximant scheme (default: auto for a model with delays)")
    sw.add_argument("--exact", action="store_true",
                    help="the exact delay system instead (no --delays): its roots in the band per point, and the "
                         "stable column the certified verdict of lpre_sym.stability on the whole half-plane "
                         "Re λ ≥ 0 (one point at a time, slower)")
    sw.add_argument("--f-max", type=_num("--f-max", positive=True), default=50.0)
    sw.add_argument("--on-error", choices=("raise", "mask"), default="raise",
                    help="failed points: stop (raise) or keep them as failed rows (mask)")
    sw.add_argument("--rows", type=int, default=20, help="rows of the printed table")
    sw.add_argument("--max-points", type=int, default=None, help="most grid points (default 10^7)")
    sw.add_argument("--out", type=_out_path, help="npz, csv, json, or a figure (png, pdf, svg)")
    sw.add_argument("--force", action="store_true", help="replace an existing --out file")
    sw.add_argument("--json", action="store_true")
    sw.set_defaults(func=cmd_sweep)
