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
