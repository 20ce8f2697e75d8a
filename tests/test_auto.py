"""``approximate(m, "auto", f_max=...)`` chosen by the modes, checked against exact roots computed here.

The references: Lambert W for the scalar delay system, ``exact_spectrum`` (argument-principle box
search of the true delay system) for the others, and the approximated model's own CasADi
linearisation — never the search's internal numbers.
"""

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from scipy.special import lambertw

import lpre_sym as ls
from lpre_sym.errors import SpecError, SpectrumError
from lpre_sym import approximate

ROOT = Path(__file__).resolve().parents[1]


def _fd(lam):
    f = lam.imag / (2 * np.pi)
    return f, -lam.real / f


def check_band(model, ma, exact, f_max, re_min, *, ftol=0.01, dabs=0.05, drel=0.03, near=0.1):
    """Every exact oscillatory root of the band has an eigenvalue of ``ma`` within the tolerances, and
    every oscillatory eigenvalue of ``ma`` in the band lies within ``near``·|μ| of an exact root."""
    ev = ls.linearize(ma).eigenvalues()
    ev = ev[ev.imag > 1e-9 * np.abs(ev)]
    band = lambda z: (z.imag > 0) & (z.imag <= 2 * np.pi * f_max) & (z.real >= re_min)  # noqa: E731
    ex_band = exact[band(exact) & (exact.imag > 1e-9 * np.abs(exact))]
    assert ex_band.size, "the test needs exact oscillatory roots in the band"
    for mu in ex_band:
        fm, dm = _fd(mu)
        f, d = _fd(ev)
        ok = (np.abs(f - fm) <= ftol * fm) & (np.abs(d - dm) <= max(dabs, drel * abs(dm)))
        assert ok.any(), f"exact root {fm:.4g} Hz δ {dm:.4g} not reproduced"
    for lam in ev[band(ev)]:
        dist = np.min(np.abs(exact - lam) / np.abs(exact))
        assert dist <= near, f"spurious mode {_fd(lam)[0]:.4g} Hz δ {_fd(lam)[1]:.4g} ({dist:.2g} from any root)"
    return ex_band


@pytest.fixture(scope="module")
def engine():
    return ls.load_model("lpre_engine")


def test_auto_on_lpre_engine_reproduces_the_five_exact_modes(engine):
    exact = np.asarray(ls.exact_spectrum(engine, f_max=55.0, re_min=-550.0))
    ma, rep = approximate(engine, "auto", f_max=50.0, return_report=True)
    ex_band = check_band(engine, ma, exact, 50.0, -500.0)
    fd = sorted(_fd(mu) for mu in ex_band)
    assert len(fd) == 5
    # the two modes the phase rule's choice missed or invented around (issue #10)
    assert any(abs(f - 20.69) < 0.05 and abs(d - 7.62) < 0.05 for f, d in fd)
    assert any(abs(f - 48.25) < 0.05 and abs(d - 2.48) < 0.05 for f, d in fd)
    added = len(ma.states) - len(engine.states)
    assert added == rep.states_added and added <= 24
    assert rep.ok and rep.specs == ma.meta["approximation"] and ma.meta["auto_report"] is rep
    # the judged region holds the five oscillatory modes and two real ones, every one matched
    assert len([mo for mo in rep.modes if mo.freq > 0]) == 5 and all(mo.match is not None for mo in rep.modes)
    assert rep.worst_freq_error <= 0.01 and rep.worst_decrement_error <= 0.05 * 2.5
    # the phase rule's start failed, and the search went on from it
    assert rep.steps[0][0] == rep.start and rep.steps[0][2] != "ok" and rep.steps[-1][2] == "ok"
    assert "20.7" in str(rep) or "20.71" in str(rep)


@pytest.mark.parametrize("f_max", [30.0, 60.0])
def test_auto_on_a_scalar_delay_system_against_lambert_w(f_max):
    a, b, tau = -1.0, -30.0, 0.05
    m = ls.Model("scalar")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d") + u)
    m.output("y", x)
    k = np.arange(-12, 13)
    exact = a + lambertw(b * tau * np.exp(-a * tau), k) / tau
    ma = approximate(m, "auto", f_max=f_max)
    n = len(check_band(m, ma, exact, f_max, -10 * f_max))
    assert n == {30.0: 2, 60.0: 3}[f_max]


def _two_delays():
    m = ls.Model("two")
    p = m.state("p", 0.0)
    q = m.state("q", 0.0)
    u = m.input("u", 0.0)
    m.ode(p, -2 * p + 40 * q - 25 * m.delay(q, 0.02, name="dq") + u)
    m.ode(q, -30 * p - q - 8 * m.delay(p, 0.007, name="dp"))
    m.output("y", p)
    return m


