"""A delay link's state-space realisation as a cascade of real first- and second-order sections.

Each section has unit gain at z = 0 and is well conditioned in itself (modal
form for a complex pole pair, two scaled lags for a real pair); the sections
are connected in series, lowest poles first, so no expanded high-order
polynomial is ever formed.
"""

from __future__ import annotations

import math
from typing import List

import numpy as np

__all__ = ["cascade", "series"]


def _section(poles: List[complex], zeros: List[complex]):
    """(A, B, C, D) of the unit-DC-gain section prod(1 - z/z_i)/prod(1 - z/p_i)."""
    np_, nz = len(poles), len(zeros)
    # prod(1 - z/q) = prod(-(z - q)/q): W = K * prod(z - z_i)/prod(z - p_i)
    K = (-1.0) ** (nz - np_) * np.prod(poles).real / (np.prod(zeros).real if nz else 1.0)
    K = float(np.real(K))
    if np_ == 1:
        p = poles[0].real
        if nz == 1:
            d, r = K, K * (p - zeros[0].real)
        else:
            d, r = 0.0, K
        b = math.sqrt(abs(r)) if r != 0 else 1.0
        return (np.array([[p]]), np.array([[b]]), np.array([[r / b]]), np.array([[d]]))
    # second order: monic den z^2 + a1 z + a0, strictly proper part beta1 z + beta0
    p1, p2 = poles
    a1 = float(-(p1 + p2).real)
    a0 = float((p1 * p2).real)
    if nz == 2:
        n1 = float(-(zeros[0] + zeros[1]).real)
        n0 = float((zeros[0] * zeros[1]).real)
        d, beta1, beta0 = K, K * (n1 - a1), K * (n0 - a0)
    elif nz == 1:
        d, beta1, beta0 = 0.0, K, -K * zeros[0].real
    else:
        d, beta1, beta0 = 0.0, 0.0, K
    if abs(p1.imag) > 0:
        # modal (real Jordan) form: A is normal, so perfectly conditioned in itself
        sigma, omega = p1.real, abs(p1.imag)
        A = np.array([[sigma, omega], [-omega, sigma]])
        g = (beta0 + sigma * beta1) / omega
        b = math.sqrt(math.hypot(beta1, g)) or 1.0
        B = np.array([[0.0], [b]])
        C = np.array([[g / b, beta1 / b]])
    else:
        # two real poles: two first-order lags in series, coupling scaled to the poles
        q1, q2 = p1.real, p2.real
        s = math.sqrt(abs(q1 * q2)) or 1.0
        A = np.array([[q1, 0.0], [s, q2]])
        g = (beta0 + beta1 * q2) / s
        b = math.sqrt(math.hypot(beta1, g)) or 1.0
        B = np.array([[b], [0.0]])
        C = np.array([[beta1 / b, g / b]])
    return A, B, C, np.array([[d]])


def series(systems):
    """Series connection u -> S1 -> S2 -> ... -> y (block lower-triangular A)."""
    A, B, C, D = systems[0]
    for A2, B2, C2, D2 in systems[1:]:
        n1, n2 = A.shape[0], A2.shape[0]
        A = np.block([[A, np.zeros((n1, n2))], [B2 @ C, A2]])
        B = np.vstack([B, B2 @ D])
        C = np.hstack([D2 @ C, C2])
        D = D2 @ D
    return A, B, C, D


def cascade(poles: np.ndarray, zeros: np.ndarray, gain: float):
    """Split a link into real first/second-order sections and connect them in series."""
    pc = [p for p in poles if p.imag > 0]
    pr = [p for p in poles if p.imag == 0]
    zc = [q for q in zeros if q.imag > 0]
    zr = [q for q in zeros if q.imag == 0]
    sections = [{"poles": [p, p.conjugate()], "zeros": []} for p in pc]
    extra = max(0, len(zc) - len(pc))  # complex zero pairs need second-order homes
    pr = sorted(pr, key=abs)
    for _ in range(extra):
        sections.append({"poles": [pr.pop(0), pr.pop(0)], "zeros": []})
    sections += [{"poles": [p], "zeros": []} for p in pr]

    def place(q, need):
        free = [s for s in sections if len(s["poles"]) - len(s["zeros"]) >= need]
        best = min(free, key=lambda s: abs(abs(s["poles"][0]) - abs(q)))
        best["zeros"].extend([q, q.conjugate()] if need == 2 else [q])

    for q in zc:
        place(q, 2)
    for q in zr:
        place(q, 1)
    sections.sort(key=lambda s: abs(s["poles"][0]))
    systems = [_section(s["poles"], s["zeros"]) for s in sections]
    A, B, C, D = systems[-1]
    systems[-1] = (A, B, C * gain, D * gain)
    return series(systems)
