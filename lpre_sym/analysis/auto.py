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

import time
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence

import casadi as ca
import numpy as np

from ..core.validate import check_real
from ..delays.approximants import DEFAULT_CANDIDATES, MAX_ORDER, approximant
from ..delays.replace import Scheme, parse_scheme, replace_delays
from ..errors import ModelError, SpecError, SpectrumError
from ..model import Model
from .equilibrate import equilibrated
from .linear import DelayedLinearization, _as_op, _blocks, linearize
from ..results.modes import MATCH_TOL, check_window, in_region, judged_region, modes, reproduces
from .spectrum import exact_spectrum

__all__ = ["approximate", "resolve_scheme", "AutoReport", "DEFAULT_TIME_BUDGET"]

#: The default ``time_budget`` of ``"auto"`` (seconds): the search stops there with its report.
DEFAULT_TIME_BUDGET = 60.0


def resolve_scheme(model: Model, scheme: Scheme, *, f_max: float = 50.0, phase_tol: float = 10.0,
                   amp_tol: float = 0.05, candidates: Optional[Sequence[str]] = None, freq_tol: float = 0.01,
                   decrement_tol: float = 0.05, decrement_rtol: float = 0.03, re_min: Optional[float] = None,
                   max_states: Optional[int] = None, op=None,
                   time_budget: Optional[float] = DEFAULT_TIME_BUDGET) -> Dict[str, str]:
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
                    max_states=max_states, op=op, time_budget=time_budget)[0]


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
                max_states: Optional[int] = None, op=None, return_report: bool = False,
                time_budget: Optional[float] = DEFAULT_TIME_BUDGET):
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
    time_budget : float or None
        For ``"auto"``: seconds the search may take (default
        :data:`DEFAULT_TIME_BUDGET`, 60 s; None: no limit). It is checked
        between steps; when it runs out the search stops with a
        :class:`SpecError` whose ``report`` is the :class:`AutoReport` of
        what it reached (``stopped`` says why).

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
    that nothing matches — it moves one rung up the ladder of the delay whose
    increase moves the worst failing mode most (the error of an exact root
    reduced most, a spurious mode displaced farthest). A delay's ladder is
    its start, then per larger order the candidate with the least phase
    error over the band, kept only when it is more accurate than the rung
    below (a higher order never buys a worse approximant; the default
    candidates add the chains chain:k*pade:n, n = 4…20, accurate for long
    delays). The search is greedy, so the result is cheap but not proven
    the cheapest possible. A pole of an approximant of a delay inside a
    loop that stays in the region (a high-order Padé pole has so small a
    residue that the loop hardly moves it) is a spurious mode like any
    other. The report gives
    the choice, the residual errors and the steps taken. Modes are
    compared at one operating point (``op``).

    Before any exact root is computed, the search checks that the band can
    be reached at all: a delay of τ inside a loop of the model (one whose
    output feeds back to its input) needs an approximant that follows
    e^{−jωτ} up to ωτ = 2π·f_max·τ, and a proper rational approximant of
    order n turns the phase by at most n·π; so when no order within
    ``max_states`` (and no candidate) meets ``phase_tol`` at that ωτ, or
    the per-delay phase rule alone needs more than ``max_states`` states,
    the request is refused at once, naming the delay. A delay outside every
    loop (of an input, of an output) is not held to that rule. The exact
    roots are those of the window the user's ``f_max`` and ``re_min`` set
    (widened by 10 %).

    Raises
    ------
    SpectrumError
        ``"auto"`` on a model whose exact spectrum cannot be computed (then
        give a fixed scheme).
    SpecError
        A delay in a loop whose band no approximant within ``max_states``
        reaches (refused before the exact roots are computed; the message
        names the delay, τ, f_max and what to do); no choice within
        ``max_states`` meets the tolerances, or ``time_budget`` ran out
        (the message gives the best one found and what failed; the
        exception's ``report`` attribute is the :class:`AutoReport` of it).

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
                             decrement_rtol=decrement_rtol, re_min=re_min, max_states=max_states, op=op,
                             time_budget=time_budget)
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
        :func:`lpre_sym.results.modes.check_window`); those of the judged region are
        what the modes are matched against.
    modes : ModeTable
        The approximated model's modes in the judged region (real and
        oscillatory), each with its ``.match`` (computed from the returned
        model's linearisation).
    missed : list of Mode
        Exact roots of the region that no mode matches (empty on success).
    feedforward : list of Mode
        Band modes that are poles of an approximant on its own of a delay
        outside every loop (of an input, of an output), which keeps its
        approximant's poles whatever the order, or of a delay whose spec
        was given; they are artefacts, listed here and not counted as
        failures (a delay inside a loop whose approximant's poles stay put
        is raised until they leave the region).
    worst_freq_error, worst_decrement_error : float
        The largest |Δf|/f and |Δδ| over the band's matched modes.
    failures : list of str
        What still fails (empty on success; ``ok`` is ``not failures``).
    steps : list of (dict, int, str)
        The specs tried in order, their added states and what failed.
    op : OperatingPoint
        Where the modes were compared.
    link : numpy.ndarray
        The poles of the chosen approximants on their own (s = z/τ) of the
        delays outside every loop and of those with a fixed spec (the
        poles ``feedforward`` is judged by).
    elapsed : float
        Seconds the search took (the exact roots included).
    stopped : str or None
        Why the search stopped short of success (``"max_states"``,
        ``"time_budget"``, ``"ladder"``: no larger candidate), None on success.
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
    elapsed: float = 0.0
    stopped: Optional[str] = None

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
        if self.stopped:
            lines.append(f"  stopped ({self.stopped}) after {len(self.steps)} steps, {self.elapsed:.3g} s")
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


#: The Padé links of the chains the default ``"auto"`` candidates add for long delays (chain:k*pade:n).
CHAIN_LINKS = tuple(range(4, 21))


class _Ladder:
    """The rungs of one delay, built lazily: the start spec, then per larger order the candidate with the
    least phase error over the band, kept only when it is more accurate than the rung below (a larger order
    never buys a worse approximant). A rung is computed when the search asks for it, so the approximants of
    orders it never reaches are never built."""

    def __init__(self, tau: float, f_max: float, start: str, by_order: Dict[int, list]):
        self.wt = 2 * np.pi * f_max * tau
        a0 = approximant(start)
        self.rungs = [a0.spec]
        self.best = self._key(a0)[0]
        self.orders = sorted(n for n in by_order if n > a0.order)
        self.by_order = by_order

    def _key(self, a):
        err = a.errors(self.wt, n=401)
        return (err[1] + 100 * err[0], a.spec)

    def has(self, i: int) -> bool:
        """True when rung ``i`` exists (computing the rungs up to it)."""
        while len(self.rungs) <= i and self.orders:
            cands = [a for a in self.by_order[self.orders.pop(0)] if a.is_stable]
            if not cands:
                continue
            k, spec = min(self._key(a) for a in cands)
            if k < self.best * (1 - 1e-9):
                self.rungs.append(spec)
                self.best = k
        return len(self.rungs) > i

    def __getitem__(self, i: int) -> str:
        if not self.has(i):
            raise IndexError(i)
        return self.rungs[i]


def _default_auto_candidates():
    return tuple(DEFAULT_CANDIDATES) + tuple(f"pade:{n}" for n in range(9, 21))


def _pool(cands, max_order: int, chains: bool) -> Dict[int, list]:
    """The candidates of at most ``max_order`` states by order (with ``chains``, also chain:k*pade:n for the
    links of :data:`CHAIN_LINKS`, the accurate ones for a long delay); nothing is built yet."""
    seen: set = set()
    out: Dict[int, list] = {}
    specs = list(cands)
    if chains:
        specs += [f"chain:{k}*pade:{n}" for n in CHAIN_LINKS for k in range(2, max_order // n + 1)]
    for c in specs:
        a = approximant(c)
        if a.spec in seen or a.order > max_order:
            continue
        seen.add(a.spec)
        out.setdefault(a.order, []).append(a)
    return out


def _phase_rule(tau, f_max, phase_tol, amp_tol, by_order):
    """The per-delay phase rule (:func:`lpre_sym.select`'s: the fewest states among the stable candidates with
    max |Δφ| ≤ phase_tol and max |ΔA| ≤ amp_tol over 0 ≤ ωτ ≤ 2π f_max τ, ties to the smaller phase error),
    scanning the orders upwards from the least one that can turn the phase that far (order n turns it by at
    most n·π), so no approximant of a lower order is built. None when no candidate qualifies."""
    wt = 2.0 * np.pi * f_max * float(tau)
    n_lo = (wt - np.radians(phase_tol)) / np.pi
    for order in sorted(by_order):
        if order < n_lo:
            continue
        best = None
        for a in by_order[order]:
            if not a.is_stable:
                continue
            dA, dphi = a.errors(wt)
            if dA <= amp_tol and dphi <= phase_tol and (best is None or dphi < best[0]):
                best = (dphi, a.spec)
        if best is not None:
            return best[1]
    return None


def _in_loops(dl) -> np.ndarray:
    """Per delay: True when it lies in a loop of the model — on a cycle of the reduced system's graph (the
    algebraic variables eliminated, in equilibrated variables), so its output feeds back to its input."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components
    s = dl.system
    nx, nd = s.nx, s.nd
    if not nd:
        return np.zeros(0, bool)
    A0, F, Ex, Ed = equilibrated(dl).reduced()
    K = np.abs(np.block([[A0, F], [Ex, Ed]]))
    G = K > 1e-12 * max(float(np.max(K)), 1e-300)
    _, lab = connected_components(csr_matrix(G), directed=True, connection="strong")
    on = (np.bincount(lab)[lab] > 1) | np.diag(G)
    return on[nx:]


def _refuse_band(model, name, tau, f_max, phase_tol, cap, reason):
    """The SpecError of a delay in a loop whose band no approximant within the budget can follow."""
    wt = 2 * np.pi * f_max * tau
    need = max(1, int(np.ceil((wt - np.radians(phase_tol)) / np.pi)))
    f_lim = (cap * np.pi + np.radians(phase_tol)) / (2 * np.pi * tau)
    return SpecError(
        f"approximate(model {model.name!r}, 'auto'): delay {name!r} (τ = {tau:.6g} s) lies in a loop of the model, "
        f"so its approximant must follow e^(−jωτ) over the whole band, up to ωτ = 2π·f_max·τ = {wt:.4g} rad at "
        f"f_max = {f_max:g} Hz (the band holds about {f_max * tau:.3g} periods 1/τ of its modes); {reason}. "
        f"Lower f_max (an approximant of {cap} states follows this delay to at most {f_lim:.3g} Hz), raise "
        f"max_states (this delay alone needs at least {need} states: an approximant of order n turns the phase by "
        f"at most n·π), or keep the delay exact: ls.exact_spectrum(model, f_max) and ls.stability(model) give "
        f"its modes and verdict, simulate(model, ...) without delays= integrates it exactly")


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


def _link_poles(specs, names, taus, excused=None):
    """The poles of the approximants on their own, s = z/τ: of every delay, or of those ``excused`` (a mask by
    delay: outside every loop, or of a fixed spec)."""
    return np.concatenate([np.asarray(approximant(specs[n]).poles, dtype=complex) / taus[k]
                           for k, n in enumerate(names) if excused is None or excused[k]]
                          or [np.zeros(0, complex)])


def _assess(eig, exact, f_max, re_min, tol, link):
    """The table of ``eig`` against the exact roots (:func:`lpre_sym.modes` over the judged region, the one a
    user's ``modes(eig, f_max, exact=exact_spectrum(m, f_max))`` judges), and what fails in it: an artefact,
    a matched mode that does not reproduce its root (:func:`lpre_sym.results.modes.reproduces`), a missed root.

    An artefact that is a pole of an approximant on its own (to 1e-6) of a delay outside every loop (a delayed
    input, a delayed output; ``link`` holds only those, and those of fixed specs) stays whatever the order:
    it is reported, not failed. The poles of an approximant inside a loop can also stay put — the
    high-order Padé poles have residues so small that the loop hardly moves them — and those are failures:
    a larger order moves them out of the region.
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


def _auto_options(n_auto, f_max, freq_tol, decrement_tol, decrement_rtol, re_min, max_states, time_budget=None):
    """The checked options of the search: (f_max, re_min, max_states, tolerances, time budget or inf)."""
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
    if time_budget is not None and not (isinstance(time_budget, (int, float, np.floating, np.integer))
                                        and not isinstance(time_budget, bool) and time_budget > 0):
        raise SpecError(f"approximate(..., 'auto'): `time_budget` must be a positive number of seconds or None "
                        f"(no limit), got {time_budget!r}")
    budget = np.inf if time_budget is None else float(time_budget)
    tol = dict(freq_tol=float(freq_tol), decrement_tol=float(decrement_tol), decrement_rtol=float(decrement_rtol))
    return f_max, re_min, max_states, tol, budget


def _exact_roots(model, op, f_max, re_min):
    """The exact roots of a window a little larger than the judged region (those of the region are the ones
    the modes are matched against; the report keeps all)."""
    try:
        f_chk, re_chk = check_window(f_max, re_min)
        return np.asarray(exact_spectrum(model, f_max=f_chk, op=op, re_min=re_chk), dtype=complex)
    except SpectrumError as exc:
        raise SpectrumError(f"approximate(model {model.name!r}, 'auto'): the approximants are chosen by checking "
                            f"the modes against the exact spectrum, which could not be computed ({exc}). "
                            "Give a fixed scheme instead (e.g. 'pade:4', or a dict by delay name)") from exc


def _start_and_ladders(model, dl, fixed, auto_names, f_max, phase_tol, amp_tol, cands, chains, max_states):
    """The start (the per-delay phase rule) and one ladder of orders per auto delay — after the feasibility
    check: a delay in a loop whose band no approximant within the budget can follow is refused here, before
    any exact root is computed (see :func:`approximate`)."""
    delays, taus = model.delays, np.asarray(dl.taus, dtype=float)
    loops = _in_loops(dl)
    fixed_states = sum(approximant(v).order for n, v in fixed.items() if n not in auto_names)
    cap = int(min(MAX_ORDER, max_states - fixed_states - (len(auto_names) - 1)))
    tol_rad = np.radians(phase_tol)
    auto_k = [k for k, d in enumerate(delays) if d.name in auto_names]
    if cap < 1:
        raise SpecError(f"approximate(model {model.name!r}, 'auto'): max_states = {max_states} leaves no state for "
                        f"the {len(auto_names)} delays chosen by 'auto' (the fixed specs take {fixed_states}); "
                        "raise max_states")
    # 1. the phase bound, before any candidate is built: order n turns the phase by at most n·π
    for k in sorted(auto_k, key=lambda k: -taus[k]):
        wt = 2 * np.pi * f_max * taus[k]
        if loops[k] and wt - cap * np.pi > tol_rad:
            raise _refuse_band(model, delays[k].name, taus[k], f_max, phase_tol, cap,
                               f"no rational approximant of at most {cap} states (max_states = {max_states}) turns "
                               f"the phase by more than {cap}·π = {cap * np.pi:.4g} rad")
    # 2. the candidates: the phase rule's start, then the ladders
    pool = _pool(cands, MAX_ORDER, chains)
    start = dict(fixed)
    ladders = {}
    for k in auto_k:
        d = delays[k]
        first = _phase_rule(taus[k], f_max, phase_tol, amp_tol, pool)
        if first is None:
            if loops[k]:
                stable = [a for n in sorted(pool) for a in pool[n] if a.is_stable]
                wt = 2 * np.pi * f_max * taus[k]
                best = min(stable, key=lambda a: a.errors(wt, n=401)[1])
                raise _refuse_band(model, d.name, taus[k], f_max, phase_tol, cap,
                                   f"no candidate (of at most {MAX_ORDER} states) meets phase_tol = {phase_tol:g}° "
                                   f"there (the best, {best.spec}, is {best.errors(wt, n=401)[1]:.3g}° off)")
            # outside every loop the phase rule is not needed: start from the cheapest
            first = next(a.spec for n in sorted(pool) for a in pool[n] if a.is_stable)
        start[d.name] = first
        ladders[d.name] = _Ladder(taus[k], f_max, first, pool)
    need = sum(approximant(start[delays[k].name]).order for k in auto_k) + fixed_states
    if need > max_states:
        raise SpecError(f"approximate(model {model.name!r}, 'auto'): the per-delay phase rule (phase_tol = "
                        f"{phase_tol:g}° up to f_max = {f_max:g} Hz), where the search starts, already needs {need} "
                        f"states (" + ", ".join(f"{delays[k].name}: {start[delays[k].name]}" for k in auto_k)
                        + f") > max_states = {max_states}; raise max_states, lower f_max or relax phase_tol")
    return start, ladders, loops


class _Ladders:
    """The specs at a level of the ladders (one rung per auto delay), and what they build."""

    def __init__(self, start, ladders, names, B, taus, excused):
        self.start, self.ladders, self.names, self.B, self.taus = start, ladders, names, B, taus
        self.excused = excused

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
        return _link_poles(sp, self.names, self.taus, self.excused)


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
                   decrement_tol=0.05, decrement_rtol=0.03, re_min=None, max_states=None, op=None,
                   time_budget=DEFAULT_TIME_BUDGET):
    """The ``"auto"`` delays' approximants: after the feasibility check, from the phase rule, one rung up at
    a time (:func:`_next_rung`) until the modes in the band reproduce the exact roots (an
    :class:`AutoReport`), within ``max_states`` and ``time_budget``."""
    t0 = time.perf_counter()
    f_max, re_min, max_states, tol, budget = _auto_options(len(auto_names), f_max, freq_tol, decrement_tol,
                                                           decrement_rtol, re_min, max_states, time_budget)
    chains = candidates is None
    cands = tuple(candidates) if candidates is not None else _default_auto_candidates()

    for c in cands + tuple(v for v in fixed.values() if v != "auto"):
        approximant(c)  # a bad spec is refused before any numerics
    s = model.system()
    op = _as_op(s, op)
    delays = model.delays
    B = _blocks(s, op)
    taus = s.tau0.copy()
    if s.np_ and s.nd:
        taus = np.array(ca.Function("tau", [s.p], [s.tau])(op.p)).ravel()
    dl = DelayedLinearization(B, taus, s, op)
    start, ladders, loops = _start_and_ladders(model, dl, fixed, auto_names, f_max, phase_tol, amp_tol, cands, chains,
                                        max_states)
    exact = _exact_roots(model, op, f_max, re_min)
    level = {n: 0 for n in ladders}
    names = [d.name for d in delays]
    excused = ~loops | np.array([n not in ladders for n in names], dtype=bool)
    lad = _Ladders(start, ladders, names, B, taus, excused)

    steps = []
    sp = lad.specs_of(level)
    eig = lad.eig_of(sp)
    stopped = None
    while True:
        res = _assess(eig, exact, f_max, re_min, tol, lad.link(sp))
        steps.append((dict(sp), lad.n_states(sp), "; ".join(res["failures"]) or "ok"))
        if not res["failures"]:
            break
        higher = [n for n in ladders if ladders[n].has(level[n] + 1)]
        movable = [n for n in higher if lad.n_states(lad.specs_of({**level, n: level[n] + 1})) <= max_states]
        elapsed = time.perf_counter() - t0
        if not movable or elapsed > budget:
            stopped = "time_budget" if movable else ("max_states" if higher else "ladder")
            break
        pick, trials = _next_rung(lad, level, movable, res, exact, eig, f_max, re_min, tol)
        level[pick] += 1
        sp = lad.specs_of(level)
        eig = trials[pick]
    res.pop("spurious")
    rep = AutoReport(specs=sp, start={n: start[n] for n in names}, states_added=lad.n_states(sp), f_max=f_max,
                     re_min=re_min, tolerances=tol, exact=exact, steps=steps, op=op,
                     link=lad.link(sp), elapsed=time.perf_counter() - t0, stopped=stopped, **res)
    if stopped is not None:
        why = {"time_budget": f"the time_budget of {budget:g} s ran out after {len(steps)} steps",
               "max_states": f"no choice within max_states = {max_states} reproduces them",
               "ladder": "no larger candidate is more accurate over the band"}[stopped]
        hint = {"time_budget": "raise time_budget (None: no limit), lower f_max, or relax freq_tol/decrement_tol",
                "max_states": "raise max_states, relax freq_tol/decrement_tol, or give larger candidates",
                "ladder": "relax freq_tol/decrement_tol, or give other candidates"}[stopped]
        err = SpecError(
            f"approximate(model {model.name!r}, 'auto'): the exact modes in 0…{f_max:g} Hz, Re λ ≥ {re_min:g} 1/s "
            f"are not reproduced — {why}; the last tried is "
            + ", ".join(f"{k}={v}" for k, v in sp.items()) + f" ({lad.n_states(sp)} states), where: "
            + "; ".join(rep.failures) + f". {hint[0].upper() + hint[1:]} (the exception's `report` is the "
            "AutoReport of what was reached)")
        err.report = rep
        raise err
    return rep