def test_auto_on_a_two_delay_system_at_another_band():
    m = _two_delays()
    exact = np.asarray(ls.exact_spectrum(m, f_max=22.0, re_min=-220.0))
    ma, rep = approximate(m, "auto", f_max=20.0, return_report=True)
    check_band(m, ma, exact, 20.0, -200.0)
    assert rep.re_min == -200.0 and rep.f_max == 20.0
    # the per-delay phase rule alone leaves a spurious mode in this band
    assert "spurious" in rep.steps[0][2]


def test_auto_with_a_delayed_input_reports_its_poles_and_does_not_fail():
    """A delay outside every loop keeps its approximant's poles in the spectrum whatever the order."""
    a, b, tau = -1.0, -30.0, 0.05
    m = ls.Model("inp")
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, a * x + b * m.delay(x, tau, name="d") + m.delay(u, 0.02, name="du"))
    m.output("y", x)
    ma, rep = approximate(m, "auto", f_max=30.0, return_report=True)
    exact = a + lambertw(b * tau * np.exp(-a * tau), np.arange(-12, 13)) / tau
    ev = ls.linearize(ma).eigenvalues()
    from lpre_sym import approximant
    link = np.asarray(approximant(rep.specs["du"]).poles) / 0.02
    in_band = [p for p in link if 0 < p.imag <= 2 * np.pi * 30 and p.real >= -300]
    assert rep.ok and in_band and len(rep.feedforward) == len(in_band)
    for p in in_band:          # the link's own poles are eigenvalues of the approximated model ...
        assert np.min(np.abs(ev - p)) < 1e-8 * abs(p)
    assert all(mo.artefact for mo in rep.feedforward)    # ... and artefacts, not modes of the system
    # the exact modes are reproduced (the spurious check is off: the link's poles are the only extra ones)
    assert len(check_band(m, ma, exact, 30.0, -300.0, near=np.inf)) == 2
    others = [lam for lam in ev if 0 < lam.imag <= 2 * np.pi * 30 and lam.real >= -300
              and np.min(np.abs(link - lam)) > 1e-6 * abs(lam)]
    assert all(np.min(np.abs(exact - lam) / np.abs(exact)) <= 0.1 for lam in others)


def test_auto_tolerances_and_budget(engine):
    base = approximate(engine, "auto", f_max=50.0, return_report=True)[1]
    tight = approximate(engine, "auto", f_max=50.0, freq_tol=0.002, return_report=True)[1]
    assert tight.states_added >= base.states_added and tight.worst_freq_error <= 0.002
    with pytest.raises(SpecError, match="max_states = 12"):
        approximate(engine, "auto", f_max=50.0, max_states=12)
    with pytest.raises(SpecError, match="freq_tol"):
        approximate(engine, "auto", f_max=50.0, freq_tol=0.0)
    with pytest.raises(SpecError, match="re_min"):
        approximate(engine, "auto", f_max=50.0, re_min=10.0)
    with pytest.raises(SpecError, match="'duct.tau'"):
        approximate(engine, {"duct.tau": "exact", "*": "auto"}, f_max=50.0)
    with pytest.raises(TypeError):
        approximate(engine, "auto", f_maximum=50.0)


def test_auto_without_an_exact_spectrum_raises_ours(monkeypatch):
    import lpre_sym.analysis.auto as auto

    def fail(*a, **k):
        raise SpectrumError("the contour count did not converge")
    monkeypatch.setattr(auto, "exact_spectrum", fail)
    with pytest.raises(SpectrumError, match="fixed scheme"):
        approximate(_two_delays(), "auto", f_max=20.0)


def test_the_search_matrix_is_the_approximated_models_linearisation(engine):
    from lpre_sym import approximant
    from lpre_sym.analysis.linear import _blocks
    from lpre_sym.analysis.auto import _approx_state_matrix
    specs = {"duct.tau": "pade:5", "cc.tau_g": "pade:1", "cc.tau_f": "chain:2*pade:1", "gg.tau_o": "product:3",
             "gg.tau_f": "pade:2"}
    s = engine.system()
    op = ls.steady_state(engine)
    reals = [approximant(specs[n]).realization() for n in s.d_names]
    A = _approx_state_matrix(_blocks(s, op), s.tau0, reals)
    got = np.sort_complex(np.linalg.eigvals(A))
    ref = np.sort_complex(ls.linearize(approximate(engine, specs)).eigenvalues())
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))


