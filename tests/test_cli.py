"""The lpre-sym command driven as a user would: subprocesses on good and broken model files.

Every run of the module is started once, two at a time, by a module fixture
(each costs about a second of imports); the tests then read the results.
"""

import json
import math
import os
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from lpre_sym.cli import EXIT_CODES

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
import lpre_sym as ls


def build(**params):
    m = ls.Model("good")
    k = m.parameter("k", 2.0)
    x = m.state("x", 1.0)
    u = m.input("u", 0.5)
    m.ode(x, -k * x + 0.5 * m.delay(x, 0.05, name="dly") + u)
    m.output("y", x)
    return m
"""

FILES = {
    "good.py": GOOD,
    "syntax.py": "import lpre_sym as ls\n\ndef build(:\n    pass\n",
    "nobuild.py": "import lpre_sym as ls\nMODEL = None\n",
    "unbalanced.py": textwrap.dedent("""
        import lpre_sym as ls
        def build(**params):
            m = ls.Model("unb")
            x = m.state("x", 1.0)
            m.algebraic("zfree")
            m.ode(x, -x)
            return m
        """),
    "nosteady.py": textwrap.dedent("""
        import lpre_sym as ls
        def build(**params):
            m = ls.Model("nosteady")
            x = m.state("xn", 1.0)
            m.ode(x, x ** 2 + 1)
            return m
        """),
    "raises.py": "def build(**params):\n    return 1 / 0\n",
}


def _cases(d):
    g = str(d / "good.py")
    return {
        # name: (argv, expected exit code, words on stderr)
        "missing file": (["modes", str(d / "missing_engine.py")], 3, ["missing_engine.py", "not found"]),
        "syntax error": (["modes", str(d / "syntax.py")], 3, ["syntax.py", "syntax error", "line 3"]),
        "no build()": (["modes", str(d / "nobuild.py")], 3, ["nobuild.py", "build"]),
        "build raises": (["modes", str(d / "raises.py")], 3, ["raises.py", "ZeroDivisionError"]),
        "unbalanced": (["modes", str(d / "unbalanced.py")], 3, ["zfree"]),
        "unknown spec": (["modes", g, "--approx", "pade:x"], 3, ["pade:x", "valid forms"]),
        "unknown method": (["simulate", g, "--t-end", "0.01", "--method", "rk9"], 3, ["rk9", "euler"]),
        "unknown method regions": (["regions", "--method", "rk9"], 3, ["rk9"]),
        "unknown parameter": (["modes", g, "--param", "kay=1"], 3, ["kay"]),
        "unknown option": (["modes", g, "--bogus"], 2, ["--bogus"]),
        "unknown command": (["frobnicate"], 2, ["frobnicate"]),
        "missing --t-end": (["simulate", g], 2, ["--t-end"]),
        "NaN parameter": (["modes", g, "--param", "k=nan"], 2, ["k", "nan"]),
        "infinite step": (["simulate", g, "--t-end", "0.1", "--h", "inf"], 2, ["--h", "inf"]),
        "negative step": (["simulate", g, "--t-end", "0.1", "--h", "-0.001"], 2, ["--h", "positive"]),
        "negative t_end": (["simulate", g, "--t-end", "-1"], 2, ["--t-end", "positive"]),
        "not a number": (["modes", g, "--f-max", "fifty"], 2, ["--f-max", "fifty"]),
        "negative f_max": (["approximants", "--f-max", "-5"], 2, ["--f-max", "positive"]),
        "no steady state": (["modes", str(d / "nosteady.py")], 4, ["nosteady", "residual", "xn"]),
        "foreign file": (["codegen", g, "--out", str(d / "foreign")], 5, ["good.c"]),
    }


def _good_runs(d):
    g = str(d / "good.py")
    return {
        "help": ["--help"],
        "approximants": ["approximants", "--spec", "pade:2", "--spec", "chain:4*pade:1", "--wt-max", "1.0"],
        "approximants json": ["approximants", "--spec", "pade:2", "--tau", "0.01", "--json"],
        "modes approx": ["modes", g, "--approx", "pade:2", "--json"],
        "modes exact": ["modes", g, "--exact", "--f-max", "40", "--json"],
        "modes param": ["modes", g, "--approx", "pade:2", "--param", "k=3", "--json"],
        "simulate": ["simulate", g, "--t-end", "0.05", "--h", "1e-3", "--method", "rk4", "--json"],
        "simulate table": ["simulate", g, "--t-end", "0.01"],
        "regions": ["regions"],
        "regions model": ["regions", g, "--method", "rk4", "--approx", "pade:2"],
        "codegen": ["codegen", g, "--out", str(d / "gen"), "--h", "1e-3"],
        "sweep": ["sweep", g, "--param", "k=1:3:3", "--approx", "pade:2", "--out", str(d / "sweep.json")],
        "debug": ["--debug", "modes", str(d / "missing_engine.py")],
    }


def _run(argv, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "lpre_sym", *argv], cwd=cwd, capture_output=True, text=True,
                       timeout=300, env=env)
    return r.returncode, r.stdout, r.stderr


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    for name, text in FILES.items():
        (d / name).write_text(text)
    (d / "foreign").mkdir()
    (d / "foreign" / "good.c").write_text("/* the user's own good.c */\n")
    jobs = {("bad", k): v[0] for k, v in _cases(d).items()}
    jobs.update({("good", k): v for k, v in _good_runs(d).items()})
    with ThreadPoolExecutor(max_workers=2) as pool:
        futs = {key: pool.submit(_run, argv, d) for key, argv in jobs.items()}
        results = {key: f.result() for key, f in futs.items()}
    return d, results


def test_help_documents_the_exit_codes(runs):
    _, res = runs
    code, out, err = res[("good", "help")]
    assert code == 0
    for line in EXIT_CODES.splitlines()[1:]:
        assert line.strip() in out
    for sub in ("approximants", "modes", "simulate", "regions", "codegen", "sweep"):
        assert sub in out


@pytest.mark.parametrize("case", list(_cases(Path("."))))
def test_bad_input_exits_with_one_line(runs, case):
    d, res = runs
    _, code_expected, words = _cases(d)[case]
    code, out, err = res[("bad", case)]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == code_expected, err
    assert len(lines) == 1, err
    assert "Traceback" not in err and lines[0].startswith("lpre-sym: error:")
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    assert str(code_expected) in EXIT_CODES


def test_foreign_file_left_untouched(runs):
    d, res = runs
    assert res[("bad", "foreign file")][0] == 5
    assert (d / "foreign" / "good.c").read_text() == "/* the user's own good.c */\n"
    assert not (d / "foreign" / "good.h").exists()


def test_debug_shows_the_traceback(runs):
    _, res = runs
    code, out, err = res[("good", "debug")]
    assert code == 3 and "Traceback" in err and "missing_engine.py" in err.splitlines()[-1]


def test_approximants_tables(runs):
    _, res = runs
    code, out, err = res[("good", "approximants")]
    assert code == 0 and not err.strip()
    assert "pade:2" in out and "chain:4*pade:1" in out
    code, out, err = res[("good", "approximants json")]
    assert code == 0
    data = json.loads(out)
    (table,) = data["tables"]
    assert math.isclose(table["wt_max"], 2 * math.pi * 50 * 0.01)
    (row,) = table["rows"]
    # P_{2,2} is all-pass: no amplitude error; its phase error at ωτ = π is independent of our code:
    # arg W = -2 atan(3x/(6 - x^2)) ... computed directly from (z^2 - 6z + 12)/(z^2 + 6z + 12)
    wt = np.linspace(0, table["wt_max"], 2001)
    z = 1j * wt
    W = (z ** 2 - 6 * z + 12) / (z ** 2 + 6 * z + 12)
    dphi = np.degrees(np.unwrap(np.angle(W)) + wt)
    assert row["stable"] and abs(row["max_dA"]) < 1e-12
    assert math.isclose(row["max_dphi_deg"], np.max(np.abs(dphi)), rel_tol=1e-3)


def _eigs(data):
    return np.array([complex(e["re"], e["im"]) for e in data["eigenvalues"]])


def test_modes_with_pade_2(runs):
    """x' = -k x + 0.5 x(t - τ) + u with P_{2,2}: roots of (s + k) D(sτ) - 0.5 N(sτ)."""
    _, res = runs
    for key, k in (("modes approx", 2.0), ("modes param", 3.0)):
        code, out, err = res[("good", key)]
        assert code == 0, err
        data = json.loads(out)
        tau = 0.05
        N = np.array([1, -6, 12]) * np.array([tau ** 2, tau, 1])  # z^2 - 6z + 12, z = s τ (descending)
        D = np.array([1, 6, 12]) * np.array([tau ** 2, tau, 1])
        ref = np.roots(np.polysub(np.polymul([1, k], D), 0.5 * N))
        got = _eigs(data)
        assert got.size == 3
        assert np.allclose(np.sort_complex(got), np.sort_complex(ref), rtol=1e-9)
        for mo in data["modes"]:
            lam = complex(mo["eigenvalue"]["re"], mo["eigenvalue"]["im"])
            assert math.isclose(mo["freq_hz"], lam.imag / (2 * math.pi), rel_tol=1e-12)


