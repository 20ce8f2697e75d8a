"""Linear multistep methods (paper 2's Adams and implicit families) against closed forms."""

import math
import warnings
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg as sl

import lpre_sym as ls
from lpre_sym.core.kernels import consistent_z
from lpre_sym import codegen
from lpre_sym import simulate
from lpre_sym.errors import DelayError, SimulationError, SpecError, StepSizeWarning
from lpre_sym.methods import (LinearMultistep, boundary_along_ray, intervals_along_ray, stability_region, step_advice)

LMM = ("ab2", "ab3", "ab4", "implicit-euler", "trapezoid", "bdf2")


def _roots_reference(alpha, beta, z):
    """Roots of ρ(ζ) − zσ(ζ) with numpy.roots, point by point (independent of the package)."""
    c = np.array(alpha, complex) - z * np.array(beta, complex)
    return np.roots(c[::-1])


def test_registry_and_order_conditions():
    for name in LMM:
        m = ls.method(name)
        assert isinstance(m, LinearMultistep)
        # the order conditions in exact arithmetic, written out here
        a = [Fraction(v) for v in m.exact_alpha]
        b = [Fraction(v) for v in m.exact_beta]
        for q in range(m.order + 1):
            cq = sum(aj * j**q for j, aj in enumerate(a)) - q * sum(bj * j**(q - 1) for j, bj in enumerate(b)
                                                                     if q > 0)
            assert cq == 0
    assert ls.method("ab4").steps == 4 and not ls.method("ab4").implicit
    assert ls.method("bdf2").implicit and ls.method("bdf2").steps == 2
    with pytest.raises(SpecError, match="order condition"):
        LinearMultistep("bad", alpha=[0, -1, 1], beta=[Fraction(-1, 2), Fraction(3, 2), 0], order=3)
    with pytest.raises(SpecError, match="zero-stable"):
        LinearMultistep("unstable", alpha=[-5, 4, 1], beta=[2, 4, 0], order=3)
    with pytest.raises(SpecError, match="alpha\\[k\\] == 1"):
        LinearMultistep("unnormalised", alpha=[-2, 2], beta=[0, 2], order=1)


def test_adams_real_axis_limits_shrink_with_order():
    # closed forms: AB2 -1, AB3 -6/11, AB4 -3/10
    for name, limit in (("ab2", 1.0), ("ab3", 6 / 11), ("ab4", 3 / 10)):
        assert boundary_along_ray(name, -1) == pytest.approx(limit, rel=1e-10)
    # the reference: |ζ| = 1 exactly at z = -limit (ζ = -1 is a root there)
    for name, limit in (("ab2", 1.0), ("ab3", 6 / 11), ("ab4", 3 / 10)):
        m = ls.method(name)
        r = _roots_reference(m.alpha, m.beta, -limit)
        assert np.max(np.abs(r)) == pytest.approx(1.0, abs=1e-9)
        assert np.max(np.abs(_roots_reference(m.alpha, m.beta, -1.01 * limit))) > 1


def test_root_condition_against_numpy_roots_on_a_grid():
    re = np.linspace(-4.5, 5.5, 37)
    im = np.linspace(-3.2, 3.2, 29)
    Z = re[None, :] + 1j * im[:, None]
    for name in LMM:
        m = ls.method(name)
        got = stability_region(name, re, im)
        ref = np.zeros(Z.shape, bool)
        for idx, z in np.ndenumerate(Z):
            r = _roots_reference(m.alpha, m.beta, z)
            deg_drop = abs(m.alpha[-1] - z * m.beta[-1]) < 1e-14
            ref[idx] = (not deg_drop) and np.all(np.abs(r) <= 1 + 1e-9)
        margin = np.zeros(Z.shape, bool)  # points within 1e-6 of |ζ| = 1 may go either way
        for idx, z in np.ndenumerate(Z):
            r = _roots_reference(m.alpha, m.beta, z)
            margin[idx] = np.any(np.abs(np.abs(r) - 1) < 1e-6)
        assert np.array_equal(got[~margin], ref[~margin]), name