def test_simulate_and_sweep_pass_f_max_through():
    # the functions, not ls.simulate / ls.sweep: once a test imported the submodule lpre_sym.simulate,
    # the package attribute is that module
    from lpre_sym import simulate
    from lpre_sym import sweep
    a, b, tau = -1.0, -30.0, 0.05
    m = ls.Model("scalar")
    k = m.parameter("k", 1.0)
    x = m.state("x", 0.0)
    u = m.input("u", 0.0)
    m.ode(x, a * k * x + b * m.delay(x, tau, name="d") + u)
    m.output("y", x)
    for f_max, spec in ((30.0, "pade:6"), (60.0, "pade:11")):
        assert approximate(m, "auto", f_max=f_max).meta["approximation"] == {"d": spec}
        res = simulate(m, 0.01, method="rk4", h=1e-4, delays="auto", f_max=f_max)
        assert any(spec in note for note in res.notes)
    sw = sweep(m, {"k": [1.0, 1.5]}, delays="auto", f_max=60.0)
    assert sw.eigenvalues.shape == (2, 12)


# -- the CLI column ---------------------------------------------------------------------

def _run(argv):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "lpre_sym", *argv], cwd=ROOT, capture_output=True, text=True,
                       timeout=300, env=env)
    return r.returncode, r.stdout, r.stderr


@pytest.fixture(scope="module")
def cli_runs():
    jobs = {"pade4": ["modes", "lpre_engine", "--approx", "pade:4"],
            "pade4 json": ["modes", "lpre_engine", "--approx", "pade:4", "--json"],
            "auto": ["modes", "lpre_engine"]}
    with ThreadPoolExecutor(max_workers=2) as pool:
        futs = {k: pool.submit(_run, v) for k, v in jobs.items()}
        return {k: f.result() for k, f in futs.items()}


def test_cli_modes_column_says_which_modes_are_artefacts(cli_runs, engine):
    exact = np.asarray(ls.exact_spectrum(engine, f_max=55.0, re_min=-550.0))
    code, out, err = cli_runs["pade4"]
    assert code == 0, err
    rows = {}
    for ln in out.splitlines():
        parts = ln.split()
        try:
            rows[round(float(parts[0]), 1)] = ln
        except (ValueError, IndexError):
            continue
    ev = ls.linearize(approximate(engine, "pade:4")).eigenvalues()
    for lam in ev[(ev.imag > 0) & (ev.imag <= 2 * np.pi * 50) & (ev.real >= -550)]:
        f = round(lam.imag / (2 * np.pi), 1)
        near = np.min(np.abs(exact - lam) / np.abs(exact)) <= 0.1
        assert ("ARTEFACT" in rows[f]) != near, rows[f]
    assert "ARTEFACT" in rows[24.6] and "reproduced" in rows[11.9]
    assert "without a match" in out and "20.688" in out and "48.247" in out
    code, out, err = cli_runs["pade4 json"]
    data = json.loads(out)
    flags = {round(mo["freq_hz"], 1): mo["artefact"] for mo in data["modes"]}
    assert flags[24.6] is True and flags[46.0] is False
    code, out, err = cli_runs["auto"]
    assert code == 0, err
    assert "ARTEFACT" not in out and out.count("reproduced") >= 5 + 1   # five rows and the legend


# -- the numbers the docs print -----------------------------------------------------------

def _lines(text):
    return [ln.strip() for ln in text.splitlines() if ln.strip()]


def _contains(doc, block):
    d, b = _lines(doc), _lines(block)
    return any(d[i:i + len(b)] == b for i in range(len(d) - len(b) + 1))


@pytest.fixture(scope="module")
def measured():
    from lpre_sym.demo import mode_errors
    return mode_errors("lpre_engine", 50.0)


def test_lpre_engine_docstring_prints_the_measured_modes(measured):
    import models.lpre_engine as eng
    assert _contains(eng.__doc__, measured), "regenerate the table with lpre_sym.demo.mode_errors()"


def test_readme_prints_the_measured_modes(measured):
    assert _contains((ROOT / "README.md").read_text(), measured), \
        "regenerate the README's table with lpre_sym.demo.mode_errors()"


def test_demo_table_pairs_only_near_roots(measured, engine):
    """pade:1's heavily damped 2.1 Hz mode is not paired with the exact 20.7 Hz mode (issue #10)."""
    errors, artefacts = measured.split("\nartefacts:")
    rows = {ln.split()[0]: ln for ln in errors.splitlines() if ln.startswith("  ") and "Hz" not in ln}
    cells = lambda spec: rows[spec].split()[2:]  # noqa: E731
    assert "—" in cells("pade:1")
    ev = ls.linearize(approximate(engine, "pade:1")).eigenvalues()
    far = ev[(ev.imag > 0) & (ev.imag < 2 * np.pi * 5)]
    assert far.size and np.all(far.real < -500)     # the δ ≈ 400 mode exists, and is left unpaired
    assert "—" not in cells("auto") and len(cells("auto")) == 10
    assert rows["auto"].split()[1] == str(approximate(engine, "auto", return_report=True)[1].states_added)
    arts = {ln.split()[0]: ln.split(None, 1)[1] for ln in artefacts.splitlines()[1:]}
    assert arts["auto"] == "none" and "24.63 Hz" in arts["pade:4"]


