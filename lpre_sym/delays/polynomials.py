"""Exact polynomials of an approximant: the Routh–Hurwitz test in Q(π) and certified floating roots.

The approximants' coefficients are exact (rationals and powers of π, from
sympy). Stability is decided on them exactly (:func:`is_hurwitz`); roots are
found in high precision from the same coefficients (:func:`polynomial_roots`),
and only the results are rounded to floats.
"""

from __future__ import annotations

from typing import List

import mpmath
import numpy as np
import sympy

__all__ = ["ascending_floats", "is_hurwitz", "polynomial_roots"]


def ascending_floats(poly: sympy.Poly) -> np.ndarray:
    """Ascending float coefficients of an exact polynomial."""
    coeffs = poly.all_coeffs()[::-1]
    return np.array([float(sympy.N(c, 30)) for c in coeffs], dtype=float)


_PI = sympy.Symbol("_pi_indeterminate")


def is_hurwitz(den: sympy.Poly) -> bool:
    """Exact Routh–Hurwitz test: every root strictly in the open left half-plane.

    ``pi`` is transcendental, so arithmetic in Q(pi) is arithmetic of rational
    functions of an indeterminate: zero tests are exact, and the sign of a
    nonzero element is certified by sympy's numerical evaluation.
    """
    coeffs = [sympy.sympify(c).subs(sympy.pi, _PI) for c in den.all_coeffs()]  # descending
    dom = sympy.QQ.frac_field(_PI)
    c = [dom.from_sympy(ci) for ci in coeffs]
    degree = len(c) - 1
    if degree == 0:
        return True

    def sign(x) -> int:
        if x == dom.zero:
            return 0
        e = dom.to_sympy(x).subs(_PI, sympy.pi)
        pos = e.is_positive
        if pos is None:  # pragma: no cover - sympy could not certify; x != 0 exactly
            val = sympy.N(e, 200)
            return 1 if val > 0 else -1
        return 1 if pos else -1

    s0 = sign(c[0])
    # A necessary condition first: all coefficients of one strict sign.
    if any(sign(ci) != s0 for ci in c):
        return False
    row0 = c[0::2]
    row1 = c[1::2]
    for _ in range(degree - 1):
        if not row1 or row1[0] == dom.zero:
            return False
        piv = row1[0]
        nxt = []
        for j in range(len(row0) - 1):
            b = row1[j + 1] if j + 1 < len(row1) else dom.zero
            nxt.append(row0[j + 1] - row0[0] * b / piv)
        row0, row1 = row1, nxt
        if sign(row0[0]) != s0:
            return False
    return bool(row1) and sign(row1[0]) == s0


def _aberth(coeffs, init, eps, maxiter=40):
    """Aberth–Ehrlich simultaneous iteration (mpmath numbers, descending coeffs);
    None if it has not converged in ``maxiter`` sweeps."""
    n = len(coeffs) - 1
    zs = list(init)
    for _ in range(maxiter):
        worst = 0
        for i in range(n):
            x = zs[i]
            p, dp = coeffs[0], 0
            for a in coeffs[1:]:
                dp = dp * x + p
                p = p * x + a
            if p == 0:
                continue
            ratio = p / dp
            s = mpmath.fsum(1 / (x - zs[j]) for j in range(n) if j != i)
            step = ratio / (1 - ratio * s)
            zs[i] = x - step
            worst = max(worst, abs(step) / max(abs(zs[i]), eps))
        if worst < eps:
            return zs
    return None


def polynomial_roots(poly: sympy.Poly) -> np.ndarray:
    """Roots of an exact polynomial, found in high precision, returned with
    exact conjugate symmetry (real roots real, complex roots in pairs).

    Float roots of the (scaled) float polynomial seed an Aberth iteration run
    at ``30 + degree`` digits on the exact coefficients: Padé denominators of
    degree 40 have float roots wrong in the first digit, so the polishing is
    not optional.
    """
    deg = poly.degree()
    if deg <= 0:
        return np.zeros(0, dtype=complex)
    dps = 30 + deg
    with mpmath.workdps(dps):
        coeffs = [mpmath.mpmathify(sympy.N(c, dps)) for c in poly.all_coeffs()]  # descending
        if deg == 1:
            roots = np.array([complex(-coeffs[1] / coeffs[0])])
        else:
            c = np.array([float(x) for x in coeffs])  # descending
            scale = abs(c[-1] / c[0]) ** (1.0 / deg)
            seed = np.roots(c * scale ** np.arange(deg, -1, -1.0)) * scale  # z = scale*w
            # distinct seeds (with a slight asymmetric spread) for the simultaneous iteration
            init = [mpmath.mpc(x) * (1 + mpmath.mpf(10) ** -6 * mpmath.mpc(0.3 + i, 0.7 * i))
                    for i, x in enumerate(seed)]
            eps = mpmath.mpf(10) ** -25  # far below double precision, far above the noise
            r = _aberth(coeffs, init, eps)
            if r is None:
                # float seeds too poor (ill-conditioned monomial basis, e.g. pade:n, n > 25):
                # seed from the eigenvalues of the companion matrix in high precision
                M = mpmath.matrix(deg, deg)
                for j in range(deg):
                    M[0, j] = -coeffs[j + 1] / coeffs[0]
                for i in range(1, deg):
                    M[i, i - 1] = 1
                r = _aberth(coeffs, list(mpmath.eig(M, left=False, right=False)), eps)
            if r is None:  # pragma: no cover - last resort: mpmath's own solver
                r = mpmath.polyroots(coeffs, maxsteps=2000, extraprec=3 * dps)
            roots = np.array([complex(x) for x in r], dtype=complex)
    paired: List[complex] = []
    tol = 1e-12
    for x in roots:
        if abs(x.imag) <= tol * abs(x):
            paired.append(complex(x.real, 0.0))
        elif x.imag > 0:
            paired.extend([x, x.conjugate()])
    out = np.array(paired, dtype=complex)
    if len(out) != deg:  # pragma: no cover - conjugate classification failed
        out = roots
    return out[np.lexsort((out.imag, np.abs(out)))]
