"""The main study (``make demo``): LPRE low-frequency stability, exact and approximated.

Runs on the bundled ``lpre_engine`` model: the exact spectrum of the delay
system in 0 … f_max, the modes for the automatically chosen approximants
and for a few fixed ones, the δ–f diagram, W(jω) = δp_c/δP₁ against the
exact response, and a JSON report, all under ``--out`` (default ``out/``).

Files are written atomically; a file in the output directory that this
study did not write (it keeps a manifest, ``.lpre_sym-generated``) is
never replaced.

Usage: ``python -m lpre_sym.demo [--out DIR] [--f-max HZ] [--model NAME]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from .core.io import atomic_write
from .errors import OutputExistsError
from .results.modes import check_window, in_region, judged_region

SCHEMES = ("auto", "taylor0:1", "pade:1", "pade:2", "chain:4*pade:1", "pade:4")
MANIFEST = ".lpre_sym-generated"


class _Out:
    """Writes files into a directory without ever replacing a file it did not write."""

    def __init__(self, directory):
        self.dir = os.path.abspath(directory)
        os.makedirs(self.dir, exist_ok=True)
        self.manifest = os.path.join(self.dir, MANIFEST)
        self.owned = set()
        if os.path.exists(self.manifest):
            with open(self.manifest) as fh:
                self.owned = {ln.strip() for ln in fh if ln.strip()}

    def path(self, name):
        p = os.path.join(self.dir, name)
        if os.path.exists(p) and name not in self.owned:
            raise OutputExistsError(f"{p} exists and was not written by lpre_sym; move it away or choose "
                                  "another --out directory")
        return p

    def commit(self, name, writer):
        target = self.path(name)
        atomic_write(target, writer, to_path=True)
        self.owned.add(name)
        atomic_write(self.manifest, "\n".join(sorted(self.owned)) + "\n")
        return target


def _fmt_errors(exact_modes, tables, nstates, f_max, re_min):
    """The text of :func:`mode_errors` from the exact modes and each scheme's checked ModeTable."""
    from .results.modes import MATCH_TOL
    lines = [f"exact modes of the delay system, 0…{f_max:g} Hz, Re λ ≥ {re_min:g} 1/s:",
             "   " + "  ".join(f"{mo.freq:.3f} Hz δ {mo.decrement:.4g}" for mo in exact_modes),
             f"each approximant's mode matching each exact root: Δf in %, Δδ (— : none within "
             f"{100 * MATCH_TOL:g} %)",
             f"  {'scheme':<15} {'states':>6}" + "".join(f"{f'{mo.freq:.1f} Hz':>15}" for mo in exact_modes)]
    for spec, table in tables.items():
        by_root = {mo.match: mo for mo in table if mo.match is not None}
        row = f"  {spec:<15} {nstates[spec]:>6}"
        for em in exact_modes:
            mo = by_root.get(em.eigenvalue)
            row += f"{'—':>15}" if mo is None else f"{100 * mo.freq_error:>+8.2f} {mo.decrement_error:>+6.3f}"
        lines.append(row)
    lines.append("artefacts: oscillatory modes in the band with no exact root within "
                 f"{100 * MATCH_TOL:g} %")
    for spec, table in tables.items():
        arts = [mo for mo in table.artefacts if mo.freq <= f_max and mo.eigenvalue.real >= re_min]
        lines.append(f"  {spec:<15} " + (", ".join(f"{mo.freq:.2f} Hz δ {mo.decrement:.3g}" for mo in arts)
                                         or "none"))
    return "\n".join(lines)


