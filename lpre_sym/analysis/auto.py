"""Approximants chosen by the modes (``"auto"``), and :func:`approximate`, the public entry of delay replacement.

:func:`approximate` takes a fixed spec, a dict by delay name or ``"auto"``;
the graph-level replacement itself is :func:`lpre_sym.delays.replace.replace_delays`.
``"auto"`` compares the approximated model's modes with the exact roots of the
delay system (:func:`lpre_sym.exact_spectrum`) and raises the order of the
delay that moves the worst failing mode most. It judges the region, and by the
matching rule, of the mode table (:mod:`lpre_sym.results.modes`: 0 ≤ f ≤ f_max,
Re λ ≥ re_min, a match within ``MATCH_TOL``), so that the table of an accepted
model shows no ARTEFACT there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Sequence

import casadi as ca
import numpy as np

from ..core.validate import check_real
from ..delays.approximants import DEFAULT_CANDIDATES, approximant, select
from ..delays.replace import Scheme, parse_scheme, replace_delays
from ..errors import ModelError, SpecError, SpectrumError
from ..model import Model
from .linear import _as_op, _blocks, linearize
from ..results.modes import MATCH_TOL, in_region, judged_region, modes, reproduces
from .spectrum import exact_spectrum

__all__ = ["approximate", "resolve_scheme", "AutoReport"]


def resolve_scheme(model: Model, scheme: Scheme, *, f_max: float = 50.0, phase_tol: float = 10.0,
                   amp_tol: float = 0.05, candidates: Optional[Sequence[str]] = None, freq_tol: float = 0.01,
                   decrement_tol: float = 0.05, decrement_rtol: float = 0.03, re_min: Optional[float] = None,
                   max_states: Optional[int] = None, op=None) -> Dict[str, str]:
    """The approximant spec chosen for each delay of ``model``, by delay name.

    ``scheme`` is one spec for every delay, ``"auto"`` (chosen by the modes,
    see :func:`approximate`, whose options the other keywords are), or a
    dict by delay name with ``"*"`` for the rest; a value ``"exact"`` keeps
    that delay.

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0)
    >>> m.ode(x, -m.delay(x, 0.01, name="d1"))
    >>> resolve_scheme(m, {"*": "pade:2"})
    {'d1': 'pade:2'}
    """
    return _resolve(model, scheme, f_max=f_max, phase_tol=phase_tol, amp_tol=amp_tol, candidates=candidates,
                    freq_tol=freq_tol, decrement_tol=decrement_tol, decrement_rtol=decrement_rtol, re_min=re_min,
                    max_states=max_states, op=op)[0]


def _resolve(model: Model, scheme: Scheme, *, f_max, phase_tol, amp_tol, candidates, **auto_options):
    """(specs by delay name, AutoReport or None)."""
    out, auto = parse_scheme(model, scheme)
    report = None
    if auto:
        kept = [k for k, v in out.items() if v == "exact"]
        if kept:
            raise SpecError(f"'auto' checks the approximated model's modes against the exact ones, which needs "
                            f"every delay approximated; the scheme keeps {', '.join(map(repr, kept))} exact — "
                            "give those an approximant too, or a fixed spec instead of 'auto'")
        report = _auto_by_modes(model, out, auto, f_max=f_max, phase_tol=phase_tol,
                                amp_tol=amp_tol, candidates=candidates, **auto_options)
        out = dict(report.specs)
    return out, report


def approximate(model: Model, scheme: Scheme = "pade:4", *, f_max: float = 50.0, phase_tol: float = 10.0,
                amp_tol: float = 0.05, candidates: Optional[Sequence[str]] = None, freq_tol: float = 0.01,
                decrement_tol: float = 0.05, decrement_rtol: float = 0.03, re_min: Optional[float] = None,
                max_states: Optional[int] = None, op=None, return_report: bool = False):
    """Replace the delays of a model by rational approximants, in the graph.

    Parameters
    ----------
    model : Model
        Left unchanged.
    scheme : str or dict
        A spec for every delay (``"pade:4"``, ``"chain:4*pade:1"``, …), a
        dict by delay name with ``"*"`` for the rest, or ``"auto"``
        (also allowed as a dict value). ``"exact"`` keeps a delay.
    f_max : float
        For ``"auto"``: the band 0 … f_max (Hz) whose modes must be right.
    phase_tol, amp_tol : float
        For ``"auto"``: the per-delay phase rule that gives the starting
        point (:func:`lpre_sym.select`: phase error in degrees,
        amplitude error, over 0 ≤ ωτ ≤ 2π f_max τ).
    candidates : sequence of str, optional
        For ``"auto"``: the specs to choose from (default: pade:1…20,
        product:1…6 and the chains of
        :data:`lpre_sym.delays.approximants.DEFAULT_CANDIDATES`).
    freq_tol, decrement_tol, decrement_rtol : float
        For ``"auto"``: a mode reproduces its exact root when
        ``|Δf| ≤ freq_tol·f`` and ``|Δδ| ≤ max(decrement_tol, decrement_rtol·δ)``
        (defaults 1 %, 0.05, 3 %).
    re_min : float, optional
        For ``"auto"``: the left edge of the judged region (default
        ``RE_MIN_PER_HZ · f_max`` = −10·f_max s⁻¹, that of
        :func:`lpre_sym.exact_spectrum`'s default window: every mode in the
        band with a decrement up to 10).
    max_states : int, optional
        For ``"auto"``: the most approximant states allowed in all
        (default 40 per auto-chosen delay).
    op : OperatingPoint or dict, optional
        For ``"auto"``: where the modes are compared (default the steady state).
    return_report : bool
        Also return the :class:`AutoReport` (None for a fixed scheme).

    Returns
    -------
    Model, or (Model, AutoReport or None) with ``return_report=True``
        A new model; ``meta["approximation"]`` records the spec per delay,
        ``meta["auto_report"]`` the report of an ``"auto"`` choice.

    Notes
    -----
    ``"auto"`` is chosen by the modes, judged as the mode table judges them:
    in the region of :func:`lpre_sym.results.modes.judged_region`,
    0 ≤ f ≤ f_max and Re λ ≥ re_min (real modes included), against the
    exact roots of that region (:func:`lpre_sym.exact_spectrum`, computed
    once), by the table's matching rule (one-to-one, relative distance
    |λ − μ| ≤ ``MATCH_TOL`` · |μ|, 10 %). So where ``"auto"`` succeeds,
    ``modes(linearize(model_out).eigenvalues(), f_max,
    exact=exact_spectrum(model, f_max))`` (at the same ``re_min``) has no
    ARTEFACT (but the feedforward poles below) and misses no exact root.
    The approximated model's linearisation is formed from the same Jacobian
    blocks and the approximants' realisations. The search starts from the
    per-delay phase rule; while a mode fails — a mode of the region that
    matches no exact root, or matches one it does not reproduce
    (:func:`lpre_sym.results.modes.reproduces` with the tolerances above;
    a real mode must match a real root), or an exact root of the region
    that nothing matches — it raises by one state the order of the delay whose
    increase moves the worst failing mode most (the error of an exact root
    reduced most, a spurious mode displaced farthest), the cheapest
    candidate of that order by phase error. The search is greedy: each
    step adds one state, so the result is cheap but not proven the cheapest
    possible. The report gives the choice, the residual errors and the
    steps taken. Modes are compared at one operating point (``op``).

    Raises
    ------
    SpectrumError
        ``"auto"`` on a model whose exact spectrum cannot be computed (then
        give a fixed scheme).
    SpecError
        No choice within ``max_states`` meets the tolerances (the message
        gives the best one found and what failed).

    Examples
    --------
    >>> import lpre_sym as ls
    >>> m = ls.Model("m"); x = m.state("x", 1.0)
    >>> m.ode(x, -m.delay(x, 0.01, name="d1"))
    >>> ls.approximate(m, "pade:2").states
    ['x', 'd1.x1', 'd1.x2']
    >>> ma, rep = ls.approximate(m, "auto", f_max=200.0, return_report=True)
    >>> rep.start, rep.specs          # the phase rule's pade:8 leaves a spurious mode at 162 Hz
    ({'d1': 'pade:8'}, {'d1': 'pade:10'})
    >>> [(round(mo.freq, 1), round(mo.match_freq, 1)) for mo in rep.modes]   # λτ = W₁(−τ): 112.7 Hz
    [(0.0, 0.0), (0.0, 0.0), (112.7, 112.7)]
    """
    if not isinstance(model, Model):
        raise ModelError(f"approximate: `model` must be an lpre_sym Model, got {type(model).__name__}")
    f_max = check_real(f_max, "f_max", "approximate", positive=True)
    phase_tol = check_real(phase_tol, "phase_tol", "approximate", positive=True)
    amp_tol = check_real(amp_tol, "amp_tol", "approximate", positive=True)
    model.check()
    specs, report = _resolve(model, scheme, f_max=f_max, phase_tol=phase_tol, amp_tol=amp_tol,
                             candidates=candidates, freq_tol=freq_tol, decrement_tol=decrement_tol,
                             decrement_rtol=decrement_rtol, re_min=re_min, max_states=max_states, op=op)
    new = replace_delays(model, specs)
    if report is not None:
        new.meta["auto_report"] = report
        report._verify(new)
    return (new, report) if return_report else new


# -- "auto": approximants chosen by the modes ------------------------------------------

@dataclass(repr=False, eq=False)
class AutoReport:
    """What ``approximate(m, "auto", ...)`` chose and how well it reproduces the exact modes.

    Attributes
    ----------
    specs : dict
        The spec per delay.
    start : dict
        The per-delay phase rule's choice the search started from.
    states_added : int
    f_max, re_min : float
        The judged region 0 ≤ f ≤ f_max, Re λ ≥ re_min
        (:func:`lpre_sym.results.modes.judged_region`, the mode table's).
    tolerances : dict
        ``freq_tol``, ``decrement_tol``, ``decrement_rtol``.
    exact : numpy.ndarray
        The exact roots of a slightly larger window (upper half-plane,
        0 … 1.1 f_max, Re λ ≥ 1.1 re_min); those of the judged region are
        what the modes are matched against.
    modes : ModeTable
        The approximated model's modes in the judged region (real and
        oscillatory), each with its ``.match`` (computed from the returned
        model's linearisation).
    missed : list of Mode
        Exact roots of the region that no mode matches (empty on success).
    feedforward : list of Mode
        Band modes that are poles of an approximant on its own: a delay
        outside every loop (of an input, of an output) keeps its
        approximant's poles whatever the order; they are artefacts, listed
        here and not counted as failures.
    worst_freq_error, worst_decrement_error : float
        The largest |Δf|/f and |Δδ| over the band's matched modes.
    failures : list of str
        What still fails (empty on success; ``ok`` is ``not failures``).
    steps : list of (dict, int, str)
        The specs tried in order, their added states and what failed.
    op : OperatingPoint
        Where the modes were compared.
    link : numpy.ndarray
        The poles of the chosen approximants on their own (s = z/τ).
    """

    specs: Dict[str, str]
    start: Dict[str, str]
    states_added: int
    f_max: float
    re_min: float
    tolerances: Dict[str, float]
    exact: np.ndarray
    modes: list
    missed: list
    feedforward: list
    failures: list
    worst_freq_error: float
    worst_decrement_error: float
    steps: list
    op: object = field(default=None, repr=False)
    link: Optional[np.ndarray] = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """Every band mode reproduces an exact root within the tolerances, none is spurious or missed."""
        return not self.failures

    def __repr__(self):
        return (f"<AutoReport {self.states_added} states: "
                + ", ".join(f"{k}={v}" for k, v in self.specs.items()) + ">")

    def __str__(self):
        t = self.tolerances
        lines = [f"approximants chosen by the modes in 0…{self.f_max:g} Hz, Re λ ≥ {self.re_min:g} 1/s "
                 f"(|Δf| ≤ {100 * t['freq_tol']:g} %, |Δδ| ≤ max({t['decrement_tol']:g}, "
                 f"{100 * t['decrement_rtol']:g} %)): {self.states_added} states added",
                 "  " + ", ".join(f"{k}: {v}" for k, v in self.specs.items()),
                 f"  worst |Δf| = {100 * self.worst_freq_error:.3g} %, "
                 f"worst |Δδ| = {self.worst_decrement_error:.3g}",
                 str(self.modes)]
        if self.feedforward:
            lines.append("  poles of approximants outside every loop (artefacts, no order removes them): "
                         + ", ".join(f"{mo.freq:.4g} Hz δ {mo.decrement:.4g}" for mo in self.feedforward))
        if self.failures:
            lines.append("  FAILED: " + "; ".join(self.failures))
        return "\n".join(lines)

    def _verify(self, model):
        """Recompute the table from the returned model's own linearisation."""
        eig = linearize(model, op=self.op).eigenvalues()
        res = _assess(eig, self.exact, self.f_max, self.re_min, self.tolerances, self.link)
        res.pop("spurious")
        for k, v in res.items():
            setattr(self, k, v)
        if self.failures:
            raise SpecError(f"approximate(..., 'auto'): the built model does not reproduce the modes the search "
                            f"accepted ({'; '.join(self.failures)}); please report this")


def _ladder(tau: float, f_max: float, start: str, candidates) -> list:
    """The start spec, then per larger order the candidate with the least phase error over the band."""
    wt = 2 * np.pi * f_max * tau
    a0 = approximant(start)
    best: Dict[Any, Any] = {}
    for c in candidates:
        a = approximant(c)
        if not a.is_stable or a.order <= a0.order:
            continue
        err = a.errors(wt, n=401)
        key = (err[1] + 100 * err[0], a.spec)
        if a.order not in best or key < best[a.order][0]:
            best[a.order] = (key, a.spec)
    return [a0.spec] + [best[n][1] for n in sorted(best)]


def _default_auto_candidates():
    return tuple(DEFAULT_CANDIDATES) + tuple(f"pade:{n}" for n in range(9, 21))


def _approx_state_matrix(B, taus, reals):
    """The state matrix over [x; ξ] of the linearised model with delay k replaced by (A,B,C,D)_k(sτ_k).

    From the delay system's Jacobian blocks: d = C̄ξ + D̄e, e = e_x x + e_z z + e_d d,
    0 = g_x x + g_z z + g_d d, dx = f_x x + f_z z + f_d d, dξ = Āξ + B̄e.
    """
    nx, nz, nd = B["fx"].shape[0], B["gz"].shape[0], B["ed"].shape[0]
    sizes = [r[0].shape[0] for r in reals]
    N = int(sum(sizes))
    Ab = np.zeros((N, N))
    Bb = np.zeros((N, nd))
    Cb = np.zeros((nd, N))
    Db = np.zeros(nd)
    o = 0
    for k, (A, Bk, C, D) in enumerate(reals):
        n = A.shape[0]
        Ab[o:o + n, o:o + n] = A / taus[k]
        Bb[o:o + n, k] = np.ravel(Bk) / taus[k]
        Cb[k, o:o + n] = np.ravel(C)
        Db[k] = float(np.ravel(D)[0])
        o += n
    M = np.block([[B["gz"], B["gd"]], [-Db[:, None] * B["ez"], np.eye(nd) - Db[:, None] * B["ed"]]])
    R = np.block([[-B["gx"], np.zeros((nz, N))], [Db[:, None] * B["ex"], Cb]])
    K = np.linalg.solve(M, R) if M.size else np.zeros((0, nx + N))
    fzd = np.hstack([B["fz"], B["fd"]])
    ezd = np.hstack([B["ez"], B["ed"]])
    top = np.hstack([B["fx"], np.zeros((nx, N))]) + fzd @ K
    bot = np.hstack([Bb @ B["ex"], Ab]) + Bb @ ezd @ K
    return np.vstack([top, bot])


def _link_poles(specs, names, taus):
    """The poles of every approximant on its own, s = z/τ."""
    return np.concatenate([np.asarray(approximant(specs[n]).poles, dtype=complex) / taus[k]
                           for k, n in enumerate(names)] or [np.zeros(0, complex)])


def _assess(eig, exact, f_max, re_min, tol, link):
    """The table of ``eig`` against the exact roots (:func:`lpre_sym.modes` over the judged region, the one a
    user's ``modes(eig, f_max, exact=exact_spectrum(m, f_max))`` judges), and what fails in it: an artefact,
    a matched mode that does not reproduce its root (:func:`lpre_sym.results.modes.reproduces`), a missed root.

    An artefact that is a pole of an approximant on its own (to 1e-6) belongs to a link outside every loop
    (a delayed input, a delayed output): no order removes it, so it is reported, not failed.
    """
    table = modes(eig, f_max, exact=exact[in_region(exact, f_max, re_min)], re_min=re_min)

    def of_link(lam):
        return link.size and np.min(np.abs(link - lam)) <= 1e-6 * abs(lam)

    band = [mo for mo in table if mo.artefact is not None]          # the modes of the judged region
    failures, feedforward, spurious = [], [], []
    worst_f = worst_d = 0.0
    for mo in band:
        what = f"{mo.freq:.4g} Hz δ {mo.decrement:.4g}" if mo.freq > 0 else f"real {mo.eigenvalue.real:.4g} 1/s"
        if mo.artefact and of_link(mo.eigenvalue):
            feedforward.append(mo)
        elif mo.artefact:
            spurious.append(mo)
            failures.append(f"spurious mode {what}")
        elif (mo.match_freq == 0) != (mo.freq == 0):
            spurious.append(mo)
            failures.append(f"mode {what} where the exact root is "
                            + (f"real ({mo.match.real:.4g})" if mo.match_freq == 0 else
                               f"oscillatory ({mo.match_freq:.4g} Hz)"))
        elif mo.freq > 0:
            worst_f, worst_d = max(worst_f, abs(mo.freq_error)), max(worst_d, abs(mo.decrement_error))
            if not reproduces(mo, **tol):
                failures.append(f"exact {mo.match_freq:.4g} Hz δ {mo.match_decrement:.4g} reproduced as {what}")
    for mo in table.missed:
        failures.append(f"exact {mo.freq:.4g} Hz δ {mo.decrement:.4g} not reproduced" if mo.freq > 0 else
                        f"exact real root {mo.eigenvalue.real:.4g} 1/s not reproduced")
    table_band = type(table)(band, f_max=f_max, exact=table.exact, missed=table.missed, match_tol=table.match_tol,
                             re_min=re_min)
    return dict(modes=table_band, missed=list(table.missed), failures=failures, worst_freq_error=worst_f,
                worst_decrement_error=worst_d, feedforward=feedforward, spurious=spurious)


def _exact_error(mu, eig, tol):
    """How far the nearest eigenvalue is from reproducing the exact root μ, in units of the tolerances
    (for a real root: of the matching distance)."""
    if mu.imag == 0:
        return float(np.min(np.abs(eig - mu), initial=np.inf)) / (MATCH_TOL * abs(mu))
    up = eig[eig.imag >= 0]
    if up.size == 0:
        return np.inf
    fm = mu.imag / (2 * np.pi)
    dm = -mu.real / fm
    f = np.maximum(up.imag, 1e-300) / (2 * np.pi)
    d = -up.real / f
    e = np.maximum(np.abs(f - fm) / (tol["freq_tol"] * fm),
                   np.abs(d - dm) / max(tol["decrement_tol"], tol["decrement_rtol"] * abs(dm)))
    return float(np.min(e))


def _auto_options(n_auto, f_max, freq_tol, decrement_tol, decrement_rtol, re_min, max_states):
    """The checked options of the search: (f_max, re_min, max_states, tolerances)."""
    for name, v in (("f_max", f_max), ("freq_tol", freq_tol), ("decrement_tol", decrement_tol),
                    ("decrement_rtol", decrement_rtol)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
            raise SpecError(f"approximate(..., 'auto'): `{name}` must be a finite positive number, got {v!r}")
    if re_min is not None and not (isinstance(re_min, (int, float, np.floating, np.integer))
                                   and np.isfinite(re_min) and re_min < 0):
        raise SpecError(f"approximate(..., 'auto'): `re_min` must be a finite negative real part (1/s), "
                        f"got {re_min!r}")
    f_max, re_min = judged_region(f_max, re_min)   # the table's region: exact_spectrum's default window
    if max_states is None:
        max_states = 40 * n_auto
    if not (isinstance(max_states, (int, np.integer)) and max_states > 0):
        raise SpecError(f"approximate(..., 'auto'): `max_states` must be a positive integer, got {max_states!r}")
    tol = dict(freq_tol=float(freq_tol), decrement_tol=float(decrement_tol), decrement_rtol=float(decrement_rtol))
    return f_max, re_min, max_states, tol


def _exact_roots(model, op, f_max, re_min):
    """The exact roots of a window a little larger than the judged region (those of the region are the ones
    the modes are matched against; the report keeps all)."""
    try:
        return np.asarray(exact_spectrum(model, f_max=1.1 * f_max, op=op, re_min=1.1 * re_min), dtype=complex)
    except SpectrumError as exc:
        raise SpectrumError(f"approximate(model {model.name!r}, 'auto'): the approximants are chosen by checking "
                            f"the modes against the exact spectrum, which could not be computed ({exc}). "
                            "Give a fixed scheme instead (e.g. 'pade:4', or a dict by delay name)") from exc


def _start_and_ladders(delays, fixed, auto_names, taus, f_max, phase_tol, amp_tol, cands):
    """The start: the per-delay phase rule; then one ladder of orders per auto delay."""
    ladders = {}
    start = dict(fixed)
    for k, d in enumerate(delays):
        if d.name not in auto_names:
            continue
        try:
            first = select([taus[k]], f_max, phase_tol=phase_tol, amp_tol=amp_tol, candidates=cands)[0]
        except SpecError:   # no candidate meets the phase rule: start from the cheapest
            first = min((approximant(c) for c in cands if approximant(c).is_stable), key=lambda a: a.order).spec
        start[d.name] = first
        ladders[d.name] = _ladder(taus[k], f_max, first, cands)
    return start, ladders


class _Ladders:
    """The specs at a level of the ladders (one rung per auto delay), and what they build."""

    def __init__(self, start, ladders, names, B, taus):
        self.start, self.ladders, self.names, self.B, self.taus = start, ladders, names, B, taus

    def specs_of(self, lv):
        sp = dict(self.start)
        for n, i in lv.items():
            sp[n] = self.ladders[n][i]
        return sp

    def eig_of(self, sp):
        reals = [tuple(np.asarray(v, dtype=float) for v in approximant(sp[n]).realization()) for n in self.names]
        A = _approx_state_matrix(self.B, self.taus, reals)
        return np.linalg.eigvals(A) if A.size else np.zeros(0, complex)

    def n_states(self, sp):
        return sum(approximant(sp[n]).order for n in self.names)

    def link(self, sp):
        return _link_poles(sp, self.names, self.taus)


def _next_rung(lad, level, movable, res, exact, eig, f_max, re_min, tol):
    """The delay to raise one order, and the eigenvalues of every movable delay raised: the one that moves
    the worst failing mode most — a spurious one (the least damped), else the exact root farthest from
    reproduced; when that does not move, the step that leaves the fewest failures."""
    spurious = res["spurious"]
    exact_band = [mu for mu in exact[in_region(exact, f_max, re_min)] if mu.imag >= 0]
    trials = {n: lad.eig_of(lad.specs_of({**level, n: level[n] + 1})) for n in movable}
    if spurious:
        lam = min(spurious, key=lambda mo: (mo.decrement, -mo.eigenvalue.real)).eigenvalue
        gain = {n: float(np.min(np.abs(ev - lam))) / abs(lam) for n, ev in trials.items()}
    else:
        mu = max(exact_band, key=lambda z: _exact_error(z, eig, tol))
        e0 = _exact_error(mu, eig, tol)
        gain = {n: e0 - _exact_error(mu, ev, tol) for n, ev in trials.items()}
    pick = max(movable, key=lambda n: (gain[n], -movable.index(n)))
    if gain[pick] <= 1e-9:
        # the worst mode does not move: take the step that leaves the fewest failures
        def score(n):
            r = _assess(trials[n], exact, f_max, re_min, tol, lad.link(lad.specs_of({**level, n: level[n] + 1})))
            return (len(r["failures"]), r["worst_freq_error"] / tol["freq_tol"])
        pick = min(movable, key=score)
    return pick, trials


def _auto_by_modes(model, fixed, auto_names, *, f_max, phase_tol, amp_tol, candidates, freq_tol=0.01,
                   decrement_tol=0.05, decrement_rtol=0.03, re_min=None, max_states=None, op=None):
    """The ``"auto"`` delays' approximants: from the phase rule, one order up at a time (:func:`_next_rung`)
    until the modes in the band reproduce the exact roots (an :class:`AutoReport`)."""
    f_max, re_min, max_states, tol = _auto_options(len(auto_names), f_max, freq_tol, decrement_tol, decrement_rtol,
                                                   re_min, max_states)
    cands = tuple(candidates) if candidates is not None else _default_auto_candidates()

    for c in cands + tuple(v for v in fixed.values() if v != "auto"):
        approximant(c)  # a bad spec is refused before any numerics
    s = model.system()
    op = _as_op(s, op)
    delays = model.delays
    exact = _exact_roots(model, op, f_max, re_min)
    B = _blocks(s, op)
    taus = s.tau0.copy()
    if s.np_ and s.nd:
        taus = np.array(ca.Function("tau", [s.p], [s.tau])(op.p)).ravel()

    start, ladders = _start_and_ladders(delays, fixed, auto_names, taus, f_max, phase_tol, amp_tol, cands)
    level = {n: 0 for n in ladders}
    names = [d.name for d in delays]
    lad = _Ladders(start, ladders, names, B, taus)

    steps = []
    sp = lad.specs_of(level)
    eig = lad.eig_of(sp)
    while True:
        res = _assess(eig, exact, f_max, re_min, tol, lad.link(sp))
        steps.append((dict(sp), lad.n_states(sp), "; ".join(res["failures"]) or "ok"))
        if not res["failures"]:
            break
        movable = [n for n in ladders if level[n] + 1 < len(ladders[n])
                   and lad.n_states(lad.specs_of({**level, n: level[n] + 1})) <= max_states]
        if not movable:
            raise SpecError(
                f"approximate(model {model.name!r}, 'auto'): no choice within max_states = {max_states} "
                f"reproduces the exact modes in 0…{f_max:g} Hz; the last tried is "
                + ", ".join(f"{k}={v}" for k, v in sp.items()) + f" ({lad.n_states(sp)} states), where: "
                + "; ".join(res["failures"]) + ". Raise max_states, relax freq_tol/decrement_tol, "
                "or give larger candidates")
        pick, trials = _next_rung(lad, level, movable, res, exact, eig, f_max, re_min, tol)
        level[pick] += 1
        sp = lad.specs_of(level)
        eig = trials[pick]
    res.pop("spurious")
    rep = AutoReport(specs=sp, start={n: start[n] for n in names}, states_added=lad.n_states(sp), f_max=f_max,
                     re_min=re_min, tolerances=tol, exact=exact, steps=steps, op=op,
                     link=lad.link(sp), **res)
    return rep
