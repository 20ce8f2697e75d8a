"""``lpre-sym stability``, ``lpre-sym margins`` and ``lpre-sym freqresp``: the linear analyses of the exact
delay system (the certified half-plane verdict, the loop margins and the frequency response), printed as a
table and written as JSON (and CSV for the response) from the API's results, digit for digit."""

from __future__ import annotations

import math

import numpy as np

from ..errors import UsageError
from .common import (_c, _checked_out, _delays_option, _finite_float, _json_text, _load_params, _num, _out_path,
                     _params, _print_json, _publish, _suffix)

#: The default band and number of frequencies of ``freqresp`` (those of ``lpre_sym.frequency_response``).
_F_MIN, _F_MAX, _POINTS = 0.1, 100.0, 400
#: Most frequencies of one ``freqresp`` run: more is refused before anything is computed.
_MAX_POINTS = 1_000_000
#: The default half-plane of ``stability``: Re λ ≥ 0 (asymptotic stability).
_MARGIN = 0.0
#: Rows of the printed response table (the others are in --json / --out).
_ROWS = 20


def _load_set(args):
    """The model with its ``--set NAME=VALUE`` build arguments and parameter values."""
    return _load_params(args.model, _params(args.set, flag="--set"))


def _edge(margin: float) -> str:
    return f"Re λ ≥ {-margin:g}" if margin else "Re λ ≥ 0"


def _count_words(n: int) -> str:
    return f"{n} root{'s' if n != 1 else ''}"


# -- stability ---------------------------------------------------------------------------------------------

def _certificate_json(cert) -> dict:
    """Every field of a :class:`lpre_sym.StabilityCertificate`, complex numbers as {"re", "im"}."""
    return {"model": cert.model, "stable": bool(cert.stable), "margin": cert.margin, "region_edge": _edge(cert.margin),
            "bound": cert.bound, "count": cert.count, "roots": [_c(z) for z in cert.roots], "kind": cert.kind,
            "complete": bool(cert.complete), "region": cert.region, "details": dict(cert.details),
            "text": str(cert)}