def test_implicit_methods_cover_the_left_half_plane_and_much_of_the_right():
    rng = np.random.default_rng(3)
    left = -rng.uniform(0, 50, 400) + 1j * rng.uniform(-50, 50, 400)
    for name in ("implicit-euler", "trapezoid", "bdf2"):
        assert np.all(ls.method(name).stable(left)), name
    ie = ls.method("implicit-euler")
    # R(z) = 1/(1 - z): stable iff |1 - z| >= 1 (closed form), so the whole RHP outside the disc
    pts = rng.uniform(-3, 4, 500) + 1j * rng.uniform(-3, 3, 500)
    far = np.abs(np.abs(1 - pts) - 1) > 1e-9
    assert np.array_equal(ie.stable(pts)[far], (np.abs(1 - pts) >= 1)[far])
    assert ie.stable(3.0) and ie.stable(1 + 1.5j) and not ie.stable(0.5 + 0.2j)
    # BDF2: stable on the positive real axis beyond z = 4 (ζ = -1 there), unstable before
    assert [tuple(round(v, 9) for v in iv) for iv in intervals_along_ray("bdf2", 1)] == [(4.0, math.inf)]
    # trapezoid: exactly the closed left half-plane
    assert ls.method("trapezoid").stable(1e-3j * 7) and not ls.method("trapezoid").stable(1e-6 + 1j)


def test_rk2_predictor_corrector_has_heuns_region_not_the_trapezoids():
    re = np.linspace(-3, 1, 81)
    im = np.linspace(-2.5, 2.5, 61)
    pc = stability_region("rk2-pc", re, im)
    assert np.array_equal(pc, stability_region("heun", re, im))
    # R(z) = 1 + z + z²/2 (closed form) against the trapezoid's whole left half-plane
    Z = re[None, :] + 1j * im[:, None]
    ref = np.abs(1 + Z + Z**2 / 2) <= 1 + 1e-12
    edge = np.abs(np.abs(1 + Z + Z**2 / 2) - 1) < 1e-9
    assert np.array_equal(pc[~edge], ref[~edge])
    assert not pc[(Z.real < -2.5)].any() and stability_region("trapezoid", [-2.9], [0.0]).all()


def test_principal_and_parasitic_roots():
    ab3 = ls.method("ab3")
    assert np.allclose(ab3.parasitic(0.0), 0.0)                      # ρ(ζ) = ζ³ − ζ²
    assert np.allclose(np.sort_complex(ls.method("bdf2").parasitic(0.0)), [1 / 3])
    z = np.array([-0.01, -0.05 + 0.03j, 0.02j])
    for name in LMM:
        m = ls.method(name)
        w = m.distorted(z)
        # the principal root approximates e^z to the method's order: ln ζ_1 - z = O(z^{p+1})
        assert np.all(np.abs(w - z) <= 5 * np.abs(z) ** (m.order + 1)), name
        # and it is a root of ρ(ζ) − zσ(ζ)
        for zi, wi in zip(z, w):
            c = m.alpha - zi * m.beta
            assert abs(np.polyval(c[::-1], np.exp(wi))) < 1e-12


def test_step_advice_for_implicit_and_multistep_methods():
    adv = step_advice([-17.0, -0.9, -10.2 + 10.5j], method="bdf2")
    assert math.isinf(adv.h_stable) and "h_stable   = inf" in str(adv)
    assert 0 < adv.h_accurate < 0.1
    # AB2 on λ = -17: h_stable = 1/17 (real-axis limit 1)
    assert step_advice([-17.0], method="ab2").h_stable == pytest.approx(1 / 17, rel=1e-9)
    # an unstable root inside implicit Euler's region for large h: reported as hidden
    adv = step_advice([0.5, -1.0], method="implicit-euler")
    (lam, iv), = adv.unstable_covered
    assert lam == 0.5 and iv[0][0] == pytest.approx(4.0, rel=1e-9) and math.isinf(iv[0][1])


def _exact_lin(A, x0, t):
    return sl.expm(np.asarray(A) * t) @ np.asarray(x0)


