"""``approximate(model, "auto")`` within a budget (issue 27, item 4): a feasibility check before any exact root
is computed, a state and a time budget that stop the search with a report of what it reached, and DAEs with
delayed algebraic variables answered in seconds with every mode of the band reproduced.

References not from our code: the characteristic quasi-polynomials written out by hand (their roots polished
with mpmath, the number of roots in the band counted by brute-force sampling of the phase), and, for the
phase bound, the all-pass property |F(jω)| = 1 with the unwrapped phase of F sampled with numpy.
"""

import math
import time

import mpmath
import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.analysis.auto as auto
from lpre_sym import approximate, approximant
from lpre_sym.errors import SpecError
from tests.shared import winding_count as winding

F_MAX = 50.0


def feed(taus, gains, k_p=150.0, k_q=80.0):
    """A chamber fed by injector lines: per line a manifold state q_i and an algebraic flow
    w_i = 1 + g_i (q_i − p) (the injector's pressure drop); the chamber burns the flows a delay τ_i later."""
    m = ls.Model("feed")
    p = m.state("p", 1.0)
    burnt = []
    for i, (tau, g) in enumerate(zip(taus, gains)):
        q = m.state(f"q{i}", 1.0)
        w = m.algebraic(f"w{i}", 1.0)
        m.alg(w - (1.0 + g * (q - p)), name=f"w{i}def")
        m.ode(q, k_q * (1.0 - w))
        burnt.append(m.delay(w, tau, name=f"tau{i}"))
    m.ode(p, k_p * (sum(burnt) / len(burnt) - p))
    return m


def q_feed(taus, gains, k_p=150.0, k_q=80.0, lib=np):
    """The characteristic function of :func:`feed`, by hand: eliminating δq_i = k_q g_i δp/(λ + k_q g_i),
    (λ + k_p) Π_j (λ + k_q g_j) + (k_p/N) λ Σ_i g_i e^{−λτ_i} Π_{j≠i} (λ + k_q g_j)."""
    n = len(taus)

    def q(z):
        lin = [z + k_q * g for g in gains]
        out = (z + k_p) * math.prod(lin)
        for i, (tau, g) in enumerate(zip(taus, gains)):
            out = out + k_p / n * z * g * lib.exp(-z * tau) * math.prod(lin[:i] + lin[i + 1:])
        return out
    return q


def neutral(c, tau):
    """x' = −3x + z, z = x + c·z(t − τ): a delayed algebraic loop; (λ + 3)(1 − c e^{−λτ}) − 1 = 0."""
    m = ls.Model("neutral")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -3.0 * x + z)
    m.alg(z - (x + c * m.delay(z, tau, name="dz")), name="zdef")
    return m


def check_exact(m, q_np, q_mp, f_max, re_min, re_hi):
    """exact_spectrum over the band, checked against the hand-written characteristic function: every root
    polished by mpmath, none missing by the brute-force count of the box."""
    exact = ls.exact_spectrum(m, f_max=f_max, re_min=re_min)
    with mpmath.workdps(30):
        for z in exact:
            r = complex(mpmath.findroot(q_mp, mpmath.mpc(z.real, z.imag), tol=mpmath.mpf(10) ** -24))
            assert abs(r - z) <= 1e-8 * max(1.0, abs(z)), (z, r)
    n_ref = winding(q_np, re_min, re_hi, 2 * np.pi * f_max)
    assert n_ref == sum(2 if z.imag > 0 else 1 for z in exact)
    return exact


def check_reproduced(m, ma, f_max, exact):
    """The user's table: the approximated model's modes against exact_spectrum over the same band — no
    artefact, no exact root missed, and every exact root of the judged region matched by a mode."""
    tab = ls.modes(ls.linearize(ma).eigenvalues(), f_max, exact=exact)
    assert not tab.artefacts and not tab.missed, str(tab)
    matched = np.array([mo.match for mo in tab if mo.match is not None], dtype=complex)
    region = exact[(exact.imag >= 0) & (exact.imag <= 2 * np.pi * f_max) & (exact.real >= tab.re_min)]
    assert region.size >= 4
    assert all(np.min(np.abs(matched - mu)) <= 1e-9 * abs(mu) for mu in region)


