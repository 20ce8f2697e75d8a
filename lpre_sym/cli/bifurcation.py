"""``lpre-sym chart`` and ``lpre-sym continuation``: exact stability charts and equilibrium branches."""

from __future__ import annotations

from ..errors import UsageError
from .common import (_FIGURES, _checked_out, _finite_float, _json_text, _load_params, _num, _out_path, _params, _print_json,
                     _publish, _suffix)


def _interval(text: str, flag: str):
    """``NAME=A:B`` -> (name, a, b)."""
    if "=" not in text or ":" not in text.split("=", 1)[1]:
        raise UsageError(f"{flag} {text!r}: expected NAME=A:B")
    name, rng = text.split("=", 1)
    a, b = rng.split(":", 1)
    name = name.strip()
    if not name:
        raise UsageError(f"{flag} {text!r}: empty name")
    return name, _finite_float(a, f"{flag} {name} (start)"), _finite_float(b, f"{flag} {name} (stop)")


def cmd_continuation(args):
    """``lpre-sym continuation``: :func:`lpre_sym.continuation`, printed or as JSON (``Branch.to_dict``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..analysis.continuation import continuation

    name, a, b = _interval(args.param, "--param")
    out = _checked_out(args.out, args.force, ("json",))
    m = _load_params(args.model, _params(args.set, flag="--set"))
    br = continuation(m, name, a, b, f_max=args.f_max)
    data = br.to_dict()
    if out is not None:
        text = _json_text(data)
        _publish(out, lambda f: f.write(text), force=args.force)
    if args.json:
        _print_json(data)
        return 0
    print(f"model {m.name}: equilibrium branch in {name} from {a:g} to {b:g}, {len(br)} points")
    print(f"  stable at the start: {bool(br.stable[0])}, at the end: {bool(br.stable[-1])} ({br.region})")
    for e in br.events:
        print(f"  {e}")
    for n in br.notes:
        print(f"  note: {n}")
    if out is not None:
        print(f"wrote {out}")
    return 0


def cmd_chart(args):
    """``lpre-sym chart``: :func:`lpre_sym.stability_chart`, as a figure or JSON (``StabilityChart.to_dict``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..analysis.chart import stability_chart

    nx, x0, x1 = _interval(args.x, "--x")
    ny, y0, y1 = _interval(args.y, "--y")
    if nx == ny:
        raise UsageError(f"--x and --y name the same parameter {nx!r}; give two")
    out = _checked_out(args.out, args.force, ("json",) + _FIGURES)
    m = _load_params(args.model, _params(args.set, flag="--param"))
    ch = stability_chart(m, {nx: (x0, x1), ny: (y0, y1)}, f_max=args.f_max, scan=args.scan)
    data = ch.to_dict()
    if out is not None and _suffix(out) == "json":
        text = _json_text(data)
        _publish(out, lambda f: f.write(text), force=args.force)
    elif out is not None:
        ax = ch.plot(path=out, overwrite=args.force)
        import matplotlib.pyplot as plt
        plt.close(ax.figure)
    if args.json:
        _print_json(data)
        return 0
    print(f"model {m.name}: exact stability chart in ({nx}, {ny}): {len(ch.curves)} crossing curves, "
          f"{len(ch.regions)} regions")
    for c in ch.curves:
        print(f"  {c.kind} curve, {len(c.points)} points" + (", closed" if c.closed else ""))
    for r in ch.regions:
        print(f"  region at ({r.point[0]:.6g}, {r.point[1]:.6g}): {r.unstable} unstable roots"
              + (" (certified)" if r.certified else " (not validated)"))
    for n in ch.notes:
        print(f"  note: {n}")
    if out is not None:
        print(f"wrote {out}")
    return 0


def _add_continuation(sub):
    q = sub.add_parser("continuation", help="equilibrium branch in one parameter with Hopf/fold events, delays exact",
                       description="Pseudo-arclength continuation of the equilibrium in one parameter "
                                   "(lpre_sym.continuation): tracked rightmost exact roots, certified verdicts "
                                   "at the ends and at every change, Hopf, fold and zero-root events located "
                                   "by Newton on their defining systems.")
    q.add_argument("model", help="model file (build(**params) -> Model) or bundled model name")
    q.add_argument("--param", required=True, metavar="NAME=A:B", help="the parameter and its interval")
    q.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="build argument or parameter value (repeatable)")
    q.add_argument("--f-max", type=_num("--f-max", positive=True), default=50.0, metavar="F",
                   help="band of the seeding spectra, Hz (default 50)")
    q.add_argument("--out", type=_out_path, metavar="FILE", help="write the branch as FILE.json")
    q.add_argument("--force", action="store_true", help="replace an existing --out file")
    q.add_argument("--json", action="store_true", help="print the branch as JSON")
    q.set_defaults(func=cmd_continuation)


def _add_chart(sub):
    q = sub.add_parser("chart", help="exact stability chart in two parameters (crossing curves, certified regions)",
                       description="The exact stability chart (lpre_sym.stability_chart): Hopf and zero-root "
                                   "curves continued across the rectangle, each region labelled by a "
                                   "certified count of unstable roots.")
    q.add_argument("model", help="model file (build(**params) -> Model) or bundled model name")
    q.add_argument("--x", required=True, metavar="NAME=A:B", help="the x-axis parameter and its range")
    q.add_argument("--y", required=True, metavar="NAME=A:B", help="the y-axis parameter and its range")
    q.add_argument("--param", "--set", dest="set", action="append", metavar="NAME=VALUE",
                   help="build argument or parameter value (repeatable)")
    q.add_argument("--f-max", type=_num("--f-max", positive=True), default=50.0, metavar="F",
                   help="band of the scan's exact spectra, Hz (default 50)")
    q.add_argument("--scan", type=int, default=7, metavar="N", help="scan points per axis (default 7)")
    q.add_argument("--out", type=_out_path, metavar="FILE", help="write the chart as FILE.json or a figure "
                   "(.png, .pdf, .svg)")
    q.add_argument("--force", action="store_true", help="replace an existing --out file")
    q.add_argument("--json", action="store_true", help="print the chart as JSON")
    q.set_defaults(func=cmd_chart)