def _osc():
    m = ls.Model("osc")
    x = m.state("x", 1.0)
    v = m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, -4.0 * x - 0.3 * v)
    return m, [[0, 1], [-4, -0.3]]


@pytest.mark.parametrize("name,order", [("ab2", 2), ("ab3", 3), ("ab4", 4), ("implicit-euler", 1),
                                        ("trapezoid", 2), ("bdf2", 2), ("rk2-pc", 2)])
def test_observed_order_by_step_halving(name, order):
    m, A = _osc()
    ref = _exact_lin(A, [1.0, 0.0], 2.0)
    errs = []
    for h in (0.02, 0.01, 0.005):
        r = simulate(m, 2.0, method=name, h=h, warn=False)
        errs.append(np.hypot(r["x"][-1] - ref[0], r["v"][-1] - ref[1]))
    slopes = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(abs(sl_ - order) < 0.2 for sl_ in slopes), slopes


def test_dae_with_implicit_and_adams_methods():
    # x' = -z, 0 = z^3 + z - x^3 - x  =>  z = x, x = e^{-t}
    m = ls.Model("dae")
    x = m.state("x", 1.0)
    z = m.algebraic("z", 0.9)
    m.ode(x, -z)
    m.alg(z**3 + z - x**3 - x)
    for name, order in (("bdf2", 2), ("trapezoid", 2), ("ab3", 3)):
        errs = []
        for h in (0.04, 0.02, 0.01):
            r = simulate(m, 1.0, method=name, h=h, warn=False, newton_iters=6)
            errs.append(abs(r["x"][-1] - math.exp(-1.0)))
            assert np.allclose(r["z"], r["x"], atol=1e-9)
        slopes = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
        assert all(abs(s - order) < 0.25 for s in slopes), (name, slopes)


def test_stiff_system_implicit_methods_at_large_step():
    # λ = -1 and -1000: at h = 0.1, h·λ = -100 is far outside every explicit region
    m = ls.Model("stiff")
    a = m.state("a", 1.0)
    b = m.state("b", 1.0)
    m.ode(a, -a)
    m.ode(b, -1000.0 * (b - a))
    r = simulate(m, 3.0, method="implicit-euler", h=0.1, warn=False)
    assert r["a"][-1] == pytest.approx((1 / 1.1) ** 30, rel=1e-12)   # R(z) = 1/(1 - z), z = -0.1
    assert abs(r["b"][-1] - r["a"][-1]) < 1e-3
    r = simulate(m, 3.0, method="bdf2", h=0.1, warn=False)
    assert r["a"][-1] == pytest.approx(math.exp(-3.0), rel=0.02)
    assert abs(r["b"][-1] - r["a"][-1]) < 1e-3
    for name in ("euler", "rk4", "ab2"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                r = simulate(m, 3.0, method=name, h=0.1)
                assert abs(r["b"][-1]) > 1e6
            except SimulationError:
                pass


def test_implicit_method_hides_a_physically_unstable_root():
    m = ls.Model("grow")
    x = m.state("x", 1.0)
    m.ode(x, 0.5 * x)
    with pytest.warns(StepSizeWarning, match="look stable"):
        r = simulate(m, 50.0, method="implicit-euler", h=5.0)
    # the numerical solution decays as |R(2.5)|^n = (1/1.5)^n (closed form) while e^{0.5 t} grows
    assert abs(r["x"][-1]) == pytest.approx((1 / 1.5) ** 10, rel=1e-12)
    assert ls.method("implicit-euler").stable(2.5)


def _stop_model():
    """x' = u - x with a stop at x = 0.3, which a unit input reaches and a zero input leaves."""
    m = ls.Model("stop")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, u - x)
    m.limit(x, hi=0.3)
    return m