def cmd_stability(args):
    """``lpre-sym stability``: the certified verdict of :func:`lpre_sym.stability`, printed or as JSON.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..analysis.certificate import stability

    out = _checked_out(args.out, args.force)
    m = _load_set(args)
    cert = stability(m, margin=args.margin)
    data = _certificate_json(cert)
    if out is not None:
        text = _json_text(data)
        _publish(out, lambda f: f.write(text), force=args.force)
    if args.json:
        _print_json(data)
        return 0
    edge = _edge(cert.margin)
    n = cert.roots.size
    verdict = ("stable — no characteristic root" if cert.stable else
               f"UNSTABLE — {_count_words(n)}" + ("" if cert.complete else " found (more lie higher: a neutral chain)"))
    print(f"model {m.name}: {verdict} of the exact delay system with {edge} (certified, whole half-plane)")
    where = (f"{edge} and |λ| ≤ {cert.bound:.6g}" if math.isfinite(cert.bound) else
             f"{edge}, no bound on |λ| (the roots listed were found in a box, not counted in the half-plane)")
    print(f"  region:  {where} ({cert.kind} certificate)")
    print(f"  why:     {cert.region}")
    print(f"  count:   {_count_words(cert.count)} with {edge} (argument principle), {n} found")
    if n:
        print(f"  {'Re λ, 1/s':>14} {'Im λ, 1/s':>14} {'f, Hz':>11}")
        for z in cert.roots:
            print(f"  {z.real:>14.8g} {z.imag:>14.8g} {z.imag / (2 * math.pi):>11.5g}")
    if out is not None:
        print(f"wrote {out}")
    return 0


# -- margins -----------------------------------------------------------------------------------------------

def _margins_json(mg, delays) -> dict:
    """Every field of a :class:`lpre_sym.Margins` (and ``gain_margin_db``), as numbers and lists."""
    return {"model": mg.model, "input": mg.input, "output": mg.output, "delays": delays,
            "gain_margin": mg.gain_margin, "gain_margin_db": mg.gain_margin_db, "phase_margin": mg.phase_margin,
            "gain_crossover": mg.gain_crossover, "phase_crossover": mg.phase_crossover,
            "delay_margin": mg.delay_margin, "stability_margin": mg.stability_margin,
            "gain_crossovers": mg.gain_crossovers, "phase_margins": mg.phase_margins,
            "phase_crossovers": mg.phase_crossovers, "gain_margins": mg.gain_margins, "band": list(mg.band),
            "notes": list(mg.notes)}


def _at(f: float, what: str) -> str:
    return f"at {what} {f:.6g} Hz" if math.isfinite(f) else f"(no {what} in the band)"


def cmd_margins(args):
    """``lpre-sym margins``: the margins of :func:`lpre_sym.margins`, printed or as JSON.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..analysis.margins import margins

    out = _checked_out(args.out, args.force)
    if args.f_min is not None and args.f_max is not None and not args.f_min < args.f_max:
        raise UsageError(f"--f-min {args.f_min:g} must be below --f-max {args.f_max:g}")
    m = _load_set(args)
    mg = margins(m, args.input, args.output, f_min=args.f_min, f_max=args.f_max, delays=args.delays)
    data = _margins_json(mg, args.delays)
    if out is not None:
        text = _json_text(data)
        _publish(out, lambda f: f.write(text), force=args.force)
    if args.json:
        _print_json(data)
        return 0
    how = f"delays: {args.delays}" if args.delays and m.delays else ("exact delays" if m.delays else "no delays")
    print(f"model {mg.model}: loop {mg.input} -> {mg.output} closed by {mg.input} = -{mg.output} ({how}), "
          f"searched {mg.band[0]:.4g}…{mg.band[1]:.4g} Hz")
    print(f"  gain margin       {mg.gain_margin:.6g} ({mg.gain_margin_db:.4g} dB) "
          f"{_at(mg.phase_crossover, 'phase crossover')}")
    print(f"  phase margin      {mg.phase_margin:.6g}° {_at(mg.gain_crossover, 'gain crossover')}")
    print(f"  delay margin      {mg.delay_margin:.6g} s")
    print(f"  stability margin  {mg.stability_margin:.6g} (min |1 + L| over the band)")
    rows = [(f, "gain", f"PM = {p:.6g}°") for f, p in zip(mg.gain_crossovers, mg.phase_margins)]
    rows += [(f, "phase", f"GM = {g:.6g} ({20 * math.log10(g) if g > 0 else -math.inf:.4g} dB)")
             for f, g in zip(mg.phase_crossovers, mg.gain_margins)]
    if rows:
        print(f"  crossovers: {len(mg.gain_crossovers)} gain, {len(mg.phase_crossovers)} phase")
        print(f"  {'f, Hz':>14}  {'kind':<6} margin")
        for f, kind, text in sorted(rows)[:_ROWS]:
            print(f"  {f:>14.8g}  {kind:<6} {text}")
        if len(rows) > _ROWS:
            print(f"  ({len(rows) - _ROWS} more crossovers: use --json or --out FILE.json)")
    for note in mg.notes:
        print(f"  note: {note}")
    if out is not None:
        print(f"wrote {out}")
    return 0


# -- freqresp ----------------------------------------------------------------------------------------------

def _freqs(args) -> np.ndarray:
    """The frequencies (Hz) of ``freqresp``: --freqs LIST, or --points log-spaced over --f-min … --f-max."""
    if args.freqs is not None:
        given = [o for o, v in (("--f-min", args.f_min), ("--f-max", args.f_max), ("--points", args.points))
                 if v is not None]
        if given:
            raise UsageError(f"--freqs gives the frequencies itself; leave out {', '.join(given)}")
        items = args.freqs.split(",")
        if not all(t.strip() for t in items):
            raise UsageError(f"--freqs {args.freqs!r}: an empty entry; give F1,F2,... in Hz")
        f = np.array([_finite_float(t, "--freqs", nonneg=True) for t in items])
        if f.size > 1 and not np.all(np.diff(f) > 0):
            raise UsageError(f"--freqs {args.freqs!r}: give the frequencies in increasing order (the phase is "
                             "unwrapped along them)")
        return f
    lo = _F_MIN if args.f_min is None else args.f_min
    hi = _F_MAX if args.f_max is None else args.f_max
    n = _POINTS if args.points is None else args.points
    if not lo < hi:
        raise UsageError(f"--f-min {lo:g} must be below --f-max {hi:g}")
    if n < 2:
        raise UsageError(f"--points {n}: give at least 2 (the band's two ends)")
    if n > _MAX_POINTS:
        raise UsageError(f"--points {n}: at most {_MAX_POINTS} frequencies")
    return np.logspace(np.log10(lo), np.log10(hi), n)