def mode_errors(model="lpre_engine", f_max=50.0, schemes=SCHEMES):
    """The exact modes in 0…f_max and each approximant's errors on them, as text.

    Every mode of an approximated model is paired with an exact root by
    :func:`lpre_sym.modes` (``exact=``, relative distance in λ at most
    ``MATCH_TOL``); the table gives Δf (%) and Δδ of the pair per exact mode,
    and lists the approximated modes in the window that pair with none.

    Examples
    --------
    >>> print(mode_errors("lpre_engine", 50.0, ["pade:2"]))  # doctest: +ELLIPSIS
    exact modes of the delay system, 0…50 Hz, Re λ ≥ -500 1/s:
    ...
      pade:2              10   +0.01 -0.000   +0.03 -0.004              —   -0.02 +0.010              —
    artefacts: oscillatory modes in the band with no exact root within 10 %
      pade:2          9.03 Hz δ 10.4, 31.50 Hz δ 13.1
    """
    import lpre_sym as ls
    m = ls.load_model(model) if isinstance(model, str) else model
    op = ls.steady_state(m)
    re_min, exact_ext, _, exact_modes = _exact_band(m, op, f_max)
    tables, nstates = {}, {}
    for spec in schemes:
        ma = ls.approximate(m, spec, f_max=f_max)
        tables[spec] = ls.modes(ls.linearize(ma), f_max, oscillatory=True, exact=exact_ext, re_min=1.1 * re_min)
        nstates[spec] = len(ma.states) - len(m.states)
    return _fmt_errors(exact_modes, tables, nstates, f_max, re_min)


def _exact_band(m, op, f_max):
    """``(re_min, the exact roots of a slightly larger window, those in the window, its oscillatory modes)``:
    the larger window lets band-edge modes of an approximated model find their exact root."""
    import lpre_sym as ls
    f_max, re_min = judged_region(f_max)
    f_chk, re_chk = check_window(f_max, re_min)
    exact_ext = np.asarray(ls.exact_spectrum(m, f_max=f_chk, op=op, re_min=re_chk))
    exact = exact_ext[in_region(exact_ext, f_max, re_min) & (exact_ext.imag >= 0)]
    return re_min, exact_ext, exact, ls.modes(exact, f_max, oscillatory=True)


def _freqresp_errors(m, op, models, f_max):
    """``(input, output, freqs, W by scheme with "exact", largest error relative to max|W| by scheme)`` of the
    transfer P1 -> p_c (else the first input -> the first output) over 0…f_max."""
    import lpre_sym as ls
    inp = "P1" if "P1" in m.inputs else m.inputs[0]
    outp = "p_c" if "p_c" in m.outputs else m.outputs[0]
    freqs = np.linspace(0.0, f_max, 201)
    W = {"exact": ls.freqresp(m, inp, outp, freqs, op=op)}
    for spec, ma in models.items():
        W[spec] = ls.freqresp(ma, inp, outp, freqs)
    ref = float(np.max(np.abs(W["exact"])))
    return inp, outp, freqs, W, {spec: float(np.max(np.abs(W[spec] - W["exact"]))) / ref for spec in models}


def _cz(z):
    return {"re": float(z.real), "im": float(z.imag)}


def _report(m, f_max, exact, exact_modes, results, approx_modes, matched, err_table, cert, t0):
    """The study's report (written to ``report.json``)."""
    def mode(mo, **extra):
        return {"freq_hz": mo.freq, "decrement": mo.decrement, **extra}
    return {
        "generated_by": "lpre_sym demo",
        "model": m.name, "f_max_hz": f_max,
        "delays": [{"name": d.name, "tau_s": d.tau} for d in m.delays],
        "exact": {"modes": [mode(mo, eigenvalue=_cz(mo.eigenvalue)) for mo in exact_modes],
                  "roots_in_box": [_cz(z) for z in exact]},
        "schemes": {spec: {"approximation": r["approx"], "states": r["nstates"],
                           "modes": [mode(mo, artefact=mo.artefact) for mo in approx_modes[spec]],
                           "matched_to_exact": [None if mm is None else mode(mm) for mm in matched[spec]],
                           "freqresp_max_rel_error": err_table[spec]}
                    for spec, r in results.items()},
        "stability": {"stable": cert.stable, "text": str(cert), "bound": cert.bound, "count": cert.count,
                      "kind": cert.kind, "roots": [_cz(z) for z in cert.roots]},
        "figures": ["delta_f.png", "freqresp.png"],
        "seconds": time.perf_counter() - t0,
    }