def test_restart_after_a_limit_switch():
    # x' = u - x with x <= 0.3: the stop is reached (restart), the state rests there, and after u
    # drops it leaves the stop (the starter takes that step and the next)
    m = _stop_model()
    step = {"u": lambda t: 1.0 if t < 1.5 else 0.0}      # a Python branch: sampled, not traced
    with pytest.warns(ls.errors.InputSamplingWarning, match="sampled at the stage times"):
        r = simulate(m, 3.0, method="ab3", h=0.01, inputs=step, warn=False)
    assert r.cost["starter_steps"] == 3 * 2          # three starts of k - 1 = 2 RK4 steps each
    assert "3 start(s)" in " ".join(r.notes)
    with pytest.warns(ls.errors.InputSamplingWarning):
        ref = simulate(m, 3.0, method="rk4", h=0.01, inputs=step, warn=False)
    assert np.max(np.abs(r["x"] - ref["x"])) < 1e-3
    assert np.max(r["x"]) == pytest.approx(0.3)
    # without restarts the stop is never left: cost of the restarts in right-hand-side evaluations
    assert r.cost["rhs_evals"] == (r.cost["steps"] - 6) + 6 * 4


def test_bad_uses_are_refused_clearly(tmp_path):
    m = ls.Model("d")
    x = m.state("x", 1.0)
    m.ode(x, -m.delay(x, 0.1, name="lag"))
    with pytest.raises(DelayError, match="delays=SPEC"):
        simulate(m, 1.0, method="ab2", h=0.01)
    r = simulate(m, 1.0, method="ab2", h=0.01, delays="pade:2", warn=False)
    assert np.isfinite(r["x"][-1])
    m2 = ls.Model("p")
    y = m2.state("y", 1.0)
    m2.ode(y, -y)
    # exact delays stay refused in C too, before anything is written
    with pytest.raises(DelayError, match="delays=SPEC"):
        codegen(m, str(tmp_path), method="ab2", h=0.01, delays="exact")
    assert not list(tmp_path.iterdir())
    with pytest.raises(SpecError, match="past"):
        simulate(m2, 1.0, method="bdf2", h=0.01, past={"y": 1.0})
    with pytest.raises(SpecError, match="substeps"):
        simulate(m2, 1.0, method="ab2", h=0.01, substeps={"y": 2})
    with pytest.raises(SpecError, match="multistep"):
        ls.explicit_step("ab2", lambda t, x: -x, 0.0, np.array(1.0), 0.1)


# ---------------------------------------------------------------------------- C code and jit

import ctypes  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
from pathlib import Path  # noqa: E402

import casadi as ca  # noqa: E402
import sympy as sp  # noqa: E402

from lpre_sym import jit_stepper  # noqa: E402
from lpre_sym.errors import LpreWarning  # noqa: E402
from lpre_sym import multistep_stepper  # noqa: E402