def _unit(m, name):
    try:
        return m.info(name).get("unit")
    except (AttributeError, KeyError):
        return None


def _response_columns(W: np.ndarray) -> dict:
    """|W|, |W| in dB, the phase (deg, unwrapped along the frequencies), Re W and Im W.

    The phase is unwrapped over the finite values of W only (a NaN would spread over every later frequency);
    where W is not finite it is NaN."""
    mag = np.abs(W)
    with np.errstate(divide="ignore"):
        mag_db = 20.0 * np.log10(mag)
    ok = np.isfinite(W)
    phase = np.full(W.shape, np.nan)
    phase[ok] = np.degrees(np.unwrap(np.angle(W[ok])))
    return {"mag": mag, "mag_db": mag_db, "phase_deg": phase, "re": W.real, "im": W.imag}


def _response_csv(f, cols) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    names = list(cols)
    w.writerow(["f_hz"] + names)
    for i in range(f.size):
        w.writerow([repr(float(f[i]))] + [repr(float(cols[k][i])) for k in names])
    return buf.getvalue()


def cmd_freqresp(args):
    """``lpre-sym freqresp``: the response of :func:`lpre_sym.freqresp`, printed, as CSV or as JSON.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code (0: success).
    """
    from ..analysis.response import freqresp
    from ..plots.figure import _ratio_unit

    out = _checked_out(args.out, args.force, ("csv", "json"))
    if args.rows < 1:
        raise UsageError(f"--rows {args.rows}: give at least 1")
    f = _freqs(args)
    m = _load_set(args)
    # (at a pole on the imaginary axis W is complex infinity, with the API's warning printed in one line)
    W = np.asarray(freqresp(m, args.input, args.output, f, delays=args.delays), dtype=complex)
    cols = _response_columns(W)
    unit = _ratio_unit(_unit(m, args.output), _unit(m, args.input))
    data = {"model": m.name, "input": args.input, "output": args.output, "delays": args.delays, "unit": unit,
            "f_hz": f, "W": [_c(z) for z in W], **cols}
    if out is not None:
        text = _response_csv(f, cols) if _suffix(out) == "csv" else _json_text(data)
        _publish(out, lambda fh: fh.write(text), force=args.force)
    if args.json:
        _print_json(data)
        return 0
    how = f"delays: {args.delays}" if args.delays and m.delays else ("exact delays" if m.delays else "no delays")
    print(f"model {m.name}: W = {args.output}/{args.input}" + (f" [{unit}]" if unit else "") + f" ({how}), "
          f"{f.size} frequencies {f[0]:.6g}…{f[-1]:.6g} Hz")
    print(f"  {'f, Hz':>12} {'|W|':>12} {'|W|, dB':>9} {'phase, °':>10} {'Re W':>12} {'Im W':>12}")
    idx = np.arange(f.size)
    if f.size > args.rows:
        idx = np.unique(np.linspace(0, f.size - 1, args.rows).astype(int))
    for i in idx:
        print(f"  {f[i]:>12.6g} {cols['mag'][i]:>12.6g} {cols['mag_db'][i]:>9.4g} {cols['phase_deg'][i]:>10.5g} "
              f"{cols['re'][i]:>12.6g} {cols['im'][i]:>12.6g}")
    if len(idx) < f.size:
        print(f"  ({f.size - len(idx)} more rows: use --json or --out FILE.csv)")
    if out is not None:
        print(f"wrote {out}")
    return 0


