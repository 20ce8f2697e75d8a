"""Bad input, table-driven: every row either works or raises an error of lpre_sym's own family.

One row per bad input, through the public API (``ls.simulate``, ``ls.steady_state``, …,
``ls.load_model``, the Model DSL) and through the command line (``lpre_sym.cli.main``).
An API row that must fail gives the error class and words the message must contain (the
argument's or file's name); the error must be a subclass of :class:`lpre_sym.LpreError`,
raised by lpre_sym itself (the innermost frame is in the package, not in numpy, CasADi or the
standard library), before any numerics, with a one-line message. A CLI row gives the exit code
(``lpre-sym --help``), and stderr must be one line naming the culprit, with no traceback.

The counts of this table (rows, clean errors, rows that work) are printed by
``python -m pytest -q tests/test_bad_input.py -k counts -s``.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import traceback
import warnings

import casadi as ca
import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym import cli
from lpre_sym.core.validate import check_int, check_real
from lpre_sym.errors import ArgumentTypeError, DelayError, LpreError, ModelError, ModelFileError, SpecError

PKG = pathlib.Path(ls.__file__).resolve().parent
WORKS = None  # expected "error" of a row that must succeed


def _lag(name="lag", delay=True):
    m = ls.Model(name)
    T = m.parameter("T", 0.1)
    x = m.state("x", start=0.0)
    u = m.input("u", 1.0)
    m.ode(x, (u - (m.delay(x, 0.02, name="d") if delay else x)) / T)
    m.output("y", 2 * x)
    return m


M = _lag()                      # with a delay
M0 = _lag("lag0", delay=False)  # without
EIG = np.array([-1 + 2j * np.pi * 5])
Q = ca.SX.sym("q")              # a CasADi symbol where a number is needed


def _fresh():
    return ls.Model("fresh")


def _with_state():
    m = ls.Model("st")
    m.state("x", 0.0)
    return m


def _tmp():
    import tempfile
    return tempfile.mkdtemp(prefix="lpre-bad-")


# -- model files ---------------------------------------------------------------------------

_FILES = {
    "exit_msg.py": 'import sys\nsys.exit("msg from the model")\n',
    "exit_none.py": "import sys\nsys.exit()\n",
    "exit_zero.py": "import sys\nsys.exit(0)\n",
    "exit_three.py": "import sys\nsys.exit(3)\n",
    "exit_in_build.py": "import sys\ndef build(**params):\n    sys.exit('from build')\n",
    "empty.py": "",
    "not_callable.py": "build = 3\n",
    "no_build.py": "x = 1\n",
    "raises.py": "raise RuntimeError('broken on purpose')\n",
    "syntax.py": "def build(:\n",
    "returns_int.py": "def build(**params):\n    return 3\n",
    "interrupt.py": "def build(**params):\n    raise KeyboardInterrupt\n",
    "printing.py": ("import lpre_sym as ls\nprint('hello from the model file')\n"
                    "def build(**params):\n    print('building')\n    m = ls.Model('pr')\n"
                    "    x = m.state('x', 1.0)\n    k = m.parameter('k', 2.0)\n    m.ode(x, -k * x)\n"
                    "    m.output('y', x)\n    return m\n"),
    "underscore_name.py": "import lpre_sym as ls\ndef build(**params):\n    return ls.Model('_hidden')\n",
    "newline_name.py": "import lpre_sym as ls\ndef build(**params):\n    return ls.Model('nl\\n')\n",
    "long_name.py": "import lpre_sym as ls\ndef build(**params):\n    return ls.Model('a' * 10000)\n",
}


_DIR = {}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("model_files")
    _DIR["d"] = d
    for name, text in _FILES.items():
        (d / name).write_text(text)
    (d / "binary.py").write_bytes(bytes(range(256)) * 4)
    (d / "nul.py").write_bytes(b"def build():\x00\n")
    (d / "latin1.py").write_bytes(b"# \xe9\xe8 not utf-8\ndef build():\n    pass\n")
    (d / "a_dir.py").mkdir()
    unreadable = d / "unreadable.py"
    unreadable.write_text(_FILES["printing.py"])
    unreadable.chmod(0)
    yield d
    unreadable.chmod(0o644)


def F(name):
    """An API row's path to a model file of the fixture (called when the row runs)."""
    return str(_DIR["d"] / name)


def P(name):
    """A CLI row's path to a model file of the fixture (resolved when the row runs)."""
    return ("FILE", name)


def _resolve(arg, d):
    if isinstance(arg, tuple) and len(arg) == 2 and arg[0] == "FILE":
        return str(d / arg[1])
    return arg


# -- the API table ----------------------------------------------------------------------------
# (id, call, expected error class or WORKS, words the message must contain)