CC = shutil.which("gcc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
needs_cc = pytest.mark.skipif(CC is None, reason="gcc not installed")
DP = ctypes.POINTER(ctypes.c_double)


def _gcc(args, cwd):
    r = subprocess.run([CC] + args, cwd=cwd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    return r


def _limited_ode():
    """A driven oscillator with an output and a stop that is reached and left."""
    m = ls.Model("osc_stop")
    x, v = m.state("x", 0.0), m.state("v", 1.0)
    u = m.input("u", 0.2)
    m.ode(x, v)
    m.ode(v, -4.0 * x - 0.3 * v + u + 0.1 * x ** 3)
    m.limit(x, hi=0.35)
    m.output("e", x * x + v * v)
    return m


def _limited_dae():
    m = ls.Model("valve_stop")
    k = m.parameter("k", 3.0)
    x, y = m.state("x", 1.0), m.state("y", 0.2)
    q, r = m.algebraic("q", 0.5), m.algebraic("r", 0.1)
    u = m.input("u", 0.5)
    m.ode(x, -k * q + u)
    m.ode(y, q - y + r)
    m.alg(q ** 3 + q - x, name="flow")
    m.alg(r - ca.sin(q) * y, name="aux")
    m.limit(y, hi=0.25)
    m.output("o", x + y)
    return m


class _CLib:
    """A multistep model's generated C, compiled strictly, driven through its instance API."""

    def __init__(self, m, method, h, tmp, **kw):
        self.files = codegen(m, tmp, method=method, h=h, **kw)
        self.name = Path(self.files["c"]).stem
        _gcc(STRICT + ["-O2", "-fno-math-errno", "-fPIC", "-shared", "-o", "lib.so", self.files["c"], "-lm"], tmp)
        self.lib = ctypes.CDLL(str(Path(tmp) / "lib.so"))
        self.header = Path(self.files["h"]).read_text()
        self.nhist = int(re.search(r"_NHIST (\d+)", self.header).group(1))
        f = lambda n: getattr(self.lib, f"{self.name}_{n}")  # noqa: E731
        f("work_size").restype = ctypes.c_size_t
        self.init, self.run, self.get_history = f("init"), f("instance_run"), f("get_history")
        self.step_fn = f("step")
        self.size = int(f("work_size")())

    def simulate(self, x0, U, p):
        """Rows of U one step each: (X, Z, Y, status, hist after the last step)."""
        s = self.system
        inst = ctypes.create_string_buffer(self.size)
        x0, p_ = (np.ascontiguousarray(v, float) for v in (x0, p))
        U = np.ascontiguousarray(U, float)
        n = U.shape[0]
        X, Z, Y = (np.zeros((n, max(k, 1))) for k in (s.nx, s.nz, s.ny))
        S = np.zeros(n, dtype=np.intc)
        pp = lambda a: a.ctypes.data_as(DP) if a.size else ctypes.cast((ctypes.c_double * 1)(), DP)  # noqa: E731
        assert self.init(inst, pp(x0), pp(U[0]), pp(p_), ctypes.c_double(0.0)) == 0
        self.run(inst, pp(U), s.nu, pp(p_), n, pp(X), pp(Z), pp(Y), S.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
                 None)
        hist = np.zeros(self.nhist)
        self.get_history(inst, pp(hist))
        return X[:, :s.nx], Z[:, :s.nz], Y[:, :s.ny], S, hist


def _python_run(st, x0, z0, U, p):
    """The MultistepStepper's CasADi Function stepped by mapaccum (the reference the C must equal)."""
    n = U.shape[0]
    hist = st.initial_history(x0, z0, U[0], p)
    F = st.step.mapaccum("steps", n, 2)
    X, H, Z, S, Y = F(x0, hist, U.T, p, st.h * np.arange(n).reshape(1, -1))
    s = st.system
    m2 = lambda v, r: np.array(v).reshape(r, n, order="F").T if r else np.zeros((n, 0))  # noqa: E731
    return m2(X, s.nx), m2(Z, s.nz), m2(Y, s.ny), np.array(S).ravel(), np.array(H)[:, -1]


@needs_cc
@pytest.mark.parametrize("make", [_limited_ode, _limited_dae], ids=["ode", "dae"])
@pytest.mark.parametrize("name", LMM)
def test_generated_c_equals_the_python_step(name, make, tmp_path):
    m = make()
    h, n = 0.02, 300
    lib = _CLib(m, name, h, tmp_path)
    s = m.system()
    lib.system = s
    st = multistep_stepper(m, name, h)
    t = h * np.arange(n)
    U = (s.u0[None, :] + 0.8 * np.sin(2.0 * t)[:, None]) if s.nu else np.zeros((n, 0))
    z0 = consistent_z(s, s.x0, s.z0, U[0], s.p0)
    Xc, Zc, Yc, Sc, Hc = lib.simulate(s.x0, U, s.p0)
    Xp, Zp, Yp, Sp, Hp = _python_run(st, s.x0, z0, U, s.p0)
    for c, py in ((Xc, Xp), (Zc, Zp), (Yc, Yp)):
        assert np.max(np.abs(c - py) / (1 + np.abs(py)), initial=0.0) < 1e-12
    assert np.array_equal(Sc, Sp.astype(int))
    assert np.allclose(Hc, Hp, rtol=1e-12, atol=1e-12)
    sl = st.hist_slices
    starts = Hp[sl["starts"]][0]
    assert starts >= (2 if st.steps > 1 else 0)   # the stop was reached: the history restarted
    assert Hc[sl["starter_steps"]][0] == Hp[sl["starter_steps"]][0]
    assert np.any(Xp[:, 0 if make is _limited_ode else 1] == (0.35 if make is _limited_ode else 0.25))
    # the header says what the step is
    assert ls.method(name).label in lib.header
    assert ("starter rk4" in lib.header) == (st.steps > 1)


def _lmm_closed_form(name, A, x0, h, n):
    """States after each of n steps of method `name` on x' = A x, in exact rational arithmetic:
    RK4 steps (R(hA) = I + hA + (hA)²/2 + (hA)³/6 + (hA)⁴/24) while fewer than k points are valid,
    then Σ α_j x_{n+j} = h Σ β_j A x_{n+j} solved for x_{n+k}."""
    lm = ls.method(name)
    k = lm.steps
    Ah = sp.Matrix(A).applyfunc(sp.Rational) * sp.Rational(h)
    I = sp.eye(Ah.shape[0])
    R4 = I + Ah + Ah ** 2 / 2 + Ah ** 3 / 6 + Ah ** 4 / 24
    al = [sp.Rational(v.numerator, v.denominator) for v in lm.exact_alpha]
    be = [sp.Rational(v.numerator, v.denominator) for v in lm.exact_beta]
    lhs_inv = (al[k] * I - be[k] * Ah).inv()
    xs = [sp.Matrix([sp.Rational(v) for v in x0])]
    for i in range(n):
        if len(xs) < k:
            xs.append(R4 * xs[-1])
        else:
            rhs = sp.zeros(Ah.shape[0], 1)
            for j in range(k):
                rhs += -al[j] * xs[-k + j] + be[j] * Ah * xs[-k + j]
            xs.append(lhs_inv * rhs)
    return np.array([[float(v) for v in x] for x in xs[1:]])


@needs_cc
@pytest.mark.parametrize("name", LMM)
def test_generated_c_is_the_method_on_a_linear_system(name, tmp_path):
    # h and the coefficients exactly representable: the reference is exact
    m = ls.Model("lin2")
    x, v = m.state("x", 1.0), m.state("v", 0.0)
    m.ode(x, v)
    m.ode(v, -4.0 * x - 0.5 * v)
    A = [[0, 1], [-4, sp.Rational(-1, 2)]]
    h, n = 0.0625, 60
    lib = _CLib(m, name, h, tmp_path, newton_iters=2)
    lib.system = m.system()
    X, _, _, S, _ = lib.simulate([1.0, 0.0], np.zeros((n, 0)), np.zeros(0))
    ref = _lmm_closed_form(name, A, [1, 0], h, n)
    assert np.max(np.abs(X - ref)) < 1e-13
    assert not S.any()
    # NAME_step keeps no history: one starter (RK4) step from x, or one step of a one-step formula
    xn = np.zeros(2)
    x0 = np.array([1.0, 0.0])
    assert lib.step_fn(x0.ctypes.data_as(DP), None, None, xn.ctypes.data_as(DP)) == 0
    assert np.max(np.abs(xn - ref[0])) < 1e-15
    assert ("one starter step" in lib.header) == (ls.method(name).steps > 1)


@needs_cc
@pytest.mark.parametrize("name", LMM)
def test_simulate_jit_equals_the_python_path(name, tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    m = _limited_dae()
    kw = dict(method=name, h=0.01, warn=False)
    for inputs in (None, {"u": lambda t: 0.5 + 0.3 * np.sin(3 * t)}):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ls.errors.InputSamplingWarning)
            a = simulate(m, 2.0, inputs=inputs, **kw)
            b = simulate(m, 2.0, inputs=inputs, jit=True, **kw)
            c = simulate(m, 2.0, inputs=inputs, jit=True, t_out=np.linspace(0.1, 1.95, 7), **kw)
        assert "jit: compiled step (lpre_sym.codegen)" in b.notes
        for v in ("x", "y", "q", "r", "o"):
            assert np.max(np.abs(a[v] - b[v]) / (1 + np.abs(a[v]))) < 1e-12
            assert np.allclose(c[v], np.interp(c.t, a.t, a[v]), rtol=1e-12, atol=1e-12)
        assert a.cost == b.cost and a.cost["steps"] == 200
        assert [n for n in a.notes if "starter" in n] == [n for n in b.notes if "starter" in n]


@needs_cc
def test_restart_cost_is_counted_in_the_compiled_run(tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    m = _stop_model()
    inputs = {"u": lambda t: 1.0 if t < 1.5 else 0.0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = simulate(m, 3.0, method="ab3", h=0.01, inputs=inputs, jit=True)
    assert r.cost["starter_steps"] == 3 * 2 and "3 start(s)" in " ".join(r.notes)
    assert r.cost["rhs_evals"] == (r.cost["steps"] - 6) + 6 * 4


@needs_cc
@pytest.mark.parametrize("jit", [False, True])
def test_blow_up_is_an_error_with_the_result_so_far(jit, tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    m = ls.Model("blow")
    x = m.state("x", 1.0)
    m.ode(x, x * x)          # x = 1/(1 - t): infinite at t = 1
    with pytest.raises(SimulationError, match="non-finite") as ei:
        simulate(m, 3.0, method="ab2", h=0.05, warn=False, jit=jit)
    part = ei.value.result
    assert part is not None and np.all(np.isfinite(part["x"])) and 1.0 < part.t[-1] < 3.0
    ref = None
    with pytest.raises(SimulationError) as e2:
        simulate(m, 3.0, method="ab2", h=0.05, warn=False, jit=not jit)
    ref = e2.value.result
    assert np.array_equal(part.t, ref.t) and np.allclose(part["x"], ref["x"], rtol=1e-12)


@needs_cc
def test_unconverged_newton_is_flagged_alike_in_c(tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    m = ls.Model("cubic")
    x = m.state("x", 2.0)
    m.ode(x, -10.0 * x ** 3)
    runs = []
    for jit in (False, True):
        with pytest.warns(LpreWarning, match="Newton iterations of implicit Euler|Newton iterations of"):
            runs.append(simulate(m, 0.5, method="implicit-euler", h=0.05, newton_iters=1, warn=False, jit=jit))
    a, b = runs
    assert np.any(a.status == 1) and np.array_equal(a.status, b.status)
    assert np.allclose(a["x"], b["x"], rtol=1e-12)


@needs_cc
@pytest.mark.parametrize("name", ["ab4", "bdf2"])
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_stack_bound_holds_for_the_multistep_step(name, opt, tmp_path):
    m = _limited_dae() if name == "bdf2" else _limited_ode()
    files = codegen(m, tmp_path, method=name, h=0.01)
    nm = Path(files["c"]).stem
    _gcc(STRICT + [opt, "-fno-math-errno", "-fstack-usage", "-c", files["c"], "-o", "m.o"], tmp_path)
    fr = {}
    for line in (tmp_path / "m.su").read_text().strip().splitlines():
        loc, size, kind = line.split("\t")
        assert kind in ("static", "dynamic,bounded"), line
        fr[loc.rsplit(":", 1)[-1]] = int(size)
    f = lambda n: fr.get(f"{nm}_{n}", 0)  # noqa: E731
    bodies = max([v for k, v in fr.items() if "_cs_casadi_f" in k] + [0])
    run = f("advance") + f("lu_solve") + bodies
    init = f("init") + f("call") + bodies
    chains = [f("step") + max(init, f("instance_step") + run), f("simulate") + max(init, f("instance_run") + run),
              f("instance_run_sampled") + run, init]
    bound = int(re.search(rf"#define {nm.upper()}_STACK_BYTES (\d+)", Path(files["h"]).read_text()).group(1))
    assert max(chains) <= bound < 4 * max(chains) + 8192, (fr, bound)


@needs_cc
def test_multistep_c_compiles_with_clang_and_at_o3(tmp_path):
    files = codegen(_limited_dae(), tmp_path, method="trapezoid", h=0.01)
    _gcc(STRICT + ["-O3", "-march=native", "-c", files["c"], "-o", "a.o"], tmp_path)
    if shutil.which("clang"):
        r = subprocess.run(["clang"] + STRICT + ["-O2", "-c", files["c"], "-o", str(tmp_path / "b.o")],
                           capture_output=True, text=True)
        assert r.returncode == 0 and r.stderr == "", r.stderr


@needs_cc
def test_compiled_stepper_names_a_wrong_sized_argument(tmp_path, monkeypatch):
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    js = jit_stepper(multistep_stepper(_limited_ode(), "ab2", 0.01))
    hist0 = js.initial_history()
    with pytest.raises(SpecError, match="`x0` needs 2 values, got 3"):
        js.simulate([0.0, 1.0, 2.0], hist0, np.zeros((5, 1)), [])
    with pytest.raises(SpecError, match="`hist0` needs"):
        js.simulate([0.0, 1.0], hist0[:-1], np.zeros((5, 1)), [])
    X, Z, st = js.simulate([0.0, 1.0], hist0, np.full((5, 1), 0.2), [])
    assert X.shape == (5, 2) and not st.any()


@pytest.mark.parametrize("jit", [False, pytest.param(True, marks=needs_cc)])
def test_implicit_formula_leaving_a_stop_restarts_the_history(jit, tmp_path, monkeypatch):
    # BDF2 takes the derivative at the new point, so its own formula leaves the stop (at x_n the state
    # still rests); the points before belong to the stop, so the history restarts after that step
    monkeypatch.setenv("LPRE_SYM_CACHE", str(tmp_path / "cache"))
    m = _stop_model()
    inputs = {"u": lambda t: 1.0 if t < 1.5 else 0.0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = simulate(m, 3.0, method="bdf2", h=0.01, inputs=inputs, jit=jit)
        ref = simulate(m, 3.0, method="rk4", h=0.01, inputs=inputs)
    assert "3 start(s)" in " ".join(r.notes) and r.cost["starter_steps"] == 3
    k_leave = int(np.argmax((r.t > 1.0) & (r["x"] < 0.3 - 1e-12)))
    assert r["x"][k_leave - 1] == pytest.approx(0.3) and r["x"][k_leave] < 0.3
    # exact solution after the drop at 1.5: 0.3 e^{-(t - 1.5)}; BDF2 is second order
    late = r.t > 1.6
    assert np.max(np.abs(r["x"][late] - 0.3 * np.exp(-(r.t[late] - 1.5)))) < 2e-3
    assert np.max(np.abs(r["x"] - ref["x"])) < 2e-3


def _static():
    """No states, no algebraic variables: outputs of the inputs only (a selector's logic)."""
    m = ls.Model("static_sel")
    a, b = m.input("a", 0.3), m.input("b", 0.7)
    m.output("lo", ca.fmin(a, b))
    m.output("mix", 2.0 * a - b * b)
    return m


@needs_cc
@pytest.mark.parametrize("name", LMM)
def test_model_without_unknowns_steps_in_python_and_c(name, tmp_path):
    """Nothing to solve in an implicit formula: the outputs are those of the inputs, in Python and in C."""
    m = _static()
    s = m.system()
    h, n = 0.01, 40
    t = h * np.arange(1, n + 1)
    res = simulate(m, t_end=h * n, h=h, method=name, inputs={"a": lambda tt: 0.3 + 0.5 * np.sin(3 * tt)})
    a = 0.3 + 0.5 * np.sin(3 * t)
    np.testing.assert_allclose(np.asarray(res["lo"])[1:], np.minimum(a, 0.7), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(res["mix"])[1:], 2 * a - 0.49, rtol=0, atol=1e-15)
    lib = _CLib(m, name, h, tmp_path)
    lib.system = s
    U = np.column_stack([0.3 + 0.5 * np.sin(3 * t), np.full(n, 0.7)])
    _, _, Yc, Sc, _ = lib.simulate(s.x0, U, s.p0)
    _, _, Yp, Sp, _ = _python_run(multistep_stepper(m, name, h), s.x0, s.z0, U, s.p0)
    assert np.array_equal(Yc, Yp) and not Sc.any() and not Sp.any()
