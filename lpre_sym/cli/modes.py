"""``lpre-sym modes``: the modes in 0 … f_max (approximated or exact) and the certified verdict."""

from __future__ import annotations

from ..errors import SpectrumError
from .common import _c, _finite_float, _load, _model_args, _num, _print_json


def cmd_modes(args):
    """``lpre-sym modes``: the modes in the band and the certified verdict.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..analysis.auto import approximate
    from ..analysis.linear import linearize
    from ..results.modes import check_window, modes
    m = _load(args)
    f_max = _finite_float(str(args.f_max), "--f-max", positive=True)
    window = None
    if args.exact:
        from ..analysis.spectrum import exact_spectrum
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
    from ..analysis.certificate import stability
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
        print(f"  checked against the exact roots in 0…{check_window(f_max)[0]:g} Hz, Re λ ≥ {re_chk:g} 1/s: "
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
    from ..results.modes import check_window
    rep = mo.meta.get("auto_report")
    if rep is not None:
        return rep.exact, check_window(rep.f_max, rep.re_min)[1], None
    from ..analysis.spectrum import exact_spectrum
    f_chk, re_chk = check_window(f_max)
    try:
        return exact_spectrum(m, f_max=f_chk, re_min=re_chk), re_chk, None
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
