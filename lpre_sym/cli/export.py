"""``lpre-sym codegen`` and ``lpre-sym fmu``: self-contained C code and FMI 2.0 FMUs."""

from __future__ import annotations

from .common import _delays_option, _finite_float, _load, _method_help, _model_args, _num, _out_path, _params


def cmd_codegen(args):
    """``lpre-sym codegen``: the C code of :func:`lpre_sym.codegen`.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..export.c.generate import codegen
    m = _load(args)
    h = _finite_float(str(args.h), "--h", positive=True)
    # documented default for a model with delays: exact delays as ring buffers
    files = codegen(m, args.out, method=args.method, h=h, delays=args.delays or ("exact" if m.delays else None),
                    delay_history=args.delay_history, tau_max=_tau_max(args))
    for k, v in files.items():
        print(f"{k:>8}: {v}")
    return 0


def _tau_max(args):
    """--tau-max DELAY=SECONDS (repeatable) as codegen's / fmu's tau_max (None when not given)."""
    items = getattr(args, "tau_max", None)
    return _params(items, numbers_only=True, flag="--tau-max") if items else None


def cmd_fmu(args):
    """``lpre-sym fmu``: the FMU of :func:`lpre_sym.fmu`.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..export.fmu.build import fmu
    m = _load(args)
    h = _finite_float(str(args.h), "--h", positive=True)
    out = fmu(m, args.out, kind=args.kind, delays=args.delays, method=args.method, h=h, overwrite=args.force,
              delay_history=args.delay_history, tau_max=_tau_max(args))
    print(f"wrote {out}")
    return 0


def _delay_history_options(q, dense_help: str, tau_help: str):
    q.add_argument("--delay-history", choices=("register", "dense"), default=None, help=dense_help)
    q.add_argument("--tau-max", action="append", metavar="DELAY=SECONDS", help=tau_help)


def _add_codegen(sub):
    c = sub.add_parser("codegen", help="self-contained C code")
    _model_args(c)
    c.add_argument("--out", required=True, type=_out_path, help="directory")
    _delays_option(c, "approximant scheme (default: exact delays as ring buffers)")
    c.add_argument("--method", default="rk4", help=_method_help("codegen", "fixed-step method (default rk4)"))
    c.add_argument("--h", default=1e-3, type=_num("--h", positive=True))
    _delay_history_options(c, "exact delays: the method of steps' Hermite history with steps split at breaking "
                              "points (dense: the method's order kept with tau off the step grid; h at most the "
                              "shortest delay), or ring buffers of shift registers (register); default: dense where "
                              "it can run, as simulate, else register with a note in the header",
                           "with --delay-history dense: this delay is set at run time from the parameters given to "
                           "NAME_init, up to SECONDS (repeatable)")
    c.set_defaults(func=cmd_codegen)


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
    _delay_history_options(fm, "exact delays of a co-simulation FMU: dense (the method of steps, as codegen) or "
                               "register (ring buffers); default: dense where it can run, as simulate",
                           "with --delay-history dense: the parameters setting this delay stay tunable before "
                           "initialization, up to SECONDS (repeatable)")
    fm.set_defaults(func=cmd_fmu)
