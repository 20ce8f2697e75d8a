"""Frequencies and logarithmic decrements of eigenvalues, and the least-damped mode of a band.

Paper 1 (the Institute of Technical Mechanics, Dnipro, 2017) writes a root as
λ = −δ f + j 2π f: frequency f in Hz and logarithmic decrement δ.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

__all__ = ["decrements", "band_metrics"]


def decrements(eig) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(eig with near-real roots snapped real, frequency in Hz, decrement δ = −Re λ / f), batched by rows.

    A root with |Im λ| ≤ 1e-12 max(1, max |λ| of its row) is real; a real
    root's decrement is +inf if it decays, −inf if it grows (0 at λ = 0).
    """
    eig = np.atleast_2d(np.asarray(eig, dtype=complex))
    finite = np.isfinite(eig)
    mag = np.where(finite, np.abs(eig), 0.0)
    scale = np.maximum(1.0, mag.max(axis=1, keepdims=True, initial=0.0))
    im = np.where(np.abs(eig.imag) <= 1e-12 * scale, 0.0, eig.imag)
    re = eig.real
    freq = im / (2 * np.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        dec = np.where(freq != 0, -re / np.where(freq != 0, freq, 1.0),
                       np.where(re < 0, np.inf, np.where(re > 0, -np.inf, 0.0)))
    return re + 1j * im, freq, dec


def band_metrics(eig: np.ndarray, f_max: float):
    """(margin, least-damped eigenvalue) per row: the smallest decrement over the modes 0 ≤ f ≤ f_max.

    Ties (e.g. several decaying real roots, δ = +inf) go to the rightmost root.
    """
    eig = np.asarray(eig, dtype=complex)
    N = eig.shape[0]
    if eig.shape[1] == 0:
        return np.full(N, np.nan), np.full(N, np.nan + 1j * np.nan)
    snapped, freq, dec = decrements(eig)
    inband = np.isfinite(eig) & (freq >= 0) & (freq <= f_max)
    dec = np.where(inband, dec, np.nan)
    has = inband.any(axis=1)
    key = np.where(inband, dec, np.inf)
    key_tie = np.where(inband, -eig.real, np.inf)
    order = np.lexsort((key_tie, key), axis=-1)[:, 0]
    rows = np.arange(N)
    margin = np.where(has, dec[rows, order], np.nan)
    least = np.where(has, eig[rows, order], np.nan + 1j * np.nan)
    return margin, least