API = [
    # simulate
    ("simulate h=1j", lambda: ls.simulate(M, 1.0, h=1j), SpecError, ["`h`", "1j"]),
    ("simulate h='abc'", lambda: ls.simulate(M, 1.0, h="abc"), SpecError, ["`h`", "'abc'"]),
    ("simulate h=None", lambda: ls.simulate(M, 1.0, h=None), SpecError, ["`h`", "positive"]),
    ("simulate h=[1e-3]", lambda: ls.simulate(M, 1.0, h=[1e-3]), SpecError, ["`h`"]),
    ("simulate h=-1", lambda: ls.simulate(M, 1.0, h=-1.0), SpecError, ["`h`", "positive"]),
    ("simulate h=nan", lambda: ls.simulate(M, 1.0, h=math.nan), SpecError, ["`h`", "nan"]),
    ("simulate h=inf", lambda: ls.simulate(M, 1.0, h=math.inf), SpecError, ["`h`", "finite"]),
    ("simulate h=symbol", lambda: ls.simulate(M, 1.0, h=Q), SpecError, ["`h`", "symbol"]),
    ("simulate t_end=None", lambda: ls.simulate(M, None), SpecError, ["`t_end`"]),
    ("simulate t_end=1j", lambda: ls.simulate(M, 1j), SpecError, ["`t_end`"]),
    ("simulate t_end='1'", lambda: ls.simulate(M, "1"), SpecError, ["`t_end`"]),
    ("simulate t_end before t0", lambda: ls.simulate(M, -1.0), SpecError, ["`t_end`", "t0"]),
    ("simulate t0='abc'", lambda: ls.simulate(M, 1.0, t0="abc"), SpecError, ["`t0`"]),
    ("simulate rtol='abc'", lambda: ls.simulate(M0, 1.0, method="cvodes", rtol="abc"), SpecError, ["`rtol`"]),
    ("simulate atol=-1", lambda: ls.simulate(M0, 1.0, method="cvodes", atol=-1), SpecError, ["`atol`"]),
    ("simulate max_steps=2.5", lambda: ls.simulate(M0, 1.0, method="merson-adaptive", max_steps=2.5),
     SpecError, ["`max_steps`", "integer"]),
    ("simulate h_min='abc'", lambda: ls.simulate(M0, 1.0, method="merson-adaptive", h_min="abc"),
     SpecError, ["`h_min`"]),
    ("simulate newton_iters='abc'", lambda: ls.simulate(M, 1.0, newton_iters="abc"), SpecError, ["`newton_iters`"]),
    ("simulate newton_tol=0", lambda: ls.simulate(M, 1.0, newton_tol=0.0), SpecError, ["`newton_tol`"]),
    ("simulate f_max='x'", lambda: ls.simulate(M, 1.0, delays="pade:2", f_max="x"), SpecError, ["`f_max`"]),
    ("simulate t_out='abc'", lambda: ls.simulate(M, 1.0, t_out="abc"), SpecError, ["`t_out`"]),
    ("simulate jit='abc'", lambda: ls.simulate(M, 1.0, jit="abc"), SpecError, ["`jit`", "True or False"]),
    ("simulate warn=None", lambda: ls.simulate(M, 1.0, warn=None), SpecError, ["`warn`"]),
    ("simulate inputs=[1]", lambda: ls.simulate(M, 1.0, inputs=[1.0]), ModelError, ["`inputs`", "dict"]),
    ("simulate inputs u='abc'", lambda: ls.simulate(M, 1.0, inputs={"u": "abc"}), ModelError, ["'u'", "'abc'"]),
    ("simulate inputs u=symbol", lambda: ls.simulate(M, 1.0, inputs={"u": Q}), ModelError, ["'u'", "symbol"]),
    ("simulate inputs u=np.float64", lambda: ls.simulate(M0, 0.01, inputs={"u": np.float64(2.0)}), WORKS, []),
    ("simulate inputs u=callable", lambda: ls.simulate(M0, 0.01, inputs={"u": lambda t: 1 + 0 * t}), WORKS, []),
    ("simulate inputs u=None", lambda: ls.simulate(M, 1.0, inputs={"u": None}), ModelError, ["'u'"]),
    ("simulate inputs unknown", lambda: ls.simulate(M, 1.0, inputs={"v": 1.0}), ModelError, ["'v'"]),
    ("simulate start x=None", lambda: ls.simulate(M, 1.0, start={"x": None}), ModelError, ["'x'", "start"]),
    ("simulate start x='abc'", lambda: ls.simulate(M, 1.0, start={"x": "abc"}), ModelError, ["'x'"]),
    ("simulate start=[1]", lambda: ls.simulate(M, 1.0, start=[1.0]), ModelError, ["start"]),
    ("simulate start unknown", lambda: ls.simulate(M, 1.0, start={"q": 1.0}), ModelError, ["'q'"]),
    ("simulate method=None", lambda: ls.simulate(M, 1.0, method=None), SpecError, ["method", "None"]),
    ("simulate method='rk9'", lambda: ls.simulate(M, 1.0, method="rk9"), SpecError, ["'rk9'"]),
    ("simulate model=None", lambda: ls.simulate(None, 1.0), ModelError, ["Model", "NoneType"]),
    ("simulate h=np.float32", lambda: ls.simulate(M0, 0.01, h=np.float32(1e-3)), WORKS, []),
    ("simulate newton_iters=4.0", lambda: ls.simulate(M0, 0.01, newton_iters=4.0), WORKS, []),
    # steady_state
    ("steady tol=[1]", lambda: ls.steady_state(M, tol=[1]), ModelError, ["tol"]),
    ("steady tol=-1", lambda: ls.steady_state(M, tol=-1.0), ModelError, ["tol"]),
    ("steady max_iter=2.5", lambda: ls.steady_state(M, max_iter=2.5), ModelError, ["max_iter"]),
    ("steady max_iter='abc'", lambda: ls.steady_state(M, max_iter="abc"), ModelError, ["max_iter"]),
    ("steady inputs u='abc'", lambda: ls.steady_state(M, inputs={"u": "abc"}), ModelError, ["'u'", "'abc'"]),
    ("steady inputs u=symbol", lambda: ls.steady_state(M, inputs={"u": Q}), ModelError, ["'u'", "symbol"]),
    ("steady inputs=[1]", lambda: ls.steady_state(M, inputs=[1]), ModelError, ["`inputs`"]),
    ("steady guess x=None", lambda: ls.steady_state(M, guess={"x": None}), ModelError, ["'x'"]),
    ("steady guess='x'", lambda: ls.steady_state(M, guess="x"), ModelError, ["`guess`"]),
    ("steady model=None", lambda: ls.steady_state(None), ModelError, ["`model`", "NoneType"]),
    ("steady max_iter=50.0", lambda: ls.steady_state(M, max_iter=50.0), WORKS, []),
    # linearize
    ("linearize op='abc'", lambda: ls.linearize(M0, op="abc"), ModelError, ["op"]),
    ("linearize op x='abc'", lambda: ls.linearize(M0, op={"x": "abc"}), ModelError, ["op['x']", "'abc'"]),
    ("linearize inputs u='abc'", lambda: ls.linearize(M0, inputs={"u": "abc"}), ModelError, ["'u'"]),
    ("linearize model=None", lambda: ls.linearize(None), ModelError, ["`model`"]),
    ("linearize with delays", lambda: ls.linearize(M), DelayError, ["'lag'", "approximate"]),
    # exact_spectrum / stability
    ("exact f_max='x'", lambda: ls.exact_spectrum(M, f_max="x"), SpecError, ["`f_max`"]),
    ("exact f_max=nan", lambda: ls.exact_spectrum(M, f_max=math.nan), SpecError, ["`f_max`"]),
    ("exact f_max=-1", lambda: ls.exact_spectrum(M, f_max=-1), SpecError, ["`f_max`"]),
    ("exact re_min=1j", lambda: ls.exact_spectrum(M, re_min=1j), SpecError, ["`re_min`"]),
    ("exact re_max='abc'", lambda: ls.exact_spectrum(M, re_max="abc"), SpecError, ["`re_max`"]),
    ("exact tol=[1]", lambda: ls.exact_spectrum(M, tol=[1]), SpecError, ["`tol`"]),
    ("exact max_points=2.5", lambda: ls.exact_spectrum(M, max_points=2.5), SpecError, ["`max_points`"]),
    ("exact max_points='abc'", lambda: ls.exact_spectrum(M, max_points="abc"), SpecError, ["`max_points`"]),
    ("exact op='abc'", lambda: ls.exact_spectrum(M, op="abc"), ModelError, ["op"]),
    ("exact model=None", lambda: ls.exact_spectrum(None), ModelError, ["`model`"]),
    ("stability margin='abc'", lambda: ls.stability(M, margin="abc"), SpecError, ["`margin`"]),
    ("stability margin=nan", lambda: ls.stability(M, margin=math.nan), SpecError, ["`margin`"]),
    ("stability tol='abc'", lambda: ls.stability(M, tol="abc"), SpecError, ["`tol`"]),
    ("stability max_points=-1", lambda: ls.stability(M, max_points=-1), SpecError, ["`max_points`"]),
    ("stability max_points='x'", lambda: ls.stability(M, max_points="x"), SpecError, ["`max_points`"]),
    # modes, freqresp, margins
    ("modes f_max='x'", lambda: ls.modes(EIG, f_max="x"), SpecError, ["`f_max`"]),
    ("modes f_max=nan", lambda: ls.modes(EIG, f_max=math.nan), SpecError, ["`f_max`"]),
    ("modes eigs='abc'", lambda: ls.modes("abc"), SpecError, ["`lin_or_eigs`"]),
    ("modes eigs=[nan]", lambda: ls.modes([math.nan]), SpecError, ["eigenvalue", "finite"]),
    ("modes match_tol='abc'", lambda: ls.modes(EIG, match_tol="abc"), SpecError, ["`match_tol`"]),
    ("modes re_min=1j", lambda: ls.modes(EIG, re_min=1j), SpecError, ["`re_min`"]),
    ("freqresp freqs='abc'", lambda: ls.freqresp(M, "u", "y", "abc"), SpecError, ["`freqs_hz`"]),
    ("freqresp freqs=[nan]", lambda: ls.freqresp(M, "u", "y", [math.nan]), SpecError, ["freqs_hz"]),
    ("freqresp input unknown", lambda: ls.freqresp(M, "v", "y", [1.0]), ModelError, ["'v'"]),
    ("freqresp output=3", lambda: ls.freqresp(M, "u", 3, [1.0]), ModelError, ["3"]),
    ("freqresp approx='abc'", lambda: ls.freqresp(M, "u", "y", [1.0], approx="abc"), SpecError, ["'abc'"]),
    ("margins f_max='x'", lambda: ls.margins(M, "u", "y", f_max="x"), SpecError, ["`f_max`"]),
    ("margins f_min=-1", lambda: ls.margins(M, "u", "y", f_min=-1), SpecError, ["`f_min`"]),
    ("margins points_per_decade=2.5", lambda: ls.margins(M, "u", "y", points_per_decade=2.5), SpecError,
     ["`points_per_decade`"]),
    ("margins points_per_decade='abc'", lambda: ls.margins(M, "u", "y", points_per_decade="abc"), SpecError,
     ["`points_per_decade`"]),
    ("margins xtol='abc'", lambda: ls.margins(M, "u", "y", xtol="abc"), SpecError, ["`xtol`"]),
    ("margins u=None", lambda: ls.margins(M, None, "y"), ModelError, ["None", "input"]),
    ("margins model=None", lambda: ls.margins(None, "u", "y"), ModelError, ["Model"]),
    # sweep
    ("sweep chunk_size=nan", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, chunk_size=math.nan), SpecError,
     ["`chunk_size`"]),
    ("sweep chunk_size='abc'", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, chunk_size="abc"), SpecError,
     ["`chunk_size`"]),
    ("sweep chunk_size=0", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, chunk_size=0), SpecError, ["`chunk_size`"]),
    ("sweep f_max='x'", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, f_max="x"), SpecError, ["`f_max`"]),
    ("sweep tol=[1]", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, tol=[1]), ModelError, ["tol"]),
    ("sweep max_iter=2.5", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, max_iter=2.5), ModelError, ["max_iter"]),
    ("sweep n_threads='abc'", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, n_threads="abc"), SpecError,
     ["`n_threads`"]),
    ("sweep progress='abc'", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, progress="abc"), SpecError, ["`progress`"]),
    ("sweep on_error='skip'", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, on_error="skip"), SpecError, ["on_error"]),
    ("sweep values 'abc'", lambda: ls.sweep(M0, {"T": "abc"}), ModelError, ["'T'"]),
    ("sweep values ['abc', 1]", lambda: ls.sweep(M0, {"T": ["abc", 1]}), ModelError, ["'T'"]),
    ("sweep values [nan]", lambda: ls.sweep(M0, {"T": [math.nan]}), ModelError, ["'T'", "nan"]),
    ("sweep unknown name", lambda: ls.sweep(M0, {"Q": [1.0]}), ModelError, ["'Q'"]),
    ("sweep grid=list", lambda: ls.sweep(M0, [1, 2]), ModelError, ["grid"]),
    ("sweep inputs u='abc'", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, inputs={"u": "abc"}), ModelError, ["'u'"]),
    ("sweep delays='abc'", lambda: ls.sweep(M, {"T": [0.1, 0.2]}, delays="abc"), SpecError, ["'abc'"]),
    ("sweep model=None", lambda: ls.sweep(None, {"T": [0.1]}), ArgumentTypeError, ["model"]),
    ("sweep grid and points", lambda: ls.sweep(M0, {"T": [1.0]}, points=[[1.0]], names=["T"]),
     ArgumentTypeError, ["not both"]),
    ("sweep chunk_size=np.int64", lambda: ls.sweep(M0, {"T": [0.1, 0.2]}, chunk_size=np.int64(1)), WORKS, []),
    # approximate / approximant
    ("approximate scheme=None", lambda: ls.approximate(M, None), SpecError, ["scheme", "None"]),
    ("approximate scheme=3", lambda: ls.approximate(M, 3), SpecError, ["3"]),
    ("approximate f_max='x'", lambda: ls.approximate(M, "auto", f_max="x"), SpecError, ["`f_max`"]),
    ("approximate phase_tol='abc'", lambda: ls.approximate(M, "auto", phase_tol="abc"), SpecError,
     ["`phase_tol`"]),
    ("approximate amp_tol=-1", lambda: ls.approximate(M, "auto", amp_tol=-1), SpecError, ["`amp_tol`"]),
    ("approximate max_states=2.5", lambda: ls.approximate(M, "auto", max_states=2.5), SpecError, ["max_states"]),
    ("approximate dict without the delay", lambda: ls.approximate(M, {"x": "pade:2"}), LpreError, ["'d'"]),
    ("approximate model=None", lambda: ls.approximate(None, "pade:2"), ModelError, ["`model`"]),
    ("approximant None", lambda: ls.approximant(None), SpecError, ["None"]),
    ("approximant 3", lambda: ls.approximant(3), SpecError, ["3"]),
    ("approximant 'pade:x'", lambda: ls.approximant("pade:x"), SpecError, ["'pade:x'"]),
    ("approximant response('abc')", lambda: ls.approximant("pade:2").response("abc"), SpecError, ["`wt`"]),
    ("approximant errors('abc')", lambda: ls.approximant("pade:2").errors("abc"), SpecError, ["`wt_max`"]),
    # step_advice, method, stiffness
    ("step_advice eigenvalues='abc'", lambda: ls.step_advice("abc"), SpecError, ["`eigenvalues`"]),
    ("step_advice eigenvalues=[nan]", lambda: ls.step_advice([math.nan]), SpecError, ["`eigenvalues`"]),
    ("step_advice tol=[1]", lambda: ls.step_advice([-1.0], tol=[1]), SpecError, ["`tol`"]),
    ("step_advice damping_tol='x'", lambda: ls.step_advice([-1.0], damping_tol="x"), SpecError,
     ["`damping_tol`"]),
    ("step_advice method=None", lambda: ls.step_advice([-1.0], method=None), SpecError, ["method"]),
    ("step_advice n_scan=2.5", lambda: ls.step_advice([-1.0], n_scan=2.5), SpecError, ["`n_scan`"]),
    ("step_advice n_scan='abc'", lambda: ls.step_advice([-1.0], n_scan="abc"), SpecError, ["`n_scan`"]),
    ("method None", lambda: ls.method(None), SpecError, ["method"]),
    ("stiffness 'abc'", lambda: ls.stiffness("abc"), SpecError, ["`eigenvalues`"]),
    # codegen / fmu
    ("codegen h='abc'", lambda: ls.codegen(M0, _tmp(), h="abc"), SpecError, ["`h`"]),
    ("codegen h=1j", lambda: ls.codegen(M0, _tmp(), h=1j), SpecError, ["`h`"]),
    ("codegen directory=None", lambda: ls.codegen(M0, None), ArgumentTypeError, ["`directory`"]),
    ("codegen directory=3", lambda: ls.codegen(M0, 3), ArgumentTypeError, ["`directory`"]),
    ("codegen newton_iters='abc'", lambda: ls.codegen(M0, _tmp(), newton_iters="abc"), SpecError,
     ["`newton_iters`"]),
    ("codegen name with newline", lambda: ls.codegen(M0, _tmp(), name="m\n"), ModelError, ["model name"]),
    ("codegen name '_x'", lambda: ls.codegen(M0, _tmp(), name="_x"), ModelError, ["'_x'"]),
    ("codegen name 10^4 chars", lambda: ls.codegen(M0, _tmp(), name="a" * 10_000), ModelError,
     ["10000 characters"]),
    ("codegen real='abc'", lambda: ls.codegen(M0, _tmp(), real="abc"), SpecError, ["real"]),
    ("codegen model=None", lambda: ls.codegen(None, _tmp()), ArgumentTypeError, ["Model"]),
    ("codegen delays not given", lambda: ls.codegen(M, _tmp()), DelayError, ["delays="]),
    ("fmu h='abc'", lambda: ls.fmu(M0, os.path.join(_tmp(), "x.fmu"), h="abc"), SpecError, ["`h`"]),
    ("fmu kind='abc'", lambda: ls.fmu(M0, os.path.join(_tmp(), "x.fmu"), kind="abc"), SpecError, ["kind"]),
    ("fmu path=None", lambda: ls.fmu(M0, None), ArgumentTypeError, ["`path`"]),
    ("fmu f_max='x'", lambda: ls.fmu(M, os.path.join(_tmp(), "x.fmu"), kind="me", delays="pade:2", f_max="x"),
     SpecError, ["`f_max`"]),
    ("fmu name with newline", lambda: ls.fmu(M0, os.path.join(_tmp(), "x.fmu"), name="m\n"), ModelError,
     ["model name"]),
    # the Model DSL: values
    ("parameter value 'abc'", lambda: _fresh().parameter("k", "abc"), ModelError, ["'k'", "'abc'"]),
    ("parameter value None", lambda: _fresh().parameter("k", None), ModelError, ["'k'"]),
    ("parameter value 1j", lambda: _fresh().parameter("k", 1j), ModelError, ["'k'"]),
    ("parameter value [1]", lambda: _fresh().parameter("k", [1.0]), ModelError, ["'k'"]),
    ("parameter value nan", lambda: _fresh().parameter("k", math.nan), ModelError, ["'k'", "nan"]),
    ("parameter value symbol", lambda: _fresh().parameter("k", Q), ModelError, ["'k'", "symbol", "number"]),
    ("parameter value MX symbol", lambda: _fresh().parameter("k", ca.MX.sym("r")), ModelError, ["'k'", "symbol"]),
    ("parameter value DM [1,2]", lambda: _fresh().parameter("k", ca.DM([1, 2])), ModelError, ["'k'", "scalar"]),
    ("parameter value SX constant", lambda: _fresh().parameter("k", ca.SX(2.0)), WORKS, []),
    ("parameter value np.float32", lambda: _fresh().parameter("k", np.float32(2.0)), WORKS, []),
    ("state start 'abc'", lambda: _fresh().state("x", "abc"), ModelError, ["'x'", "start"]),
    ("state start symbol", lambda: _fresh().state("x", Q), ModelError, ["'x'", "symbol"]),
    ("algebraic start None", lambda: _fresh().algebraic("z", None), ModelError, ["'z'"]),
    ("input value nan", lambda: _fresh().input("u", math.nan), ModelError, ["'u'", "nan"]),
    ("with_parameters symbol", lambda: _lag("wp").with_parameters(T=Q), ModelError, ["'T'", "symbol"]),
    ("with_parameters None", lambda: _lag("wp").with_parameters(T=None), ModelError, ["'T'"]),
    ("set_values unknown", lambda: _lag("sv").set_values(Tx=1.0), ModelError, ["'Tx'"]),
    ("delay tau 'abc'", lambda: (lambda m: m.delay(m["x"], "abc"))(_with_state()), DelayError, ["tau", "'abc'"]),
    ("delay tau None", lambda: (lambda m: m.delay(m["x"], None))(_with_state()), DelayError, ["tau"]),
    ("delay tau 1j", lambda: (lambda m: m.delay(m["x"], 1j))(_with_state()), DelayError, ["tau"]),
    ("delay tau -1", lambda: (lambda m: m.delay(m["x"], -1.0))(_with_state()), DelayError, ["tau", "positive"]),
    ("delay expr 'abc'", lambda: (lambda m: m.delay("abc", 0.1))(_with_state()), ModelError,
     ["delayed expression", "'abc'"]),
    ("limit lo 'abc'", lambda: (lambda m: m.limit(m["x"], "abc"))(_with_state()), ModelError, ["`lo`", "'x'"]),
    ("limit hi 1j", lambda: (lambda m: m.limit(m["x"], 0, 1j))(_with_state()), ModelError, ["`hi`"]),
    ("output expr None", lambda: _fresh().output("y", None), ModelError, ["output 'y'", "None"]),
    ("ode rhs 'abc'", lambda: (lambda m: m.ode(m["x"], "abc"))(_with_state()), ModelError, ["'x'", "'abc'"]),
    # the Model DSL: names
    ("model name with newline", lambda: ls.Model("engine\n"), ModelError, ["model name", "'engine\\n'"]),
    ("model name '_a'", lambda: ls.Model("_a"), ModelError, ["'_a'", "starts with a letter"]),
    ("model name 'a__b'", lambda: ls.Model("a__b"), ModelError, ["'a__b'", "'__'"]),
    ("model name 10^4 chars", lambda: ls.Model("a" * 10_000), ModelError, ["10000 characters", "at most 200"]),
    ("model name 3", lambda: ls.Model(3), ModelError, ["model name", "int"]),
    ("model name 'a.b'", lambda: ls.Model("a.b"), ModelError, ["'a.b'"]),
    ("model copy name '_b'", lambda: M0.copy(name="_b"), ModelError, ["'_b'"]),
    ("model name 200 chars", lambda: ls.Model("a" * 200), WORKS, []),
    ("parameter name with newline", lambda: _fresh().parameter("k\n", 1.0), ModelError, ["'k\\n'"]),
    ("state name with newline", lambda: _fresh().state("x\n", 1.0), ModelError, ["'x\\n'"]),
    ("parameter name 10^4 chars", lambda: _fresh().parameter("k" * 10_000, 1.0), ModelError,
     ["10000 characters"]),
    ("parameter name 3", lambda: _fresh().parameter(3, 1.0), ModelError, ["parameter name 3"]),
    ("component prefix with newline", lambda: _fresh().component("gg\n"), ModelError, ["component", "'gg\\n'"]),
    ("component prefix 3", lambda: _fresh().component(3), ModelError, ["component name 3"]),
    ("delay name with newline", lambda: (lambda m: m.delay(m["x"], 0.1, name="d\n"))(_with_state()), ModelError,
     ["delay name", "'d\\n'"]),
    ("output name with newline", lambda: (lambda m: m.output("y\n", m["x"]))(_with_state()), ModelError,
     ["output name", "'y\\n'"]),
    ("algebraic equation name with newline", lambda: (lambda m: m.alg(m.algebraic("z") - 1, name="e\n"))(
        _fresh()), ModelError, ["'e\\n'"]),
    ("dotted name in a component", lambda: _fresh().component("gg").parameter("p", 1.0), WORKS, []),
    # load_model
    ("load_model None", lambda: ls.load_model(None), ModelFileError, ["load_model", "NoneType"]),
    ("load_model 3", lambda: ls.load_model(3), ModelFileError, ["load_model", "int"]),
    ("load_model unknown bundled", lambda: ls.load_model("lpre_engin"), ModelFileError, ["'lpre_engin'"]),
    ("load_model missing file", lambda: ls.load_model("./no_such_model.py"), ModelFileError,
     ["no_such_model.py", "not found"]),
    ("load_model bad parameter", lambda: ls.load_model("lpre_engine", tau_1=1.0), ModelError, ["'tau_1'"]),
    ("load_model parameter 'abc'", lambda: ls.load_model("gte_turbofan", **{
        next(iter(ls.load_model("gte_turbofan").parameters)): "abc"}), ModelError, ["'abc'"]),
    ("load_model sys.exit('msg')", lambda: ls.load_model(F("exit_msg.py")), ModelFileError,
     ["exit_msg.py", "sys.exit('msg from the model')"]),
    ("load_model sys.exit()", lambda: ls.load_model(F("exit_none.py")), ModelFileError, ["exit_none.py", "sys.exit()"]),
    ("load_model sys.exit(0)", lambda: ls.load_model(F("exit_zero.py")), ModelFileError, ["sys.exit(0)"]),
    ("load_model sys.exit(3)", lambda: ls.load_model(F("exit_three.py")), ModelFileError, ["sys.exit(3)"]),
    ("load_model sys.exit in build", lambda: ls.load_model(F("exit_in_build.py")), ModelFileError,
     ["build()", "sys.exit('from build')"]),
    ("load_model binary file", lambda: ls.load_model(F("binary.py")), ModelFileError,
     ["binary.py", "not a text Python file"]),
    ("load_model NUL byte", lambda: ls.load_model(F("nul.py")), ModelFileError, ["nul.py", "not a text"]),
    ("load_model not utf-8", lambda: ls.load_model(F("latin1.py")), ModelFileError, ["latin1.py", "not a text"]),
    ("load_model directory", lambda: ls.load_model(F("a_dir.py")), ModelFileError, ["a_dir.py", "directory"]),
    ("load_model empty file", lambda: ls.load_model(F("empty.py")), ModelFileError, ["empty.py", "empty"]),
    ("load_model build=3", lambda: ls.load_model(F("not_callable.py")), ModelFileError,
     ["not_callable.py", "build = 3", "not a function"]),
    ("load_model no build", lambda: ls.load_model(F("no_build.py")), ModelFileError, ["no_build.py", "build"]),
    ("load_model raises", lambda: ls.load_model(F("raises.py")), ModelFileError, ["raises.py", "broken on purpose"]),
    ("load_model syntax error", lambda: ls.load_model(F("syntax.py")), ModelFileError, ["syntax.py", "line 1"]),
    ("load_model build returns 3", lambda: ls.load_model(F("returns_int.py")), ModelFileError, ["int"]),
    ("load_model model name '_hidden'", lambda: ls.load_model(F("underscore_name.py")), ModelError, ["'_hidden'"]),
    ("load_model model name with newline", lambda: ls.load_model(F("newline_name.py")), ModelError, ["'nl\\n'"]),
    ("load_model model name 10^4 chars", lambda: ls.load_model(F("long_name.py")), ModelError,
     ["10000 characters"]),
    ("load_model pathlib.Path", lambda: ls.load_model(pathlib.Path(F("printing.py"))), WORKS, []),
    # the shared checks themselves
    ("check_real bool", lambda: check_real(True, "h", positive=True), SpecError, ["`h`", "True"]),
    ("check_int 2.5", lambda: check_int(2.5, "n"), SpecError, ["`n`", "2.5"]),
    ("check_int 3.0", lambda: check_int(3.0, "n"), WORKS, []),
    # sweep executors (issue 17, item 10)
    ("sweep executor=3", lambda: ls.sweep(M0, {"T": [0.1]}, executor=3), ArgumentTypeError, ["`executor`", "int"]),
    ("sweep executor shut down", lambda: ls.sweep(M0, {"T": [0.1]}, executor=_shut_pool()), ls.ExecutorError,
     ["1 of 1 chunk(s)", "shutdown", "partial"]),
    # sizes, foreign operating points, empty models (test_faults_size.py has the timing)
    ("simulate t_end below one step", lambda: ls.simulate(M0, 1e-13, h=1e-3), SpecError, ["t_end - t0", "h ="]),
    ("simulate h=1e-300", lambda: ls.simulate(M0, 1.0, h=1e-300), SpecError, ["1e+300 steps", "larger h"]),
    ("exact f_max=1e7 re_min=-1e7", lambda: ls.exact_spectrum(M, f_max=1e7, re_min=-1e7), SpecError,
     ["f_max", "max_points"]),
    ("exact f_max=1e300", lambda: ls.exact_spectrum(M, f_max=1e300), SpecError, ["f_max", "max_points"]),
    ("exact f_max=1e308 no delay", lambda: ls.exact_spectrum(M0, f_max=1e308), SpecError, ["f_max", "finite"]),
    ("exact op of another model", lambda: ls.exact_spectrum(M, op=ls.steady_state(M.copy("other").with_parameters(
        T=0.2))), ModelError, ["'other'", "'lag'", "steady_state(lag)"]),
    ("stability op of another model", lambda: ls.stability(M, op=ls.steady_state(M.copy("other").with_parameters(
        T=0.2))), ModelError, ["'other'", "steady_state(lag)"]),
    ("exact op of the same model", lambda: ls.exact_spectrum(M, op=ls.steady_state(M)), WORKS, []),
    ("sweep grid 1e8 points", lambda: ls.sweep(M0, {"T": np.linspace(0.1, 1, 10**4), "T2": np.ones(10**4)}),
     SpecError, ["1e+08 points", "max_points"]),
    ("exact_spectrum empty model", lambda: ls.exact_spectrum(ls.Model("void")), WORKS, []),
    ("stability empty model", lambda: ls.stability(ls.Model("void")), WORKS, []),
    ("codegen delay_history='abc'", lambda: ls.codegen(M, _tmp(), delays="exact", delay_history="abc"), SpecError,
     ["delay_history", "'abc'"]),
    ("codegen dense h > tau", lambda: ls.codegen(M, _tmp(), h=0.05, delays="exact", delay_history="dense"),
     DelayError, ["delay 'd'", "h at most the shortest delay"]),
    ("fmu dense model exchange", lambda: ls.fmu(M, os.path.join(_tmp(), "x.fmu"), kind="me", delays="pade:2",
                                                delay_history="dense"), SpecError, ["delay_history", "kind='cs'"]),
    ("fmu delay_history=1", lambda: ls.fmu(M, os.path.join(_tmp(), "x.fmu"), delay_history=1), SpecError,
     ["delay_history"]),
    ("codegen tau_max unknown delay", lambda: ls.codegen(M, _tmp(), h=1e-3, delays="exact", delay_history="dense",
                                                        tau_max={"dd": 1.0}), KeyError, ["'dd'", "did you mean 'd'"]),
    ("codegen tau_max constant delay", lambda: ls.codegen(M, _tmp(), h=1e-3, delays="exact", delay_history="dense",
                                                         tau_max={"d": 1.0}), SpecError, ["no parameter sets", "'d'"]),
    ("codegen tau_max register", lambda: ls.codegen(M, _tmp(), h=1e-3, delays="exact", delay_history="register",
                                                      tau_max={"d": 1.0}),
     SpecError, ["tau_max", "delay_history='dense'"]),
    ("codegen tau_max=[1]", lambda: ls.codegen(M, _tmp(), h=1e-3, delays="exact", delay_history="dense",
                                              tau_max=[1.0]), SpecError, ["`tau_max`", "dict"]),
    ("fmu tau_max model exchange", lambda: ls.fmu(M, os.path.join(_tmp(), "x.fmu"), kind="me", delays="pade:2",
                                                  tau_max={"d": 1.0}), SpecError, ["tau_max", "kind='cs'"]),
    ("exact_spectrum validate='yes'", lambda: ls.exact_spectrum(M, 5.0, validate="yes"), SpecError,
     ["`validate`", "'yes'"]),
    ("steady method='nwton'", lambda: ls.steady_state(M, method="nwton"), ModelError, ["`method`", "'newton'"]),
    ("simulate params unknown", lambda: ls.simulate(M, 0.1, params={"Tx": 1.0}), ModelError,
     ["'Tx'", "parameters: T"]),
    ("simulate params nan", lambda: ls.simulate(M, 0.1, params={"T": math.nan}), ModelError,
     ["'T'", "finite number"]),
    ("simulate params=[1]", lambda: ls.simulate(M, 0.1, params=[1.0]), ModelError, ["params"]),
    ("simulate params same value", lambda: ls.simulate(M, 0.1, h=1e-3, params={"T": 0.1}), WORKS, []),
]


