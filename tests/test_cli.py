"""The lpre-sym command driven as a user would: processes on good and broken model files.

Every run of the module is started once by a module fixture, two at a time, and
the tests then read the results. A few runs are plain ``python -m lpre_sym``
subprocesses; the others are forked from one interpreter that imported the
package once (``tests/cli_forks.py``: each still its own process, exit code and
streams, without the imports' second each).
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

import lpre_sym as ls
from lpre_sym.cli import EXIT_CODES, main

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
    "variants.py": textwrap.dedent("""
        import lpre_sym as ls
        def build(variant="A", **params):
            m = ls.Model("var_" + variant)
            k = m.parameter("k", {"A": 1.0, "B": 4.0}[variant], unit="1/s")
            x = m.state("x", 1.0, unit="m")
            m.ode(x, -k * x)
            return m
        """),
    "fold.py": textwrap.dedent("""
        import lpre_sym as ls
        def build(**params):
            m = ls.Model("fold")
            c = m.parameter("c", -1.0)
            x = m.state("x", -1.0)
            m.ode(x, x ** 2 + c)      # steady x = -sqrt(-c) for c <= 0, none for c > 0
            return m
        """),
    "loop.py": textwrap.dedent("""
        import lpre_sym as ls
        def build(k=2.0, tau=0.1, **params):
            m = ls.Model("loop")              # L(s) = k e^{-s tau} / (s + 1) from e to y
            x = m.state("x", 0.0, unit="K")
            e = m.input("e", 0.0, unit="W")
            m.ode(x, -x + k * m.delay(e, tau, name="d"))
            m.output("y", x, unit="K")
            return m
        """),
    "ring.py": textwrap.dedent("""
        import lpre_sym as ls
        def build(**params):
            m = ls.Model("ring")              # y' = a y - 2 y(t - 1): one unstable pair for a = 0.2
            a = m.parameter("a", 0.2)
            y = m.state("y", 0.0)
            m.ode(y, a * y - 2.0 * m.delay(y, 1.0, name="d"))
            m.output("v", y)
            return m
        """),
    "integ.py": textwrap.dedent("""
        import lpre_sym as ls
        def build(**params):
            m = ls.Model("integ")             # W(s) = e^{-0.1 s}/s: a pole at f = 0
            x = m.state("x", 0.0)
            u = m.input("u", 0.0)
            m.ode(x, m.delay(u, 0.1, name="d"))
            m.output("y", x)
            return m
        """),
    "slow.py": textwrap.dedent("""
        import os, time
        import lpre_sym as ls
        def build(**params):
            open(os.path.join(os.path.dirname(__file__), "slow.started"), "w").close()
            time.sleep(60)
        """),
}


def _cases(d):
    g = str(d / "good.py")
    lp = str(d / "loop.py")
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
        "foreign file": (["codegen", g, "--out", str(d / "foreign")], 6, ["good.c"]),
        "f-max nan": (["modes", g, "--f-max", "nan"], 2, ["--f-max", "nan"]),
        "phase-tol nan": (["modes", g, "--phase-tol", "nan"], 2, ["--phase-tol", "nan"]),
        "re-min inf": (["modes", g, "--exact", "--re-min=-inf"], 2, ["--re-min", "inf"]),
        "sweep f-max nan": (["sweep", g, "--param", "k=1:2:2", "--f-max", "nan"], 2, ["--f-max"]),
        "string for a number": (["modes", g, "--param", "k=abc"], 3, ["k=abc", "number"]),
        "empty --out simulate": (["simulate", g, "--t-end", "0.01", "--out", ""], 2, ["--out", "empty"]),
        "empty --out codegen": (["codegen", g, "--out", ""], 2, ["--out", "empty"]),
        "empty --out sweep": (["sweep", g, "--param", "k=1:2:2", "--out", ""], 2, ["--out", "empty"]),
        "simulate --out exists": (["simulate", g, "--t-end", "0.01", "--h", "1e-3", "--out", str(d / "user.csv")], 6,
                                  ["user.csv", "--force"]),
        "sweep --out exists": (["sweep", g, "--param", "k=1:2:2", "--approx", "pade:2", "--out",
                                str(d / "user.json")], 6, ["user.json", "--force"]),
        "regions --out exists": (["regions", "--out", str(d / "user.png")], 6, ["user.png", "--force"]),
        "simulate --out suffix": (["simulate", g, "--t-end", "0.01", "--out", str(d / "x.xlsx")], 2, ["xlsx"]),
        "bad --step": (["simulate", g, "--t-end", "0.01", "--step", "u=1"], 2, ["--step", "NAME=VALUE@T"]),
        "late --step": (["simulate", g, "--t-end", "0.01", "--step", "u=1@0.5"], 2, ["--step", "after"]),
        "--step not an input": (["simulate", g, "--t-end", "0.01", "--step", "x=1@0.001"], 3, ["'x'", "input"]),
        "unstable --h": (["simulate", "selector", "--t-end", "0.05", "--h", "1e-3"], 4,
                         ["--h 0.001", "stability region", "--allow-unstable"]),
        "hint in CLI syntax": (["simulate", g, "--t-end", "0.01", "--method", "cvodes"], 3,
                               ["--delays", "pade:4"]),
        "sweep failed points": (["sweep", str(d / "fold.py"), "--param", "c=-1:1:2"], 4, ["--on-error mask"]),
        "sweep --exact --delays": (["sweep", g, "--param", "k=1:2:2", "--exact", "--delays", "pade:2"], 2,
                                   ["--exact", "--delays"]),
        "stability --set unknown": (["stability", g, "--set", "kay=1"], 3, ["kay"]),
        "stability --margin nan": (["stability", g, "--margin", "nan"], 2, ["--margin", "nan"]),
        "stability --out suffix": (["stability", g, "--out", str(d / "cert.txt")], 2, ["cert.txt", ".json"]),
        "stability --out exists": (["stability", g, "--out", str(d / "user.json")], 6, ["user.json", "--force"]),
        "margins unknown input": (["margins", lp, "ee", "y"], 3, ["'ee'", "input", "did you mean 'e'"]),
        "margins unknown output": (["margins", lp, "e", "yy"], 3, ["'yy'", "output", "did you mean 'y'"]),
        "margins f-min above f-max": (["margins", lp, "e", "y", "--f-min", "10", "--f-max", "1"], 2,
                                      ["--f-min", "--f-max"]),
        "margins --out suffix": (["margins", lp, "e", "y", "--out", str(d / "m.csv")], 2, ["m.csv", ".json"]),
        "freqresp unknown input": (["freqresp", lp, "ee", "y"], 3, ["'ee'", "input", "did you mean 'e'"]),
        "freqresp unknown output": (["freqresp", lp, "e", "yy"], 3, ["'yy'", "output", "did you mean 'y'"]),
        "freqresp unknown input pade": (["freqresp", lp, "ee", "y", "--delays", "pade:2"], 3,
                                        ["'ee'", "input", "did you mean 'e'"]),
        "freqresp --points 0": (["freqresp", lp, "e", "y", "--points", "0"], 2, ["--points 0"]),
        "freqresp --points abc": (["freqresp", lp, "e", "y", "--points", "abc"], 2, ["--points", "abc"]),
        "freqresp negative freqs": (["freqresp", lp, "e", "y", "--freqs", "1,-2"], 2, ["--freqs", "negative"]),
        "freqresp nan freqs": (["freqresp", lp, "e", "y", "--freqs", "1,nan"], 2, ["--freqs", "finite"]),
        "freqresp decreasing freqs": (["freqresp", lp, "e", "y", "--freqs", "2,1"], 2, ["--freqs", "increasing"]),
        "freqresp --freqs and --points": (["freqresp", lp, "e", "y", "--freqs", "1,2", "--points", "5"], 2,
                                          ["--freqs", "--points"]),
        "freqresp negative f-min": (["freqresp", lp, "e", "y", "--f-min", "-1"], 2, ["--f-min", "positive"]),
        "freqresp f-min above f-max": (["freqresp", lp, "e", "y", "--f-min", "10", "--f-max", "1"], 2,
                                       ["--f-min 10", "--f-max 1"]),
        "freqresp --out suffix": (["freqresp", lp, "e", "y", "--out", str(d / "fr.xlsx")], 2, ["fr.xlsx", ".csv"]),
        "freqresp --out exists": (["freqresp", lp, "e", "y", "--out", str(d / "user.csv")], 6,
                                  ["user.csv", "--force"]),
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
        "regime idle": ["modes", "gte_turbofan", "--param", "regime=idle", "--json"],
        "variant C": ["modes", "selector", "--param", "variant=C", "--param", "inflation=2", "--json"],
        "string build arg": ["modes", str(d / "variants.py"), "--param", "variant=B", "--real", "--json"],
        "selector default": ["simulate", "selector", "--t-end", "0.05", "--show", "X", "--json"],
        "selector allow": ["simulate", "selector", "--t-end", "0.01", "--h", "1e-4", "--allow-unstable", "--show", "X",
                           "--json"],
        "out csv": ["simulate", g, "--t-end", "0.05", "--h", "1e-3", "--method", "rk4", "--out", str(d / "run.csv")],
        "out json": ["simulate", g, "--t-end", "0.05", "--h", "1e-3", "--method", "rk4", "--out", str(d / "run.json")],
        "out png": ["simulate", g, "--t-end", "0.05", "--h", "1e-3", "--out", str(d / "run.png")],
        "out force": ["simulate", g, "--t-end", "0.05", "--h", "1e-3", "--out", str(d / "mine.csv"), "--force"],
        "step": ["simulate", g, "--t-end", "0.06", "--h", "1e-3", "--method", "rk4", "--from-steady",
                 "--step", "u=1.5@0.02", "--json"],
        "steady": ["simulate", g, "--t-end", "0.03", "--h", "1e-3", "--method", "rk4", "--from-steady", "--input",
                   "u=3", "--json"],
        "sweep png": ["sweep", g, "--param", "k=1:3:3", "--param", "u=0:1:2", "--approx", "pade:2", "--out",
                      str(d / "sweep.png")],
        "sweep npz": ["sweep", g, "--param", "k=1:3:3", "--approx", "pade:2", "--out", str(d / "sweep.npz")],
        "sweep csv": ["sweep", g, "--param", "k=1:3:3", "--approx", "pade:2", "--out", str(d / "sweep.csv")],
        "sweep table": ["sweep", str(d / "fold.py"), "--param", "c=-1:1:2", "--on-error", "mask", "--out",
                        str(d / "mask.json")],
        "modes real json": ["modes", g, "--approx", "pade:2", "--real", "--json"],
        "regions out": ["regions", g, "--method", "rk4", "--approx", "pade:2", "--out", str(d / "regions.png")],
        "warning": ["modes", g, "--approx", "taylor0:9"],
        **_analysis_runs(d),
    }


def _analysis_runs(d):
    """The runs of stability, margins, freqresp and sweep --exact."""
    g, lp, ring = str(d / "good.py"), str(d / "loop.py"), str(d / "ring.py")
    return {
        "stability help": ["stability", "--help"],
        "margins help": ["margins", "--help"],
        "freqresp help": ["freqresp", "--help"],
        "stability engine json": ["stability", "lpre_engine", "--margin", "20", "--json"],
        "stability ring out": ["stability", ring, "--out", str(d / "ring_cert.json")],
        "stability ring set": ["stability", ring, "--set", "a=-0.5", "--json"],
        "stability turbofan": ["stability", "gte_turbofan"],
        "margins loop json": ["margins", lp, "e", "y", "--json"],
        "margins loop table": ["margins", lp, "e", "y"],
        "margins loop out": ["margins", lp, "e", "y", "--set", "k=5", "--set", "tau=0.05", "--f-max", "20", "--delays",
                             "pade:4", "--out", str(d / "margins.json")],
        "margins low gain": ["margins", lp, "e", "y", "--set", "k=0.5", "--json"],
        "freqresp csv": ["freqresp", lp, "e", "y", "--f-min", "0.5", "--f-max", "20", "--points", "50", "--out",
                         str(d / "fr.csv")],
        "freqresp json": ["freqresp", lp, "e", "y", "--freqs", "0,0.5,1,2.5", "--set", "tau=0.2", "--json"],
        "freqresp engine": ["freqresp", "lpre_engine", "P1", "p_c", "--delays", "pade:4", "--points", "30", "--out",
                            str(d / "fr_engine.json")],
        "freqresp table": ["freqresp", lp, "e", "y", "--rows", "5"],
        "sweep exact json": ["sweep", g, "--param", "k=0:3:4", "--exact", "--json"],
        "sweep exact table": ["sweep", g, "--param", "k=0:3:4", "--exact", "--out", str(d / "sweep_exact.csv")],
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
    for name in ("user.csv", "user.json", "user.png", "mine.csv"):
        (d / name).write_text("the user's own file\n")
    jobs = {("bad", k): v[0] for k, v in _cases(d).items()}
    jobs.update({("good", k): v for k, v in _good_runs(d).items()})
    plain = {key: jobs.pop(key) for key in _PLAIN}
    with ThreadPoolExecutor(max_workers=2) as pool:
        forked = pool.submit(_run_forked, jobs, d)
        futs = {key: pool.submit(_run, argv, d) for key, argv in plain.items()}
        results = {key: f.result() for key, f in futs.items()}
        results.update(forked.result())
    return d, results


#: The runs made as plain ``python -m lpre_sym`` subprocesses (the entry point itself, imports included).
_PLAIN = (("good", "help"), ("good", "debug"), ("good", "simulate"), ("bad", "unknown command"))


def _run_forked(jobs, cwd):
    """Every job of ``jobs`` ({key: argv}) by tests/cli_forks.py: {key: (exit code, stdout, stderr)}."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    payload = json.dumps([[list(key), argv, str(cwd)] for key, argv in jobs.items()])
    r = subprocess.run([sys.executable, str(Path(__file__).with_name("cli_forks.py"))], input=payload, cwd=cwd,
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    return {tuple(key): (code, out, err) for key, code, out, err in json.loads(r.stdout)}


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
    assert res[("bad", "foreign file")][0] == 6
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


def _strict_json(text):
    def bad(c):
        raise ValueError(f"not strict JSON: {c}")
    return json.loads(text, parse_constant=bad)


def test_help_lists_every_exit_code_including_ctrl_c(runs):
    _, res = runs
    code, out, err = res[("good", "help")]
    for c in ("0", "1", "2", "3", "4", "5", "6", "7", "130"):
        assert any(ln.strip().startswith(c + " ") for ln in out.splitlines()), c
    assert "Ctrl-C" in out and "strict" in out


def test_nan_options_share_one_exit_code(runs):
    _, res = runs
    codes = {res[("bad", k)][0] for k in ("f-max nan", "phase-tol nan", "re-min inf", "sweep f-max nan",
                                           "NaN parameter", "infinite step")}
    assert codes == {2}


def test_string_build_arguments(runs):
    """--param regime=idle / variant=C reach build(); the results are those of load_model(...)."""
    import lpre_sym as ls
    _, res = runs
    for key, kw in (("regime idle", {"regime": "idle"}), ("variant C", {"variant": "C", "inflation": 2})):
        code, out, err = res[("good", key)]
        assert code == 0, err
        got = _eigs(_strict_json(out))
        m = ls.load_model(*(["gte_turbofan"] if "regime" in key else ["selector"]), **kw)
        ref = ls.linearize(m).eigenvalues() if not m.delays else None
        if ref is not None:
            assert got.size == ref.size and np.allclose(np.sort_complex(got), np.sort_complex(ref), rtol=1e-9)
    idle = _eigs(_strict_json(res[("good", "regime idle")][1]))
    mx = ls.linearize(ls.load_model("gte_turbofan")).eigenvalues()
    assert idle.size == mx.size and not np.allclose(np.sort_complex(idle), np.sort_complex(mx))
    code, out, err = res[("good", "string build arg")]
    assert code == 0, err
    data = _strict_json(out)
    assert data["model"] == "var_B" and np.allclose(_eigs(data), [-4.0])


def test_default_step_follows_the_advice(runs):
    """selector (Euler) without --h: h from the step advice, a bounded transient (not -1.4e11)."""
    import lpre_sym as ls
    from lpre_sym.integrate.step_check import _jacobian_eigs
    _, res = runs
    code, out, err = res[("good", "selector default")]
    assert code == 0, err
    data = _strict_json(out)
    s = ls.load_model("selector").system()
    adv = ls.step_advice(_jacobian_eigs(s, s.x0, s.z0, s.u0, s.p0), method="euler")
    h = data["h"]
    assert h <= adv.h_accurate and h > adv.h_accurate / 5  # the largest 1-2-5 step below it
    assert "step advice" in data["h_choice"]
    X = np.array(data["values"]["X"])
    assert np.all(np.isfinite(X)) and np.ptp(X) < 1e-2 * max(1.0, abs(X[0]))
    assert data["units"]["X"] == "mm"
    code, out, err = res[("bad", "unstable --h")]
    assert "2e-05" in err  # the largest 1-2-5 step below h_stable = 3.97e-5 s
    code, out, err = res[("good", "selector allow")]
    assert code == 0, err
    assert _strict_json(out)["h"] == 1e-4


def test_simulate_out_csv_json_png(runs):
    import csv
    d, res = runs
    for key in ("out csv", "out json", "out png"):
        code, out, err = res[("good", key)]
        assert code == 0, err
        assert not err.strip(), err
    rows = list(csv.reader((d / "run.csv").open()))
    assert rows[0] == ["t", "x", "y", "u"]
    t = np.array([float(r[0]) for r in rows[1:]])
    x = np.array([float(r[1]) for r in rows[1:]])
    assert t.size == 51 and np.allclose(x, 0.5 + 0.5 * np.exp(-2 * t), atol=1e-9)
    data = _strict_json((d / "run.json").read_text())
    assert np.allclose(data["values"]["x"], x, rtol=0, atol=1e-15)
    assert (d / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, out, err = res[("good", "out force")]
    assert code == 0, err
    assert (d / "mine.csv").read_text().startswith("t,x,y,u")
    for name in ("user.csv", "user.json", "user.png"):
        assert (d / name).read_text() == "the user's own file\n"


def test_step_from_steady_is_the_closed_form(runs):
    """x' = -2x + 0.5 x(t - 0.05) + u from its steady state x_s = u/1.5, u: 0.5 -> 1.5 at t = 0.02.

    Until t = 0.07 the delayed term is still x_s, so x = x_inf + (x_s - x_inf) e^{-2 (t - 0.02)},
    x_inf = (0.5 x_s + 1.5) / 2.
    """
    _, res = runs
    code, out, err = res[("good", "step")]
    assert code == 0, err
    data = _strict_json(out)
    t, x, u = (np.array(data["t"]), np.array(data["values"]["x"]), np.array(data["values"]["u"]))
    xs = 0.5 / 1.5
    before = t < 0.02 - 1e-12
    assert np.allclose(x[before], xs, rtol=0, atol=1e-12)
    assert np.allclose(u[before], 0.5) and np.allclose(u[t >= 0.02], 1.5)
    xinf = (0.5 * xs + 1.5) / 2
    after = t >= 0.02
    ref = xinf + (xs - xinf) * np.exp(-2 * (t[after] - 0.02))
    assert np.max(np.abs(x[after] - ref)) < 2e-4  # one RK4 step straddles the jump: O(h Δu)
    code, out, err = res[("good", "steady")]
    assert code == 0, err
    data = _strict_json(out)
    assert np.allclose(data["values"]["x"], 3.0 / 1.5, rtol=0, atol=1e-12)


def test_sweep_outputs_and_masked_failures(runs):
    from lpre_sym import SweepResult
    d, res = runs
    for key in ("sweep png", "sweep npz", "sweep csv"):
        code, out, err = res[("good", key)]
        assert code == 0, err
        assert "model good: 3 points" in out or "6 points" in out
    assert (d / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    sw = SweepResult.load(d / "sweep.npz")
    assert sw.names == ["k"] and np.allclose(sw.points[:, 0], [1, 2, 3])
    # x' = -k x + 0.5 x(t - tau) + u: stable for every k >= 1 > 0.5
    assert sw.stable.all()
    assert (d / "sweep.csv").read_text().splitlines()[0].startswith("k,converged,stable")
    code, out, err = res[("good", "sweep table")]
    assert code == 0, err
    assert "1 stable, 0 unstable, 1 failed" in out
    data = _strict_json((d / "mask.json").read_text())
    assert data["converged"] == [True, False] and data["stable"] == [True, False]
    assert data["rightmost"][1] is None  # NaN is null


def test_strict_json_and_one_line_warnings(runs):
    d, res = runs
    code, out, err = res[("good", "modes real json")]
    assert code == 0, err
    _strict_json(out)
    assert "Infinity" not in out and "NaN" not in out
    code, out, err = res[("good", "warning")]
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("lpre-sym: warning: ") for ln in lines), err
    assert ".py:" not in err and "warnings.warn" not in err
    code, out, err = res[("bad", "hint in CLI syntax")]
    assert "delays=" not in err and "--delays SPEC" in err
    code, out, err = res[("good", "regions out")]
    assert code == 0, err
    assert (d / "regions.png").read_bytes()[:4] == b"\x89PNG"


def test_ctrl_c_exits_130(tmp_path):
    import signal
    import time
    for name, text in FILES.items():
        (tmp_path / name).write_text(text)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "lpre_sym", "modes", str(tmp_path / "slow.py")], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        t0 = time.time()
        while not (tmp_path / "slow.started").exists():
            assert time.time() - t0 < 120 and p.poll() is None
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130 and err.strip() == "lpre-sym: interrupted"


def test_cli_hint_rewrites_python_syntax():
    from lpre_sym.cli import cli_hint
    assert cli_hint("x exists; pass overwrite=True to replace it") == "x exists; pass --force to replace it"
    assert cli_hint("use method='idas'") == "use --method idas"
    assert cli_hint("pass delays=SPEC (e.g. delays='pade:4')") == "pass --delays SPEC (e.g. --delays pade:4)"
    assert cli_hint("Pass on_error='mask' to get them") == "Pass --on-error mask to get them"
    assert cli_hint("`f_max` must be finite") == "--f-max must be finite"


def test_forked_runs_equal_plain_python_m_runs(tmp_path):
    """The fork server is a faster way to run ``python -m lpre_sym``, not another program: a few runs of each
    kind (an error, a warning, a table, JSON) give the same exit code, stdout and stderr both ways."""
    for name, text in FILES.items():
        (tmp_path / name).write_text(text)
    g = str(tmp_path / "good.py")
    jobs = {("cmp", "error"): ["modes", g, "--param", "kay=1"],
            ("cmp", "warning"): ["modes", g, "--delays", "taylor0:9"],
            ("cmp", "table"): ["simulate", g, "--t-end", "0.01"],
            ("cmp", "json"): ["modes", g, "--delays", "pade:2", "--json"]}
    forked = _run_forked(jobs, tmp_path)
    for key, argv in jobs.items():
        assert forked[key] == _run(argv, tmp_path), key


# -- stability, margins, freqresp, sweep --exact: the CLI prints and writes what the API returns -------------

def _model(d, name, **params):
    import lpre_sym as ls
    return ls.load_model(str(d / name) if name.endswith(".py") else name, **params)


def _roots(items):
    return [complex(z["re"], z["im"]) for z in items]


def _num(v):
    """A strict-JSON number back as a float (null is NaN, "inf"/"-inf" infinity)."""
    return math.nan if v is None else float(v)


def _same(a, b):
    """Equal to the last digit (NaN equal to NaN)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def _check_certificate(data, cert):
    assert data["stable"] is bool(cert.stable) and data["count"] == cert.count and data["kind"] == cert.kind
    assert data["margin"] == cert.margin and _num(data["bound"]) == cert.bound
    assert _roots(data["roots"]) == list(cert.roots)
    assert data["complete"] is bool(cert.complete) and data["region"] == cert.region and data["model"] == cert.model
    assert data["text"] == str(cert)
    assert data["details"]["validated"] == cert.details["validated"]
    assert data["details"]["segments"] == cert.details["segments"]


def test_new_commands_have_help(runs):
    _, res = runs
    code, out, err = res[("good", "help")]
    for sub in ("stability", "margins", "freqresp"):
        assert sub in out
    for sub, words in (("stability", ["--margin M", "--set NAME=VALUE", "--out FILE", "--json", "certified"]),
                       ("margins", ["model U Y", "--f-min F", "--delays SPEC", "phase margins", "crossover"]),
                       ("freqresp", ["model U Y", "--f-min F", "--f-max F", "--points N", "--freqs", "--rows N",
                                     "FILE.csv"])):
        code, out, err = res[("good", f"{sub} help")]
        assert code == 0 and out.startswith(f"usage: lpre-sym {sub}"), err
        for w in words:
            assert w in out, (sub, w)


def test_stability_json_is_the_certificate(runs):
    import lpre_sym as ls
    d, res = runs
    code, out, err = res[("good", "stability engine json")]
    assert code == 0, err
    data = _strict_json(out)
    cert = ls.stability(_model(d, "lpre_engine"), margin=20.0)
    assert not cert.stable and cert.roots.size == 2      # the least-damped pair has Re λ ≈ -13 > -20
    _check_certificate(data, cert)
    assert data["region_edge"] == "Re λ ≥ -20"
    code, out, err = res[("good", "stability ring set")]
    assert code == 0, err
    cert = ls.stability(_model(d, "ring.py", a=-0.5))
    _check_certificate(_strict_json(out), cert)


def test_stability_out_file_and_table_of_an_unstable_model(runs):
    import lpre_sym as ls
    d, res = runs
    code, out, err = res[("good", "stability ring out")]
    assert code == 0, err      # unstable is an answer, not a failure
    cert = ls.stability(_model(d, "ring.py"))
    assert not cert.stable and cert.roots.size == 2
    _check_certificate(_strict_json((d / "ring_cert.json").read_text()), cert)
    lines = out.splitlines()
    assert lines[0].startswith("model ring: UNSTABLE — 2 roots of the exact delay system with Re λ ≥ 0")
    assert f"|λ| ≤ {cert.bound:.6g}" in out and "count:   2 roots" in out
    for z in cert.roots:
        assert any(f"{z.real:.8g}" in ln and f"{z.imag:.8g}" in ln for ln in lines), z
    assert f"wrote {d / 'ring_cert.json'}" in out
    code, out, err = res[("good", "stability turbofan")]
    assert code == 0, err
    cert = ls.stability(_model(d, "gte_turbofan"))
    assert out.startswith("model gte_turbofan: stable — no characteristic root") and cert.region in out
    assert f"Re λ ≥ 0 and |λ| ≤ {cert.bound:.6g}" in out


def _check_margins(data, mg):
    for k in ("gain_margin", "gain_margin_db", "phase_margin", "gain_crossover", "phase_crossover", "delay_margin",
              "stability_margin"):
        assert _same(_num(data[k]), getattr(mg, k)), k
    for k in ("gain_crossovers", "phase_margins", "phase_crossovers", "gain_margins"):
        assert _same([_num(v) for v in data[k]], getattr(mg, k)), k
    assert tuple(data["band"]) == mg.band and data["notes"] == mg.notes
    assert (data["model"], data["input"], data["output"]) == (mg.model, mg.input, mg.output)


def test_margins_json_is_the_api_result(runs):
    import lpre_sym as ls
    d, res = runs
    code, out, err = res[("good", "margins loop json")]
    assert code == 0, err
    data = _strict_json(out)
    mg = ls.margins(_model(d, "loop.py"), "e", "y")
    _check_margins(data, mg)
    wc = math.sqrt(3.0)        # |2/(jω + 1)| = 1; PM = 180° - atan ω - 0.1 ω
    assert math.isclose(data["gain_crossover"], wc / (2 * math.pi), rel_tol=1e-10)
    assert math.isclose(data["phase_margin"], 180 - math.degrees(math.atan(wc) + 0.1 * wc), rel_tol=1e-10)
    code, out, err = res[("good", "margins loop out")]
    assert code == 0, err
    mg = ls.margins(_model(d, "loop.py", k=5, tau=0.05), "e", "y", f_max=20.0, delays="pade:4")
    data = _strict_json((d / "margins.json").read_text())
    _check_margins(data, mg)
    assert data["delays"] == "pade:4" and data["band"][1] == 20.0
    code, out, err = res[("good", "margins low gain")]
    assert code == 0, err
    data = _strict_json(out)          # |L| < 1 everywhere: no gain crossover, PM infinite
    _check_margins(data, ls.margins(_model(d, "loop.py", k=0.5), "e", "y"))
    assert data["phase_margin"] == "inf" and data["gain_crossover"] is None and data["gain_crossovers"] == []


def test_margins_table(runs):
    import lpre_sym as ls
    d, res = runs
    code, out, err = res[("good", "margins loop table")]
    assert code == 0, err
    mg = ls.margins(_model(d, "loop.py"), "e", "y")
    assert out.startswith("model loop: loop e -> y closed by e = -y (exact delays)")
    assert f"gain margin       {mg.gain_margin:.6g} ({mg.gain_margin_db:.4g} dB) at phase crossover " \
           f"{mg.phase_crossover:.6g} Hz" in out
    assert f"phase margin      {mg.phase_margin:.6g}° at gain crossover {mg.gain_crossover:.6g} Hz" in out
    assert f"delay margin      {mg.delay_margin:.6g} s" in out
    assert f"crossovers: {mg.gain_crossovers.size} gain, {mg.phase_crossovers.size} phase" in out
    assert f"{mg.gain_crossovers[0]:>14.8g}  gain   PM = {mg.phase_margins[0]:.6g}°" in out
    assert f"{mg.phase_crossovers[0]:>14.8g}  phase  GM = {mg.gain_margins[0]:.6g}" in out


def _response(W):
    """The columns freqresp writes, computed here from the API's W."""
    with np.errstate(divide="ignore"):
        db = 20 * np.log10(np.abs(W))
    return {"mag": np.abs(W), "mag_db": db, "phase_deg": np.degrees(np.unwrap(np.angle(W))), "re": W.real,
            "im": W.imag}


def test_freqresp_csv_is_the_api_response(runs):
    import csv
    import lpre_sym as ls
    d, res = runs
    code, out, err = res[("good", "freqresp csv")]
    assert code == 0, err
    rows = list(csv.reader((d / "fr.csv").open()))
    assert rows[0] == ["f_hz", "mag", "mag_db", "phase_deg", "re", "im"] and len(rows) == 51
    got = np.array([[float(v) for v in r] for r in rows[1:]])
    f = np.logspace(np.log10(0.5), np.log10(20.0), 50)
    assert _same(got[:, 0], f)
    W = ls.freqresp(_model(d, "loop.py"), "e", "y", f)
    for j, (k, v) in enumerate(_response(W).items(), start=1):
        assert _same(got[:, j], v), k
    s = 2j * np.pi * f          # and the closed form 2 e^{-0.1 s}/(s + 1)
    assert np.allclose(got[:, 4] + 1j * got[:, 5], 2 * np.exp(-0.1 * s) / (s + 1), rtol=1e-12, atol=0)
    assert np.allclose(np.radians(got[:, 3]), -np.arctan(2 * np.pi * f) - 0.1 * 2 * np.pi * f, rtol=1e-12)
    assert f"wrote {d / 'fr.csv'}" in out


def test_freqresp_json_is_the_api_response(runs):
    import lpre_sym as ls
    d, res = runs
    code, out, err = res[("good", "freqresp json")]
    assert code == 0, err
    data = _strict_json(out)
    f = np.array([0.0, 0.5, 1.0, 2.5])
    W = ls.freqresp(_model(d, "loop.py", tau=0.2), "e", "y", f)
    assert data["f_hz"] == f.tolist() and _roots(data["W"]) == list(W)
    for k, v in _response(W).items():
        assert _same([_num(x) for x in data[k]], v), k
    assert data["unit"] == "K/W" and data["delays"] is None and (data["input"], data["output"]) == ("e", "y")
    code, out, err = res[("good", "freqresp engine")]
    assert code == 0, err
    data = _strict_json((d / "fr_engine.json").read_text())
    f = np.logspace(np.log10(0.1), np.log10(100.0), 30)
    W = ls.freqresp(_model(d, "lpre_engine"), "P1", "p_c", f, delays="pade:4")
    assert _same(data["f_hz"], f) and _roots(data["W"]) == list(W) and data["delays"] == "pade:4"
    for k, v in _response(W).items():
        assert _same([_num(x) for x in data[k]], v), k


def test_freqresp_table_rows(runs):
    import lpre_sym as ls
    d, res = runs
    code, out, err = res[("good", "freqresp table")]
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0] == "model loop: W = y/e [K/W] (exact delays), 400 frequencies 0.1…100 Hz"
    body = lines[2:-1]
    assert len(body) == 5 and lines[-1] == "  (395 more rows: use --json or --out FILE.csv)"
    f = np.logspace(-1, 2, 400)
    W = ls.freqresp(_model(d, "loop.py"), "e", "y", f)
    cols = _response(W)
    for ln, i in zip(body, np.unique(np.linspace(0, 399, 5).astype(int))):
        vals = [float(v) for v in ln.split()]
        assert math.isclose(vals[0], f[i], rel_tol=1e-5) and math.isclose(vals[1], cols["mag"][i], rel_tol=1e-5)
        assert math.isclose(vals[3], cols["phase_deg"][i], rel_tol=1e-4)


