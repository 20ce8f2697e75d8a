"""Neutral loops with ρ(Σ|E_k|) ≥ 1 decided by the exact condition on the difference operator, against
references not from lpre_sym: numpy roots of the loop polynomial, closed-form spectral radii, brute-force
argument-principle counts of the characteristic quasi-polynomial written here, and a passivity argument."""

import math

import numpy as np
import pytest

import lpre_sym as ls
from lpre_sym.analysis.neutral import difference_operator
from lpre_sym.errors import LpreError
from tests.shared import winding_count as brute_count


def two_delay_loop(k, c1, c2, a=2.0):
    """x' = −a x + z, z = k x + c1 z(t − 0.1) + c2 z(t − 0.2)."""
    m = ls.Model("loop2")
    x, z = m.state("x", 0.0), m.algebraic("z", 0.0)
    m.ode(x, -a * x + z)
    m.alg(z - (k * x + c1 * m.delay(z, 0.1, name="d1") + c2 * m.delay(z, 0.2, name="d2")), name="zdef")
    q = lambda lam: (lam + a) * (1.0 - c1 * np.exp(-0.1 * lam) - c2 * np.exp(-0.2 * lam)) - k
    return m, q


def chain_from_numpy(c1, c2, h=0.1):
    """max Re λ of the zeros of 1 − c1 w − c2 w², w = e^{−λh}: Re λ = −ln|w|/h."""
    w = np.roots([-c2, -c1, 1.0])
    return float(np.max(-np.log(np.abs(w)) / h))


def test_commensurate_chain_from_the_polynomial():
    op = difference_operator([[1.2, -0.5], [1.2, -0.5]], [0.1, 0.2])
    ref = chain_from_numpy(1.2, -0.5)
    assert op.commensurate and op.h == pytest.approx(0.1) and list(op.n) == [1, 2]
    assert op.abscissa == pytest.approx(ref, abs=1e-9)
    assert round(ref, 2) == -3.47                     # the number, from numpy here
    # sup_θ |1.2 e^{iθ1} − 0.5 e^{iθ2}| = 1.7: not strongly stable (Hale), and the sampled value shows it
    assert not op.strongly_stable and op.rho_sampled == pytest.approx(1.7, rel=1e-3)


def test_stable_two_delay_loop_is_certified():
    # ρ(|Ed|) = 1.7 ≥ 1 (refused before); the chain sits at −3.47. With p(w) = 1 − 1.2w + 0.5w², every
    # root with Re ≥ 0 has |λ + 2| ≤ 0.3 / min_{|w|≤1}|p(w)|, and |p| ≥ 0.5 (|w1| − 1)(|w2| − 1) there
    m, q = two_delay_loop(0.3, 1.2, -0.5)
    w = np.abs(np.roots([0.5, -1.2, 1.0]))
    R = 0.3 / (0.5 * np.prod(w - 1.0))
    ref = brute_count(q, 0.0, R, R + 2.0)
    cert = ls.stability(m)
    assert cert.stable == (ref == 0) and cert.stable
    op = cert.details["difference_operator"]
    assert op.abscissa == pytest.approx(chain_from_numpy(1.2, -0.5), abs=1e-9)
    assert "essential chain" in str(cert)
    assert not cert.stable or cert.count == 0


def test_unstable_root_of_a_two_delay_loop_is_found():
    # same loop, k = 0.7: λ = 0 gives x' = (−2 + 0.7/0.3) x, a real root right of the axis
    m, q = two_delay_loop(0.7, 1.2, -0.5)
    w = np.abs(np.roots([0.5, -1.2, 1.0]))
    R = 0.7 / (0.5 * np.prod(w - 1.0))
    ref = brute_count(q, 0.0, R, R + 2.0)
    cert = ls.stability(m)
    assert not cert.stable and cert.count == ref == 1
    assert abs(q(cert.roots[0])) < 1e-8


def loop2x2(E, tau=0.1):
    """x_i' = −3 x_i + z_i, z = x + E z(t − τ) (one delay variable per nonzero entry of E)."""
    m = ls.Model("loop2x2")
    xs = [m.state(f"x{i}", 0.0) for i in range(2)]
    zs = [m.algebraic(f"z{i}", 0.0) for i in range(2)]
    for i in range(2):
        m.ode(xs[i], -3.0 * xs[i] + zs[i])
    for i in range(2):
        rhs = xs[i] + sum(E[i][j] * m.delay(zs[j], tau, name=f"d{i}{j}") for j in range(2) if E[i][j])
        m.alg(zs[i] - rhs, name=f"zdef{i}")
    return m


def rotation_loop(rho, rho_abs):
    """E = [[a, s], [−s, a]]: eigenvalues a ± is, ρ(E) = √(a² + s²), ρ(|E|) = a + s (a, s > 0)."""
    a, s = sorted(np.roots([1.0, -rho_abs, (rho_abs ** 2 - rho ** 2) / 2]).real)
    return [[a, s], [-s, a]]