# -- the sub-parsers ---------------------------------------------------------------------------------------

def _model_set_args(q):
    q.add_argument("model", help="model file (build(**params) -> Model) or bundled model name")
    q.add_argument("--set", "--param", dest="set", action="append", metavar="NAME=VALUE",
                   help="build argument or parameter value, number or string (repeatable)")


def _output_args(q, out_help: str):
    q.add_argument("--out", type=_out_path, metavar="FILE", help=out_help)
    q.add_argument("--force", action="store_true", help="replace an existing --out file")
    q.add_argument("--json", action="store_true", help="print the result as JSON")


def _add_stability(sub):
    st = sub.add_parser("stability", help="certified stability verdict of the exact delay system (whole half-plane)",
                        description="Whether any characteristic root of the exact (unapproximated) linearised "
                                    "delay system has Re λ ≥ -margin, certified: every such root is bounded, "
                                    "counted by the argument principle and found (lpre_sym.stability). The "
                                    "command succeeds whether the model is stable or not, and fails with a "
                                    "numerical failure when nothing can be certified.")
    _model_set_args(st)
    st.add_argument("--margin", type=_num("--margin"), default=_MARGIN, metavar="M",
                    help=f"the half-plane is Re λ ≥ -M, 1/s (default {_MARGIN:g}: asymptotic stability)")
    _output_args(st, "write the certificate as FILE.json")
    st.set_defaults(func=cmd_stability)


def _add_margins(sub):
    mg = sub.add_parser("margins", help="gain, phase and delay margins of the loop U -> Y, delays exact",
                        description="Gain and phase margins and crossover frequencies of the loop from input U to "
                                    "output Y, closed by unity negative feedback U = -Y, with the delays exact "
                                    "(lpre_sym.margins).")
    _model_set_args(mg)
    mg.add_argument("input", metavar="U", help="the loop's input")
    mg.add_argument("output", metavar="Y", help="the loop's output (an output, state or algebraic variable)")
    mg.add_argument("--f-min", type=_num("--f-min", positive=True), default=None, metavar="F",
                    help="Hz (default: from the model's characteristic rates)")
    mg.add_argument("--f-max", type=_num("--f-max", positive=True), default=None, metavar="F",
                    help="Hz (default: from the model's characteristic rates)")
    _delays_option(mg, "the margins of the approximated loop (default: exact delays)")
    _output_args(mg, "write the margins as FILE.json")
    mg.set_defaults(func=cmd_margins)


def _add_freqresp(sub):
    fr = sub.add_parser("freqresp", help="frequency response W(j2πf) from U to Y, delays exact",
                        description="The frequency response W(j2πf) from input U to output Y of the model "
                                    "linearised at its steady state, delays exact as e^(-j2πfτ) "
                                    "(lpre_sym.freqresp): |W|, |W| in dB, the phase unwrapped along the "
                                    "frequencies, Re W and Im W.")
    _model_set_args(fr)
    fr.add_argument("input", metavar="U", help="an input of the model")
    fr.add_argument("output", metavar="Y", help="an output, state or algebraic variable")
    fr.add_argument("--f-min", type=_num("--f-min", positive=True), default=None, metavar="F",
                    help=f"lowest frequency, Hz (default {_F_MIN:g})")
    fr.add_argument("--f-max", type=_num("--f-max", positive=True), default=None, metavar="F",
                    help=f"highest frequency, Hz (default {_F_MAX:g})")
    fr.add_argument("--points", type=int, default=None, metavar="N",
                    help=f"log-spaced frequencies from --f-min to --f-max (default {_POINTS})")
    fr.add_argument("--freqs", metavar="F1,F2,...", help="the frequencies themselves, Hz, increasing")
    _delays_option(fr, "the response of the approximated model (default: exact delays)")
    fr.add_argument("--rows", type=int, default=_ROWS, metavar="N", help=f"rows of the printed table (default {_ROWS})")
    _output_args(fr, "write the response: FILE.csv (a header line, then one row per frequency) or FILE.json")
    fr.set_defaults(func=cmd_freqresp)