# -- the auto check and the mode table judge one region ---------------------------------------

def _hayes():
    """x' = −x(t − 0.01): two real exact roots, W₀(−τ)/τ and W₋₁(−τ)/τ, and complex ones."""
    m = ls.Model("hayes")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.01, name="d1"))
    return m


def _table(m, ma, f_max):
    """What a user prints: the approximated model's modes against exact_spectrum over the same band."""
    return ls.modes(ls.linearize(ma).eigenvalues(), f_max=f_max, exact=ls.exact_spectrum(m, f_max=f_max))


@pytest.mark.parametrize("f_max, old, artefact", [(20.0, "pade:1", -198.0), (50.0, "pade:3", -452.1)])
def test_auto_no_longer_accepts_a_real_artefact_the_table_shows(f_max, old, artefact):
    """The old check judged oscillatory modes (0 < f) only: its choice kept a spurious real mode inside the
    region (Re λ ≥ −10 f_max) the table judges, and the table printed ARTEFACT for it."""
    m = _hayes()
    arts = _table(m, approximate(m, old), f_max).artefacts
    assert [round(mo.eigenvalue.real, 1) for mo in arts] == [artefact] and arts[0].freq == 0
    assert "ARTEFACT" in str(_table(m, approximate(m, old), f_max))
    ma, rep = approximate(m, "auto", f_max=f_max, return_report=True)
    assert rep.specs != {"d1": old} and rep.ok
    tab = _table(m, ma, f_max)
    assert not tab.artefacts and not tab.missed and "ARTEFACT" not in str(tab)


def test_modes_outside_the_judged_region_are_not_artefacts(engine):
    """The table once judged every mode of 0 ≤ f ≤ f_max, whatever its real part, against exact roots
    searched only down to −10 f_max: a heavily damped mode just left of the window was an ARTEFACT."""
    from lpre_sym.results.modes import RE_MIN_PER_HZ, in_region, judged_region
    ma, rep = approximate(engine, "auto", f_max=20.0, return_report=True)
    tab = _table(engine, ma, 20.0)
    assert judged_region(20.0) == (rep.f_max, rep.re_min) == (20.0, RE_MIN_PER_HZ * 20.0) == (20.0, tab.re_min)
    left = [mo for mo in tab if mo.eigenvalue.real < rep.re_min]
    assert left and all(mo.artefact is None and mo.match is None for mo in left)
    assert all(mo.artefact is not None for mo in tab if in_region([mo.eigenvalue], 20.0, rep.re_min)[0])
    assert "outside the judged region" in str(tab) and "ARTEFACT" not in str(tab)
    # the report's table is the user's, mode for mode
    judged = [mo for mo in tab if mo.artefact is not None]
    assert [mo.match for mo in judged] == [mo.match for mo in rep.modes]
    np.testing.assert_allclose([mo.eigenvalue for mo in judged], [mo.eigenvalue for mo in rep.modes], rtol=1e-9)


def _models():
    return {"lpre_engine": ls.load_model("lpre_engine"), "pressure_fed": ls.load_model("pressure_fed"),
            "two": _two_delays(), "hayes": _hayes()}


@pytest.fixture(scope="module")
def bundled():
    return _models()


@pytest.mark.parametrize("name", ["lpre_engine", "pressure_fed", "two", "hayes"])
@pytest.mark.parametrize("f_max", [15.0, 40.0, 90.0])
def test_an_auto_choice_has_a_clean_mode_table(bundled, name, f_max):
    """Property: whatever the model and band, the auto-chosen model's table (against exact_spectrum over the
    same band) has no ARTEFACT, misses no exact root of the region, and each mode of the region matches."""
    m = bundled[name]
    ma, rep = approximate(m, "auto", f_max=f_max, return_report=True)
    assert rep.ok
    tab = _table(m, ma, f_max)
    assert not tab.artefacts, str(tab)
    assert not tab.missed, str(tab)
    exact = np.asarray(ls.exact_spectrum(m, f_max=f_max))
    matched = np.array([mo.match for mo in tab if mo.match is not None], dtype=complex)
    region = exact[(exact.imag >= 0) & (exact.real >= rep.re_min)]
    assert region.size and all(np.min(np.abs(matched - mu)) <= 1e-9 * abs(mu) for mu in region)
