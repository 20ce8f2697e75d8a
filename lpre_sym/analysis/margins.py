"""Gain and phase margins of a loop with its exact delays.

The loop transfer function L(s) from an input ``u`` to an output ``y`` is
evaluated with the delays kept exact (the e^{−sτ} terms of
:class:`lpre_sym.DelayedLinearization`), so no Padé approximation
enters the margins. The margins are those of the unity negative-feedback
loop u = −y (the usual convention, as in python-control's ``margin``):

* gain crossovers: |L(j2πf)| = 1; the phase margin there is
  PM = arg L + 180° (wrapped to [−180°, 180°));
* phase crossovers: L(j2πf) real and negative (arg L = −180° mod 360°); the
  gain margin there is GM = 1 / |L|.

The crossings are bracketed on a grid and refined: ``L`` is evaluated on a
dense logarithmic grid (denser where the delays turn the phase quickly, so
that the phase moves less than π/8 between neighbours), sign changes of
log|L| and of Im L bracket the crossings, and :func:`scipy.optimize.brentq`
refines each one. A lightly damped mode makes |L| and arg L change over a
width |Re λ| around Im λ, which can be far narrower than the grid (a mode
with ζ = 10⁻³ peaks within 0.2 % of its frequency): the characteristic roots
near the axis are therefore located first (:func:`lpre_sym.exact_spectrum`,
delays exact) and the grid is refined around each one whose width the grid
does not resolve, from |Re λ|/8 close to it growing geometrically (5 % per
point) out to the grid's own spacing. ``notes`` say how many were refined,
or that the roots could not be located (then a resonance narrower than the
grid may hide crossings). As in python-control, the reported margins are the
smallest: the gain margin closest to 1 (smallest |log GM|) and the phase
margin smallest in magnitude; all crossings stay available.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from ..core.validate import check_int, check_range
from ..errors import LpreError, ModelError, SpecError, suggest as _suggest
from ..model import Model
from .auto import approximate
from .linear import delayed_linearization
from .spectrum import exact_spectrum

__all__ = ["margins", "Margins"]

_MAX_POINTS = 400_000
#: Densest logarithmic grid: 10⁴ points per decade are frequencies 0.023 % apart.
MAX_POINTS_PER_DECADE = 10_000
#: The band's frequencies lie in [F_LOW, F_HIGH] Hz (2π f stays finite and far from underflow).
F_LOW, F_HIGH = 1e-12, 1e12
#: xtol above 1 % would refine nothing: the grid's brackets are already about that narrow.
XTOL_MAX = 1e-2


@dataclass
class Margins:
    """Stability margins of a loop; see :func:`margins`.

    Attributes
    ----------
    gain_margin : float
        GM = 1/|L| at :attr:`phase_crossover` (a ratio; ``inf`` without phase crossover).
    gain_margin_db : float
        20 log10 GM.
    phase_margin : float
        PM in degrees at :attr:`gain_crossover` (``inf`` without gain crossover).
    gain_crossover : float
        Frequency (Hz) where |L| = 1 and PM is measured (NaN if none).
    phase_crossover : float
        Frequency (Hz) where arg L = −180° and GM is measured (NaN if none).
    delay_margin : float
        Extra loop delay (s) that the loop tolerates: min over the gain
        crossovers with PM > 0 of PM/ω (``inf`` without them).
    stability_margin : float
        min |1 + L| over the band (the distance of the Nyquist curve from −1).
    gain_crossovers, phase_margins : numpy.ndarray
        Every gain crossover (Hz, ascending) and its phase margin (deg).
    phase_crossovers, gain_margins : numpy.ndarray
        Every phase crossover (Hz, ascending) and its gain margin.
    band : (float, float)
        The searched frequencies (Hz).
    input, output : str
    """

    gain_margin: float
    phase_margin: float
    gain_crossover: float
    phase_crossover: float
    delay_margin: float
    stability_margin: float
    gain_crossovers: np.ndarray
    phase_margins: np.ndarray
    phase_crossovers: np.ndarray
    gain_margins: np.ndarray
    band: tuple
    input: str = ""
    output: str = ""
    model: str = ""
    notes: list = field(default_factory=list)

    @property
    def gain_margin_db(self) -> float:
        return 20.0 * math.log10(self.gain_margin) if self.gain_margin > 0 else -math.inf

    def __repr__(self):
        return (f"<Margins {self.model!r} {self.input} -> {self.output}: GM = {self.gain_margin:.4g} "
                f"({self.gain_margin_db:.3g} dB) at {self.phase_crossover:.4g} Hz, PM = {self.phase_margin:.4g}° "
                f"at {self.gain_crossover:.4g} Hz, delay margin {self.delay_margin:.4g} s>")

    def _repr_html_(self) -> str:
        return (f"<b>Margins</b> {self.model} {self.input} → {self.output}<table>"
                f"<tr><td>gain margin</td><td>{self.gain_margin:.6g} ({self.gain_margin_db:.4g} dB)</td>"
                f"<td>at {self.phase_crossover:.6g} Hz</td></tr>"
                f"<tr><td>phase margin</td><td>{self.phase_margin:.6g}°</td>"
                f"<td>at {self.gain_crossover:.6g} Hz</td></tr>"
                f"<tr><td>delay margin</td><td>{self.delay_margin:.6g} s</td><td></td></tr>"
                f"<tr><td>stability margin</td><td>{self.stability_margin:.6g}</td><td></td></tr></table>")


def _grid(w_lo, w_hi, per_decade, tau_max):
    """Angular frequencies: log spaced, and no coarser than π/8 of phase per step for the longest delay."""
    n = max(int(np.ceil(np.log10(w_hi / w_lo) * per_decade)) + 1, 16)
    if n > _MAX_POINTS:
        raise SpecError(f"margins: {np.log10(w_hi / w_lo):.3g} decades at {per_decade} points per decade need {n} "
                        f"frequencies, more than {_MAX_POINTS}: lower points_per_decade or narrow the band "
                        "(f_min, f_max)")
    w = np.logspace(np.log10(w_lo), np.log10(w_hi), n)
    if tau_max > 0:
        step = (np.pi / 8) / tau_max
        w_lin_lo = max(w_lo, step / (10 ** (1 / per_decade) - 1))  # where the log spacing gets coarser
        if w_lin_lo < w_hi:
            n_lin = int(np.ceil((w_hi - w_lin_lo) / step)) + 1
            if n_lin > _MAX_POINTS:
                raise SpecError(f"margins: the band up to {w_hi / (2 * np.pi):.4g} Hz needs {n_lin} frequencies "
                                f"for the delay {tau_max:g} s; give a smaller f_max")
            w = np.union1d(w[w < w_lin_lo], np.linspace(w_lin_lo, w_hi, n_lin))
    return w


def _around_roots(w, roots, w_lo, w_hi):
    """Frequencies to add around each root λ whose resonance (width |Re λ|) the grid w does not resolve."""
    extra = []
    for lam in roots:
        w0, sig = float(abs(lam.imag)), float(abs(lam.real))
        if not (w_lo < w0 < w_hi):
            continue
        i = int(np.clip(np.searchsorted(w, w0), 1, len(w) - 1))
        spacing = float(w[i] - w[i - 1])
        if sig >= spacing / 4:      # resolved: at least four points across the resonance
            continue
        sig = max(sig, 1e-12 * w0)  # a root on the axis: the spacing of the refinement still finite
        # offsets 0, σ/8, …, σ, then 5 % further each point, up to the grid's spacing
        near = sig * np.arange(0, 9) / 8
        n_geo = int(np.ceil(np.log(max(spacing / sig, 1.0)) / np.log(1.05))) + 1
        far = sig * 1.05 ** np.arange(1, n_geo + 1)
        off = np.concatenate([near, far[far <= spacing]])
        extra.append(w0 + np.concatenate([-off[1:], off]))
    if not extra:
        return w, 0
    add = np.concatenate(extra)
    add = add[(add > w_lo) & (add < w_hi)]
    return np.union1d(w, add), len(extra)


def _band(dl, f_min, f_max):
    """The searched band (rad/s): given, or from 10⁻³ of the slowest to 10² of the fastest characteristic rate
    (|eigenvalues| of the delay-free part, 1/τ of the delays)."""
    s, B = dl.system, dl.blocks
    rates = []
    if s.nx:
        A0 = B["fx"] - B["fz"] @ np.linalg.solve(B["gz"], B["gx"]) if s.nz else B["fx"]
        rates = [abs(v) for v in np.linalg.eigvals(A0) if abs(v) > 1e-12]
    rates += [1.0 / t for t in np.asarray(dl.taus, dtype=float) if t > 0]
    if not rates:
        rates = [1.0]
    w_lo = 2 * np.pi * f_min if f_min is not None else 1e-3 * min(rates)
    w_hi = 2 * np.pi * f_max if f_max is not None else 1e2 * max(rates)
    if not w_lo < w_hi:
        raise SpecError(f"margins: need f_min < f_max; got {w_lo / (2 * np.pi):g} and {w_hi / (2 * np.pi):g} Hz")
    return w_lo, w_hi


def _loop_grid(dl, w_lo, w_hi, ppd, notes):
    """The frequency grid of the search, refined around the lightly damped roots it would not resolve."""
    taus = np.asarray(dl.taus, dtype=float)
    w = _grid(w_lo, w_hi, ppd, float(taus.max()) if taus.size else 0.0)
    # the roots whose resonance the grid may not resolve: |Re λ| below a quarter of its spacing there
    # (the box reaches four times further left, well clear of them)
    try:
        roots = exact_spectrum(dl, f_max=w_hi / (2 * np.pi), re_min=-float(np.max(np.diff(w))))
    except LpreError as exc:
        notes.append(f"the characteristic roots near the axis could not be located ({type(exc).__name__}: "
                     f"{str(exc)[:160]}...): a resonance narrower than the grid's spacing (1/{ppd} decade) may "
                     "hide crossings")
        return w
    w, n_refined = _around_roots(w, roots, w_lo, w_hi)
    if n_refined:
        notes.append(f"the grid was refined around {n_refined} lightly damped root"
                     f"{'s' if n_refined != 1 else ''} (resonances narrower than its spacing)")
    return w


def _crossovers(L, w, Lw, lw, refine):
    """The gain crossovers (log|L| changes sign) and the phase crossovers (Im L changes sign with Re L < 0, not
    at a pole: |Im L| small at the root), refined, in rad/s."""
    gi = np.flatnonzero(np.sign(lw[:-1]) * np.sign(lw[1:]) < 0)
    wc = np.array([refine(lambda v: float(np.log(np.abs(L(v)[0]))), w[i], w[i + 1]) for i in gi])
    im = Lw.imag
    pi_ = np.flatnonzero((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & ((Lw.real[:-1] < 0) | (Lw.real[1:] < 0)))
    found = []
    for i in pi_:
        r = refine(lambda v: float(L(v)[0].imag), w[i], w[i + 1])
        Lr = L(r)[0]
        if abs(Lr.imag) > 1e-6 * abs(Lr):
            # a loose xtol leaves phase error there: polish, so that the test below tells a zero of Im L
            # from a pole, whatever tolerance was asked
            r = refine(lambda v: float(L(v)[0].imag), w[i], w[i + 1], tight=True)
            Lr = L(r)[0]
        if Lr.real < 0 and abs(Lr.imag) <= 1e-6 * abs(Lr):
            found.append(r)
    return wc, np.array(found)


def _stability_margin(L, w, Lw, xtol) -> float:
    """min |1 + L(jω)|: the grid's smallest, polished between its neighbours."""
    from scipy.optimize import minimize_scalar

    d1 = np.abs(Lw + 1.0)
    j = int(np.argmin(d1))
    sm = float(d1[j])
    if 0 < j < len(w) - 1:
        r = minimize_scalar(lambda v: float(np.abs(L(v)[0] + 1.0)), bounds=(w[j - 1], w[j + 1]), method="bounded",
                            options={"xatol": xtol * w[j]})
        sm = min(sm, float(r.fun))
    return sm