def run(out="out", f_max=50.0, model="lpre_engine", schemes=SCHEMES, quiet=False):
    """Run the study; returns the report dict (also written to ``out/report.json``)."""
    import lpre_sym as ls
    from .plots import plot_delta_f, plot_freqresp

    say = (lambda *a: None) if quiet else print
    t0 = time.perf_counter()
    m = ls.load_model(model)
    say(f"model {m.name}: {len(m.states)} states, {len(m.algebraics)} algebraic, {len(m.delays)} delays "
        f"({', '.join(f'{d.name}={d.tau:g} s' for d in m.delays)})")
    op = ls.steady_state(m)
    re_min, exact_ext, exact, exact_modes = _exact_band(m, op, f_max)
    cert = ls.stability(m, op=op)      # the verdict: whole half-plane, certified

    results = {}
    for spec in schemes:
        ma = ls.approximate(m, spec, f_max=f_max)
        lin = ls.linearize(ma)
        results[spec] = dict(model=ma, eig=lin.eigenvalues(), approx=ma.meta["approximation"],
                             nstates=len(ma.states))

    def match(modes_a, modes_ref):
        """For each exact mode, the approximated mode whose ``.match`` it is (or None)."""
        by_root = {mo.match: mo for mo in modes_a if mo.match is not None}
        return [by_root.get(r.eigenvalue) for r in modes_ref]

    say(f"verdict (exact delay system, whole half-plane Re λ >= 0): {cert}")
    say(f"\nexact spectrum of the delay system, 0…{f_max:g} Hz: {len(exact_modes)} oscillatory modes")
    header = f"  {'mode':>4} {'exact f, Hz':>11} {'δ':>8}"
    for spec in schemes:
        header += f" | {spec[:14]:>14} f     δ"
    say(header)
    approx_modes = {spec: ls.modes(r["eig"], f_max, oscillatory=True, exact=exact_ext,
                                   re_min=check_window(f_max, re_min)[1])
                    for spec, r in results.items()}
    matched = {spec: match(approx_modes[spec], exact_modes) for spec in schemes}
    for i, em in enumerate(exact_modes):
        line = f"  {i + 1:>4} {em.freq:>11.3f} {em.decrement:>8.3f}"
        for spec in schemes:
            mm = matched[spec][i]
            line += f" | {mm.freq:>9.3f} {mm.decrement:>7.3f}" if mm else f" | {'—':>17}"
        say(line)
    say("\n" + _fmt_errors(exact_modes, approx_modes, {s: r["nstates"] - len(m.states) for s, r in results.items()},
                           f_max, re_min))
    say("\nstates added per scheme: " + ", ".join(f"{s}: {r['nstates'] - len(m.states)}" for s, r in results.items()))
    say("automatic choice per delay: " + ", ".join(f"{k}={v}" for k, v in results["auto"]["approx"].items())
        if "auto" in results else "")

    inp, outp, freqs, W, err_table = _freqresp_errors(m, op, {spec: results[spec]["model"] for spec in schemes},
                                                      f_max)
    say(f"\nW(jω) = δ{outp}/δ{inp}: largest error over 0…{f_max:g} Hz relative to max|W|")
    for spec, e in err_table.items():
        say(f"  {spec:<16} {100 * e:7.2f} %")

    o = _Out(out)
    fig = plot_delta_f({s: r["eig"] for s, r in results.items()}, f_max, exact=exact,
                       title=f"{m.name}: δ–f diagram, exact vs approximated delays")
    o.commit("delta_f.png", lambda p: fig.savefig(p, format="png", dpi=120, bbox_inches="tight"))
    fig2 = plot_freqresp(freqs, W, title=f"{m.name}: W(jω) = δ{outp}/δ{inp}")
    o.commit("freqresp.png", lambda p: fig2.savefig(p, format="png", dpi=120, bbox_inches="tight"))

    report = _report(m, f_max, exact, exact_modes, results, approx_modes, matched, err_table, cert, t0)

    def wj(p):
        with open(p, "w") as fh:
            json.dump(report, fh, indent=2)
    o.commit("report.json", wj)
    say(f"\nwrote {os.path.join(o.dir, 'delta_f.png')}, freqresp.png, report.json "
        f"in {report['seconds']:.1f} s")
    return report


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m lpre_sym.demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out")
    p.add_argument("--f-max", type=float, default=50.0)
    p.add_argument("--model", default="lpre_engine")
    args = p.parse_args(argv)
    try:
        run(args.out, args.f_max, args.model)
    except Exception as exc:  # noqa: BLE001
        from .cli import _exit_code
        print(f"demo: error: {exc}", file=sys.stderr)
        return _exit_code(exc)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