# -- answered in seconds -------------------------------------------------------------------------------

def test_a_dae_with_delayed_algebraic_flows_is_answered_in_seconds_with_every_mode():
    taus, gains = (0.03, 0.05, 0.08), (0.8, 0.6, 0.5)
    m = feed(taus, gains)
    exact = check_exact(m, q_feed(taus, gains), q_feed(taus, gains, lib=mpmath), F_MAX, -10 * F_MAX, 20.0)
    t = time.perf_counter()
    ma, rep = approximate(m, "auto", f_max=F_MAX, return_report=True)
    elapsed = time.perf_counter() - t
    assert elapsed < 10.0, elapsed
    assert rep.ok and rep.stopped is None and rep.elapsed <= elapsed
    check_reproduced(m, ma, F_MAX, exact)
    # a larger order is never a worse approximant: the rungs climbed are ever more accurate over the band
    for name, tau in zip(m.system().d_names, taus):
        wt = 2 * np.pi * F_MAX * tau
        climbed = [st[0][name] for st in rep.steps]
        errs = [approximant(sp).errors(wt, n=401)[1] for sp in dict.fromkeys(climbed)]
        assert all(b < a for a, b in zip(errs, errs[1:])), (name, climbed)


def test_a_neutral_dae_is_answered_within_a_given_state_budget():
    """A delayed algebraic loop: a chain of modes every 1/τ = 5 Hz over the whole band, which low-order
    chains of pade:1/pade:2 (the old ladder above pade:20) could not follow within the budget."""
    c, tau = 0.5, 0.2
    m = neutral(c, tau)
    q_np = lambda z: (z + 3) * (1 - c * np.exp(-z * tau)) - 1  # noqa: E731
    q_mp = lambda z: (z + 3) * (1 - c * mpmath.exp(-z * tau)) - 1  # noqa: E731
    exact = check_exact(m, q_np, q_mp, F_MAX, -10 * F_MAX, 10.0)
    t = time.perf_counter()
    ma, rep = approximate(m, "auto", f_max=F_MAX, max_states=80, return_report=True)
    assert time.perf_counter() - t < 10.0
    assert rep.ok and rep.states_added <= 80
    check_reproduced(m, ma, F_MAX, exact)
    # the default budget (40 states for one delay) is refused with the report of what it reached
    with pytest.raises(SpecError, match="max_states = 40") as err:
        approximate(m, "auto", f_max=F_MAX)
    assert err.value.report.stopped == "max_states" and not err.value.report.ok


# -- refused at once -----------------------------------------------------------------------------------

def long_loop(tau=17.0):
    m = ls.Model("long")
    x = m.state("x", 0.0)
    z = m.algebraic("z", 0.0)
    m.ode(x, -x + 0.5 * m.delay(z, tau, name="d17"))
    m.alg(z - x, name="zdef")
    return m


def test_a_long_delay_in_a_loop_is_refused_at_once(monkeypatch):
    m = long_loop()
    m.system()
    ls.steady_state(m)

    def never(*a, **k):
        raise AssertionError("the exact spectrum was computed before the refusal")
    monkeypatch.setattr(auto, "exact_spectrum", never)
    t = time.perf_counter()
    with pytest.raises(SpecError) as err:
        approximate(m, "auto", f_max=F_MAX)
    assert time.perf_counter() - t < 1.0
    msg = str(err.value)
    wt = 2 * np.pi * F_MAX * 17.0
    for part in ("'d17'", "τ = 17 s", "f_max = 50 Hz", f"{wt:.4g} rad", "max_states", "exact_spectrum",
                 "without delays="):
        assert part in msg, part
    # the f_max an approximant of 40 states can follow: 40·π rad of phase (and phase_tol) at ωτ
    assert f"{(40 * np.pi + np.radians(10.0)) / (2 * np.pi * 17.0):.3g} Hz" in msg
    # a larger state budget moves the bound, up to the largest approximant there is (400 states)
    with pytest.raises(SpecError, match=r"at most 400 states \(max_states = 4000\)"):
        approximate(m, "auto", f_max=F_MAX, max_states=4000)