def _shut_pool():
    from concurrent.futures import ThreadPoolExecutor
    ex = ThreadPoolExecutor(1)
    ex.shutdown()
    return ex


def _call(row, d):
    return row[1]()


def _innermost(exc):
    tb = traceback.extract_tb(exc.__traceback__)
    return pathlib.Path(tb[-1].filename).resolve() if tb else None


@pytest.mark.parametrize("row", API, ids=[r[0] for r in API])
def test_api_row(row, files):
    name, _, expected, words = row
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if expected is WORKS:
            _call(row, files)
            return
        with pytest.raises(BaseException) as info:
            _call(row, files)
    exc = info.value
    assert isinstance(exc, LpreError), f"{name}: raw {type(exc).__name__}: {exc}"
    assert isinstance(exc, expected), f"{name}: {type(exc).__name__} is not a {expected.__name__}: {exc}"
    msg = str(exc)
    for w in words:
        assert w in msg, f"{name}: {w!r} not in {msg!r}"
    assert "\n" not in msg, f"{name}: a message of more than one line: {msg!r}"
    for leak in ("Traceback", ".cpp:", "Possible prototypes", "could not convert string to float",
                 "invalid literal for int()", "ufunc"):
        assert leak not in msg, f"{name}: {leak!r} leaks into {msg!r}"
    where = _innermost(exc)
    ours = (PKG, PKG.parent / "models")   # the package and its bundled models
    assert where is not None and any(o in where.parents for o in ours), f"{name}: raised in {where}, not by lpre_sym"