def margins(model, u: str, y: str, op=None, *, f_min: Optional[float] = None, f_max: Optional[float] = None,
            points_per_decade: int = 200, xtol: float = 1e-13, delays=None) -> Margins:
    """Gain and phase margins and crossover frequencies of the loop u -> y, delays exact (or approximated).

    Parameters
    ----------
    model : Model
        The open loop, with or without delays.
    u, y : str
        The loop's input and output (an output, state or algebraic variable).
    op : OperatingPoint or dict, optional
        Where the loop is linearised (default: the steady state).
    f_min, f_max : float, keyword-only
        The searched band in Hz, each in [1e-12, 1e12] and ``f_min < f_max``.
        Default: from 10⁻³ of the slowest to 10² of the fastest
        characteristic rate (|eigenvalues| of the delay-free part, 1/τ of the
        delays), over 2π.
    points_per_decade : int, keyword-only
        Density of the logarithmic grid, in [10, 10⁴] (:data:`MAX_POINTS_PER_DECADE`);
        the whole grid holds at most 400 000 frequencies.
    xtol : float, keyword-only
        Relative tolerance of the refined crossover frequencies, in (0, 0.01].
        A phase crossover is always polished until arg L is −180° to 10⁻⁶
        rad, so that a coarse ``xtol`` cannot lose one.
    delays : str or dict, keyword-only
        None (default): the loop's delays exact; a scheme for
        :func:`lpre_sym.approximate`: the margins of the approximated loop.

    Returns
    -------
    Margins

    Raises
    ------
    SpecError
        Before any evaluation, for an argument of the wrong type, not
        finite or out of its range (the message names it and the range).

    Examples
    --------
    L(s) = 2 e^{−0.1 s}/(s + 1): gain crossover at ω = √3 rad/s, phase margin
    180° − atan(√3) − 0.1·√3·180°/π:

    >>> import math
    >>> import lpre_sym as ls
    >>> m = ls.Model("loop"); x = m.state("x"); e = m.input("e")
    >>> m.ode(x, -x + 2.0 * m.delay(e, 0.1, name="d")); _ = m.output("y", x)
    >>> mg = ls.margins(m, "e", "y")
    >>> wc = math.sqrt(3.0)
    >>> abs(mg.gain_crossover - wc / (2 * math.pi)) < 1e-9
    True
    >>> abs(mg.phase_margin - (180 - math.degrees(math.atan(wc)) - math.degrees(0.1 * wc))) < 1e-7
    True
    """
    from scipy.optimize import brentq

    if not isinstance(model, Model):
        raise ModelError(f"margins expects an lpre_sym Model, got {type(model).__name__}")
    f_min = check_range(f_min, "f_min", "margins", lo=F_LOW, hi=F_HIGH, unit="Hz", allow_none=True)
    f_max = check_range(f_max, "f_max", "margins", lo=F_LOW, hi=F_HIGH, unit="Hz", allow_none=True)
    if f_min is not None and f_max is not None and not f_min < f_max:
        raise SpecError(f"margins: need f_min < f_max; got f_min={f_min:g} and f_max={f_max:g} Hz")
    ppd = check_int(points_per_decade, "points_per_decade", "margins", minimum=10, maximum=MAX_POINTS_PER_DECADE)
    xtol = check_range(xtol, "xtol", "margins", lo=0.0, hi=XTOL_MAX, lo_open=True,
                       why="a relative tolerance of the crossover frequencies")
    for name, value, what in (("u", u, "an input"), ("y", y, "an output")):
        if not isinstance(value, str):
            raise ModelError(f"margins: `{name}` must be the name of {what} of the model (a str); got {value!r}")
    if delays is not None and model.delays:
        model = approximate(model, delays)
    s = model.system()
    if u not in s.u_names:
        raise ModelError(f"margins: {u!r} is not an input of model {s.name!r} (inputs: "
                         f"{', '.join(s.u_names) or 'none'})" + _suggest(u, s.u_names))
    dl = delayed_linearization(model, op)
    dl.transfer(np.array([1j]), u, y)  # checks the output name before any search

    def L(w):
        return dl.transfer(1j * np.atleast_1d(np.asarray(w, dtype=float)), u, y)

    w_lo, w_hi = _band(dl, f_min, f_max)
    notes: List[str] = []
    w = _loop_grid(dl, w_lo, w_hi, ppd, notes)
    Lw = L(w)
    if not np.all(np.isfinite(Lw)):
        bad = w[~np.isfinite(Lw)][0] / (2 * np.pi)
        raise ModelError(f"margins: L(j2πf) of {u!r} -> {y!r} is not finite at f = {bad:.6g} Hz (a pole on the "
                         "imaginary axis); move the band with f_min/f_max")
    lw = np.log(np.abs(Lw) + 1e-300)

    def refine(fun, a, b, tight=False):
        return brentq(fun, a, b, xtol=(1e-14 if tight else xtol) * a, rtol=4 * np.finfo(float).eps, maxiter=200)

    wc, w180 = _crossovers(L, w, Lw, lw, refine)
    with np.errstate(divide="ignore"):
        gms = 1.0 / np.abs(L(w180)) if w180.size else np.zeros(0)
    pms = (np.remainder(np.degrees(np.angle(L(wc))), 360.0) - 180.0) if wc.size else np.zeros(0)
    if gms.size:
        k = int(np.argmin(np.abs(np.log(gms))))
        gm, f180 = float(gms[k]), float(w180[k] / (2 * np.pi))
    else:
        gm, f180 = math.inf, math.nan
    if pms.size:
        k = int(np.argmin(np.abs(pms)))
        pm, fc = float(pms[k]), float(wc[k] / (2 * np.pi))
    else:
        pm, fc = math.inf, math.nan
    pos = pms > 0
    dm = float(np.min(np.radians(pms[pos]) / wc[pos])) if np.any(pos) else math.inf
    sm = _stability_margin(L, w, Lw, xtol)
    if lw[-1] > 0:
        notes.append(f"|L| > 1 at the top of the band ({w_hi / (2 * np.pi):.4g} Hz): crossovers may lie above it")
    return Margins(gain_margin=gm, phase_margin=pm, gain_crossover=fc, phase_crossover=f180, delay_margin=dm,
                   stability_margin=sm, gain_crossovers=wc / (2 * np.pi), phase_margins=pms,
                   phase_crossovers=w180 / (2 * np.pi), gain_margins=gms,
                   band=(float(w_lo / (2 * np.pi)), float(w_hi / (2 * np.pi))), input=u, output=y, model=s.name,
                   notes=notes)