def test_modes_exact_is_lambert_w(runs):
    from scipy.special import lambertw
    _, res = runs
    code, out, err = res[("good", "modes exact")]
    assert code == 0, err
    got = _eigs(json.loads(out))
    a, b, tau = -2.0, 0.5, 0.05
    ref = np.array([a + lambertw(b * tau * np.exp(-a * tau), k) / tau for k in range(-10, 11)])
    ref = ref[(ref.imag >= -1e-9) & (ref.imag <= 2 * np.pi * 40) & (ref.real >= -500)]
    assert got.size == ref.size
    for r in ref:
        assert np.min(np.abs(got - r)) < 1e-8 * max(1, abs(r))


def test_simulate_json_matches_the_first_delay_interval(runs):
    """For t ≤ τ the past is the start value 1: x' = -2x + 0.5 + 0.5, x = 0.5 + 0.5 e^{-2t}."""
    _, res = runs
    code, out, err = res[("good", "simulate")]
    assert code == 0, err
    data = json.loads(out)
    t = np.array(data["t"])
    x = np.array(data["values"]["x"])
    assert t[0] == 0 and math.isclose(t[-1], 0.05) and t.size == 51
    assert np.allclose(x, 0.5 + 0.5 * np.exp(-2 * t), rtol=0, atol=1e-9)
    assert np.allclose(data["values"]["y"], x)
    code, out, err = res[("good", "simulate table")]
    assert code == 0 and "model good" in out and "x" in out


def test_regions(runs):
    _, res = runs
    code, out, err = res[("good", "regions")]
    assert code == 0 and "euler" in out and "rk4" in out
    code, out, err = res[("good", "regions model")]
    assert code == 0, err
    assert "h_stable" in out and "stiffness" in out


def test_codegen(runs):
    d, res = runs
    code, out, err = res[("good", "codegen")]
    assert code == 0, err
    text = (d / "gen" / "good.h").read_text()
    for name in ("good_step", "good_simulate", "GOOD_NX" if "GOOD_NX" in text else "good_NX"):
        assert name in text
    assert (d / "gen" / "good.c").is_file()


def test_sweep(runs):
    d, res = runs
    code, out, err = res[("good", "sweep")]
    assert code == 0, err
    assert "3 points" in out and (d / "sweep.json").is_file()
    data = json.loads((d / "sweep.json").read_text())
    assert "k" in json.dumps(data)