def test_keyboard_interrupt_in_a_model_file_propagates(files):
    with pytest.raises(KeyboardInterrupt):
        ls.load_model(str(files / "interrupt.py"))


@pytest.mark.skipif(os.geteuid() == 0 if hasattr(os, "geteuid") else True,
                    reason="root reads a file without read permission; no permission to simulate here")
def test_unreadable_model_file(files):
    with pytest.raises(ModelFileError, match="unreadable.py.*cannot be read"):
        ls.load_model(str(files / "unreadable.py"))


def test_unreadable_model_file_simulated(files, monkeypatch):
    """Without read permission (simulated, so that it also holds for root)."""
    def deny(self):
        raise PermissionError(13, "Permission denied", str(self))
    monkeypatch.setattr(pathlib.Path, "read_bytes", deny)
    with pytest.raises(ModelFileError, match="printing.py.*cannot be read: Permission denied"):
        ls.load_model(str(files / "printing.py"))


# -- the CLI table ----------------------------------------------------------------------------
# (id, argv, exit code, words the one stderr line must contain)

CLI = [
    ("cli sys.exit('msg')", ["modes", P("exit_msg.py")], 3, ["exit_msg.py", "sys.exit('msg from the model')"]),
    ("cli sys.exit()", ["modes", P("exit_none.py")], 3, ["exit_none.py", "sys.exit()"]),
    ("cli sys.exit(0)", ["modes", P("exit_zero.py"), "--json"], 3, ["exit_zero.py", "sys.exit(0)"]),
    ("cli sys.exit(3)", ["simulate", P("exit_three.py"), "--t-end", "1"], 3, ["exit_three.py", "sys.exit(3)"]),
    ("cli sys.exit in build", ["modes", P("exit_in_build.py")], 3, ["exit_in_build.py", "build()"]),
    ("cli binary file", ["modes", P("binary.py")], 3, ["binary.py", "not a text Python file"]),
    ("cli directory", ["modes", P("a_dir.py")], 3, ["a_dir.py", "directory"]),
    ("cli empty file", ["modes", P("empty.py")], 3, ["empty.py", "empty"]),
    ("cli build=3", ["modes", P("not_callable.py")], 3, ["not_callable.py", "not a function"]),
    ("cli model name '_hidden'", ["modes", P("underscore_name.py")], 3, ["'_hidden'"]),
    ("cli model name with newline", ["modes", P("newline_name.py")], 3, ["model name"]),
    ("cli model name 10^4 chars", ["codegen", P("long_name.py"), "--out", "OUT"], 3, ["10000 characters"]),
    ("cli missing model file", ["modes", "./no_such_model.py"], 3, ["no_such_model.py"]),
    ("cli --param k=abc", ["modes", P("printing.py"), "--param", "k=abc"], 3, ["k=abc"]),
    ("cli --param unknown", ["modes", P("printing.py"), "--param", "kk=1"], 3, ["'kk'"]),
    ("cli --h abc", ["simulate", P("printing.py"), "--t-end", "1", "--h", "abc"], 2, ["--h", "'abc'"]),
    ("cli --h -1", ["simulate", P("printing.py"), "--t-end", "1", "--h", "-1"], 2, ["--h"]),
    ("cli --t-end nan", ["simulate", P("printing.py"), "--t-end", "nan"], 2, ["--t-end"]),
    ("cli --method rk9", ["simulate", P("printing.py"), "--t-end", "1", "--method", "rk9"], 3, ["'rk9'"]),
    ("cli --f-max -1", ["modes", P("printing.py"), "--f-max", "-1"], 2, ["--f-max"]),
    ("cli --input v=1", ["simulate", P("printing.py"), "--t-end", "1", "--input", "v=1"], 3, ["'v'"]),
    ("cli --approx abc", ["modes", "lpre_engine", "--approx", "abc"], 3, ["'abc'"]),
    ("cli sweep --param k=a:b:3", ["sweep", P("printing.py"), "--param", "k=a:b:3"], 3, ["'k=a:b:3'"]),
    ("cli sweep --param unknown", ["sweep", P("printing.py"), "--param", "kk=1:2:2"], 3, ["'kk'"]),
    ("cli codegen --h abc", ["codegen", P("printing.py"), "--out", "OUT", "--h", "abc"], 2, ["--h", "'abc'"]),
    ("cli fmu --kind xx", ["fmu", P("printing.py"), "--out", "OUT", "--kind", "xx"], 3, ["kind", "'xx'"]),
    ("cli cvodes with delays", ["simulate", "lpre_engine", "--t-end", "1", "--h", "1e-3", "--method", "cvodes"], 3,
     ["'lpre_engine'", "--delays"]),
    ("cli --step T not a number", ["simulate", P("printing.py"), "--t-end", "1", "--step", "u=1@x"], 2,
     ["--step"]),
    ("cli --param empty value", ["modes", P("printing.py"), "--param", "k="], 2, ["--param k"]),
    ("cli regions --tol abc", ["regions", P("printing.py"), "--tol", "abc"], 2, ["--tol"]),
    ("cli --h 1e-300", ["simulate", P("printing.py"), "--t-end", "1", "--h", "1e-300"], 3, ["1e+300 steps"]),
    ("cli sweep grid 1e9 points", ["sweep", P("printing.py"), "--param", "k=0:1:1000000000"], 3,
     ["1e+09 points", "--max-points"]),
    ("cli codegen --delay-history abc", ["codegen", P("printing.py"), "--out", "OUT", "--delay-history", "abc"], 2,
     ["--delay-history", "'abc'"]),
]