def test_loop_with_rho_087_and_abs_rho_11_is_certified():
    E = rotation_loop(0.87, 1.1)
    assert max(abs(np.linalg.eigvals(E))) == pytest.approx(0.87)
    assert max(abs(np.linalg.eigvals(np.abs(E)))) == pytest.approx(1.1)
    # z = (1 − E e^{−λτ})^{-1} x, x' = −3x + z: det((λ + 2)I − (λ + 3) e^{−λτ} E) = 0, one scalar
    # equation per eigenvalue ν of E; for Re λ ≥ 0, |λ + 2| ≤ 0.87 |λ + 3| bounds λ to |λ| < 8
    ref = 0
    for nu in np.linalg.eigvals(E):
        ref += brute_count(lambda lam: lam + 2.0 - (lam + 3.0) * nu * np.exp(-0.1 * lam), 0.0, 8.0, 8.0)
    cert = ls.stability(loop2x2(E))
    assert cert.stable == (ref == 0) and cert.stable
    op = cert.details["difference_operator"]
    assert op.strongly_stable and op.abscissa == pytest.approx(math.log(0.87) / 0.1, abs=1e-9)


def near_critical(e):
    """x' = −x + 0.5 z, z = −x + e z(t − 0.1)."""
    m = ls.Model("nearcrit")
    x, z = m.state("x", 0.0), m.algebraic("z", 0.0)
    m.ode(x, -x + 0.5 * z)
    m.alg(z - (-x + e * m.delay(z, 0.1, name="dz")), name="zdef")
    return m


def test_near_critical_loop():
    # (λ + 1)(1 − e w) + 0.5 = 0, w = e^{−λτ}. Re λ ≥ 0 ⇒ |w| ≤ 1 ⇒ Re(1 − e w) > 0 ⇒ Re 1/(1 − e w) > 0
    # ⇒ Re λ + 1 = Re(−0.5/(1 − e w)) < 0: no root there, for every 0 < e < 1 (the reference).
    e = 0.999999
    cert = ls.stability(near_critical(e), max_points=2_000_000)
    assert cert.stable and cert.kind == "neutral"
    assert cert.details["rho_neutral"] == pytest.approx(e, rel=1e-9)
    with pytest.raises(LpreError) as info:                # the default budget is refused before the count
        ls.stability(near_critical(e))
    assert "max_points" in str(info.value)


@pytest.mark.parametrize("case", ["scalar", "two_delay", "rotation"])
def test_unstable_difference_operator_is_never_stable(case):
    if case == "scalar":
        m = near_critical(1.05)
        chain = math.log(1.05) / 0.1
    elif case == "two_delay":
        m, _ = two_delay_loop(0.1, 1.6, -0.5)             # 1 − 1.6w + 0.5w²: |w| = 0.85 < 1
        chain = chain_from_numpy(1.6, -0.5)
    else:
        m = loop2x2(rotation_loop(1.1, 1.3))
        chain = math.log(1.1) / 0.1
    assert chain > 0
    cert = ls.stability(m)
    assert not cert.stable and not cert.complete
    op = cert.details["difference_operator"]
    assert op.abscissa == pytest.approx(chain, abs=1e-9)
    assert "UNSTABLE" in str(cert)


def test_incommensurate_strongly_stable_loop_is_certified():
    # rows delayed by 0.1 and 0.1·√2 (rationally independent): Hale's strong stability on the torus.
    # Reference: det((λ + 2)I − (λ + 3) D(λ) E) = 0, D = diag(e^{−λτ1}, e^{−λτ2}); on Re λ ≥ 0 |d_i| ≤ 1, so a
    # root has |λ + 2| ≤ k |λ + 3| with k = the sup of ρ(D E) over the torus (max principle: log ρ is
    # plurisubharmonic), sampled here on a dense grid; the Apollonius disc that gives is counted by brute force
    E = np.array(rotation_loop(0.87, 1.1))
    t1, t2 = 0.1, 0.1 * math.sqrt(2)
    m = ls.Model("incomm")
    xs = [m.state(f"x{i}", 0.0) for i in range(2)]
    zs = [m.algebraic(f"z{i}", 0.0) for i in range(2)]
    for i in range(2):
        m.ode(xs[i], -3.0 * xs[i] + zs[i])
    for i, tau in enumerate((t1, t2)):
        m.alg(zs[i] - (xs[i] + sum(E[i][j] * m.delay(zs[j], tau, name=f"d{i}{j}") for j in range(2))),
              name=f"zdef{i}")
    th = np.linspace(0.0, 2 * np.pi, 200)
    d1, d2 = np.meshgrid(np.exp(1j * th), np.exp(1j * th))
    tr, det = E[0, 0] * d1 + E[1, 1] * d2, np.linalg.det(E) * d1 * d2
    disc = np.sqrt(tr ** 2 - 4 * det)
    k = float(np.max(np.maximum(np.abs(tr + disc), np.abs(tr - disc)) / 2))
    assert k < 0.9
    k = 0.9
    centre, radius = (-2 + 3 * k * k) / (1 - k * k), k / (1 - k * k)

    def q(lam):
        e1, e2 = np.exp(-lam * t1), np.exp(-lam * t2)
        a = (lam + 2) - (lam + 3) * e1 * E[0, 0]
        b = -(lam + 3) * e1 * E[0, 1]
        c = -(lam + 3) * e2 * E[1, 0]
        d = (lam + 2) - (lam + 3) * e2 * E[1, 1]
        return a * d - b * c
    ref = brute_count(q, 0.0, centre + radius + 0.5, radius + 0.5)
    cert = ls.stability(m)
    assert cert.stable == (ref == 0) and cert.stable
    op = cert.details["difference_operator"]
    assert not op.commensurate and op.strongly_stable and op.rho_sup < 1
    assert op.rho_sampled == pytest.approx(0.87, rel=1e-6)