def test_a_long_delay_outside_every_loop_is_not_refused():
    """A delayed input of 17 s: no order of its approximant changes the model's modes, so it is no reason to
    refuse (its approximant's own poles are reported as feed-forward)."""
    m = ls.Model("ff")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, -x - 20.0 * m.delay(x, 0.01, name="d") + m.delay(u, 17.0, name="du"))
    m.output("y", x)
    ma, rep = approximate(m, "auto", f_max=F_MAX, return_report=True)
    assert rep.ok and rep.specs["du"] == rep.start["du"]
    lam = np.asarray(ls.exact_spectrum(m, f_max=F_MAX))
    ev = ls.linearize(ma).eigenvalues()
    for mu in lam[lam.imag > 0]:      # λ + 1 + 20 e^{−0.01λ} = 0, reproduced
        assert np.min(np.abs(ev - mu)) <= 0.01 * abs(mu)


# -- the budgets stop the search with a report ------------------------------------------------------

def test_the_time_budget_stops_the_search_with_its_report():
    taus, gains = (0.03, 0.05, 0.08), (0.8, 0.6, 0.5)
    m = feed(taus, gains)
    with pytest.raises(SpecError, match="time_budget") as err:
        approximate(m, "auto", f_max=F_MAX, time_budget=1e-3)
    rep = err.value.report
    assert isinstance(rep, auto.AutoReport) and rep.stopped == "time_budget" and not rep.ok
    assert rep.failures and len(rep.steps) == 1 and rep.specs == rep.start
    assert "stopped (time_budget)" in str(rep)
    for bad in (0.0, -1.0, "10", True):
        with pytest.raises(SpecError, match="time_budget"):
            approximate(m, "auto", f_max=F_MAX, time_budget=bad)
    # None: no limit
    assert approximate(m, "auto", f_max=F_MAX, time_budget=None, return_report=True)[1].ok


def test_the_state_budget_stops_the_search_with_its_report():
    taus, gains = (0.03, 0.05, 0.08), (0.8, 0.6, 0.5)
    m = feed(taus, gains)
    with pytest.raises(SpecError) as err:
        approximate(m, "auto", f_max=F_MAX, time_budget=1e-3)
    n0 = err.value.report.states_added       # the phase rule's start
    with pytest.raises(SpecError, match=f"max_states = {n0 + 2}") as err:
        approximate(m, "auto", f_max=F_MAX, max_states=n0 + 2)
    rep = err.value.report
    assert rep.stopped == "max_states" and n0 <= rep.states_added <= n0 + 2 and rep.failures
    # below the start itself: refused before the exact roots, naming the start
    with pytest.raises(SpecError, match="already needs"):
        approximate(m, "auto", f_max=F_MAX, max_states=n0 - 1)


# -- the phase bound the feasibility check rests on --------------------------------------------------------

@pytest.mark.parametrize("spec", ["pade:3", "pade:12", "product:5", "chain:3*pade:4", "chain:2*pade:16"])
def test_an_approximant_of_order_n_turns_the_phase_by_at_most_n_pi(spec):
    a = approximant(spec)
    wt = np.linspace(0.0, 50.0 * a.order, 200001)
    F = a.response(wt)
    assert np.allclose(np.abs(F), 1.0, atol=1e-9)          # all-pass: only the phase carries the delay
    phase = np.unwrap(np.angle(F))
    assert phase[-1] >= -a.order * np.pi - 1e-6 and np.min(phase) >= -a.order * np.pi - 1e-6
    assert phase[-1] <= -0.95 * a.order * np.pi              # and reaches it: the bound is sharp