def _argv(argv, d, tmp):
    out = []
    for a in argv:
        a = _resolve(a, d)
        out.append(str(tmp / "out") if a == "OUT" else a)
    return out


@pytest.mark.parametrize("row", CLI, ids=[r[0] for r in CLI])
def test_cli_row(row, files, tmp_path, capsys):
    name, argv, code, words = row
    rc = cli.main(_argv(argv, files, tmp_path))
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == code, f"{name}: exit {rc}, expected {code}: {err}"
    assert "Traceback" not in err and "Traceback" not in out, err
    assert len(lines) == 1 and lines[0].startswith("lpre-sym: error:"), err
    for w in words:
        assert w in lines[0], f"{name}: {w!r} not in {lines[0]!r}"


def test_cli_keyboard_interrupt_in_build(files, capsys):
    rc = cli.main(["modes", str(files / "interrupt.py")])
    assert rc == 130 and "interrupted" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["modes", "PRINTING", "--json"],
                                  ["simulate", "PRINTING", "--t-end", "0.01", "--h", "1e-3", "--json"],
                                  ["sweep", "PRINTING", "--param", "k=1:2:2", "--json"]],
                         ids=["modes", "simulate", "sweep"])
def test_cli_json_stays_parseable_when_the_model_prints(files, capsys, argv):
    argv = [str(files / "printing.py") if a == "PRINTING" else a for a in argv]
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, err
    doc = json.loads(out)             # stdout holds only the JSON document
    assert isinstance(doc, dict)
    assert "hello from the model file" in err and "building" in err


def test_cli_model_prints_reach_stdout_without_json(files, capsys):
    assert cli.main(["modes", str(files / "printing.py")]) == 0
    assert "hello from the model file" in capsys.readouterr().out


# -- the counts for the README's reliability section -------------------------------------------

def test_counts():
    n_api, n_cli = len(API), len(CLI)
    works = sum(1 for r in API if r[2] is WORKS)
    errors = n_api - works + n_cli
    print(f"\nbad-input table: {n_api + n_cli} rows ({n_api} API, {n_cli} CLI): "
          f"{errors} give a clean lpre_sym error, {works} work")
    assert n_api + n_cli >= 80
    # the README's reliability section quotes these counts: they must be the table's
    readme = (pathlib.Path(__file__).resolve().parent.parent / "README.md").read_text()
    assert (f"{n_api + n_cli} rows ({n_api} API, {n_cli} CLI), of which {errors} must raise" in
            " ".join(readme.split())), "update the counts in README.md's Reliability section"
    assert f"and {works} are valid edge inputs" in " ".join(readme.split())