def test_sweep_exact_is_the_api_sweep(runs):
    import csv
    import lpre_sym as ls
    from lpre_sym.results.sweep import _jsonable
    d, res = runs
    code, out, err = res[("good", "sweep exact json")]
    assert code == 0, err
    data = _strict_json(out)
    sw = ls.sweep(_model(d, "good.py"), {"k": np.linspace(0, 3, 4)}, exact=True)
    assert data == json.loads(json.dumps({k: _jsonable(v) for k, v in sw.as_dict().items()}))
    # x' = -k x + 0.5 x(t - 0.05) + u: a root λ > 0 for k < 0.5, certified stable above
    assert data["stable"] == [False, True, True, True] and "exact_eigenvalues" in data
    assert data["approx"] == "null"
    code, out, err = res[("good", "sweep exact table")]
    assert code == 0, err
    assert out.startswith("model good: 4 points over k; 3 stable, 1 unstable, 0 failed "
                          "(band 0…50 Hz, exact delays, certified)")
    rows = list(csv.reader((d / "sweep_exact.csv").open()))
    assert [int(r[2]) for r in rows[1:]] == [0, 1, 1, 1]
    assert _same([float(r[3]) for r in rows[1:]], sw.rightmost)


def test_freqresp_at_a_pole_is_infinite_with_a_one_line_warning(runs, capsys):
    """W at a pole on the imaginary axis (an integrator at f = 0) is complex infinity, as ls.freqresp returns
    it with its warning; the other frequencies are the API's values."""
    d, _ = runs
    code = main(["freqresp", str(d / "integ.py"), "u", "y", "--freqs", "0,1", "--json"])
    out, err = capsys.readouterr()
    assert code == 0
    warn_lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(warn_lines) == 1 and "'u'" in warn_lines[0] and "'y'" in warn_lines[0], err
    data = json.loads(out)
    with pytest.warns(ls.LpreWarning):
        W = ls.freqresp(ls.load_model(str(d / "integ.py")), "u", "y", [0.0, 1.0])
    assert np.isinf(abs(W[0])) and np.isfinite(W[1])
    assert json.dumps(data).count("Infinity") >= 1 or data["mag"][0] in (None, "inf", float("inf")), data


def test_python_m_lpre_sym_cli_is_the_same_command_line(tmp_path):
    """``python -m lpre_sym.cli`` runs the command line ``python -m lpre_sym`` runs, output for output."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    argv = ["approximants", "--spec", "pade:2", "--json"]
    outs = [subprocess.run([sys.executable, "-m", module, *argv], cwd=tmp_path, capture_output=True, text=True,
                           timeout=300, env=env) for module in ("lpre_sym", "lpre_sym.cli")]
    assert [o.returncode for o in outs] == [0, 0], [o.stderr for o in outs]
    assert outs[0].stdout == outs[1].stdout and json.loads(outs[1].stdout)
