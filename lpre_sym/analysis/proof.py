"""The stability verdict proved in ball arithmetic (python-flint's ``arb``/``acb``).

:func:`lpre_sym.stability` with ``proof=True`` re-does every step of its
argument-principle count with enclosures (balls that contain the exact value
of every operation, rounding included), for the linearisation with the
floating-point Jacobian blocks exactly as CasADi gave them:

* **the bound** (:func:`_proved_region`): the reduced matrices
  A0, F, Ex, Ed are enclosed from the blocks (the index-1 Schur complement
  solved in ``arb_mat``); the entrywise upper bounds of
  |A0 − cI| + |F| N |Ex| (N = Σ_j (Q|Ed|)^j Q, Q = diag(e^{μτ_k}), a finite
  sum for a retarded system, for a neutral one (I − Q|Ed|)⁻¹Q after
  ρ(Q|Ed|) < 1 is proved) are taken, and their spectral radius is bounded
  by the Collatz–Wielandt inequality ρ(P) ≤ max_i (Pv)_i / v_i (any v > 0)
  evaluated in ``arb``. Every root with Re λ ≥ −μ then lies in
  |λ − c| ≤ R (see :mod:`lpre_sym.analysis.certificate`). A loop with
  ρ(Q|Ed|) ≥ 1 whose delays are exactly commensurate in binary floating
  point (τ_k = n_k h as rationals, :func:`_loop_bound`): the loop polynomial
  det(I − diag(z^{n_k})Ed) is proved free of zeros inside a polygon around
  the disc |z| ≤ e^{μh} (winding number 0 by the segment proof below, on the
  nd×nd matrix), and N is the entrywise maximum of the enclosed
  (I − diag(z^{n_k})Ed)⁻¹diag(z^{n_k}) on its sides (maximum principle).
  Incommensurate loops with ρ(Q|Ed|) ≥ 1 are not proved.
* **the count** (:func:`_prove_path`): the boundary of the rectangle
  −μ ≤ Re λ ≤ c + R, 0 ≤ Im λ ≤ w (the left edge exactly on Re λ = −μ) is cut
  into segments; on each, with λ a complex ball covering the segment, the
  full characteristic matrix M(λ) = C0 + λ[I_x] + (delay rows I − E(λ)[e_x e_z e_d])
  is built as an ``acb_mat`` and preconditioned by a floating-point inverse
  Y ≈ M(m)⁻¹ (m the midpoint): if the ball det(Y·M(λ)) lies in the open right
  half-plane, det M has no zero on the segment and its phase moves by less
  than π along it, so the phase change is the principal argument of
  det M(b)/det M(a) (point enclosures at the ends). A segment that fails is
  halved. The upper half's total, enclosed, contains exactly one multiple
  kπ (det M(λ̄) = conj det M(λ), the blocks being real): k roots with
  Re λ > −μ, proved.
* **the roots** (:func:`_enclose_roots`): a small square around each root
  the floating-point search found, strictly right of Re λ = −μ, whose proved
  winding number is the root's multiplicity; the squares' multiplicities
  must add up to the proved count, so every root is in one of them.

Nothing is claimed that was not proved: a segment still straddling zero after
the bisections, a singular block, or a count that disagrees with the roots
found gives ``proved = False`` and the reason.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import require

__all__: list = []

_MAX_DEPTH = 44          # bisections of one contour segment
_ARG_WIDTH = 1.0         # a segment's enclosed phase change must be narrower than this (rad)


def _flint():
    """The python-flint module, or MissingDependencyError naming the extra."""
    return require("flint", "proof", "stability(..., proof=True)")


def _up(x) -> float:
    """A float ≥ |x| for an arb/acb ball x (rounded up by one ulp more)."""
    v = float(x.abs_upper())
    return math.nextafter(v, math.inf) if math.isfinite(v) else math.inf


def _upper_matrix(M, fl) -> np.ndarray:
    """Entrywise floats ≥ |M_ij| of an arb_mat/acb_mat."""
    return np.array([[_up(M[i, j]) for j in range(M.ncols())] for i in range(M.nrows())], dtype=float) \
        if M.nrows() and M.ncols() else np.zeros((M.nrows(), M.ncols()))


def _arb_mat(fl, A):
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return fl.arb_mat(A.shape[0], A.shape[1])
    return fl.arb_mat(A.tolist())


def _rho_upper(fl, P: np.ndarray) -> float:
    """An upper bound on the spectral radius of the nonnegative float matrix P, proved in arb
    (Collatz–Wielandt: ρ(P) ≤ max_i (Pv)_i/v_i for any v > 0)."""
    n = P.shape[0]
    if n == 0 or not np.any(P):
        return 0.0
    alpha = float(np.mean(np.sum(P, axis=1))) + 1e-300
    v = np.ones(n)
    for _ in range(200):
        w = P @ v + alpha * v
        v = w / np.max(w)
    try:
        vals, vecs = np.linalg.eig(P)
        k = int(np.argmax(np.abs(vals)))
        u = np.abs(vecs[:, k].real)
        if np.all(np.isfinite(u)) and np.max(u) > 0:
            cand = [v, u / np.max(u)]
        else:
            cand = [v]
    except np.linalg.LinAlgError:
        cand = [v]
    best = math.inf
    Pa = _arb_mat(fl, P)
    for v0 in cand:
        for floor in (1e-12, 1e-8, 1e-4):
            vv = np.maximum(v0, floor)
            Pv = Pa * _arb_mat(fl, vv[:, None])
            r = max(_up(Pv[i, 0] / fl.arb(float(vv[i]))) for i in range(n))
            best = min(best, r)
    return best


# ---------------------------------------------------------------------------
# (a) the bound
# ---------------------------------------------------------------------------

def _reduced_arb(fl, dl):
    """Enclosures of (A0, F, Ex, Ed) from the float blocks (None, reason when g_z is not proved regular)."""
    s, B = dl.system, dl.blocks
    nx, nz, nd = s.nx, s.nz, s.nd
    top = np.hstack([B["fx"], B["fd"]]) if nd else np.asarray(B["fx"], float)
    X = _arb_mat(fl, np.vstack([top, np.hstack([B["ex"], B["ed"]])]) if nd else top)
    if nz:
        rhs = np.hstack([B["gx"], B["gd"]]) if nd else np.asarray(B["gx"], float)
        try:
            K = _arb_mat(fl, B["gz"]).solve(_arb_mat(fl, rhs))
        except ZeroDivisionError:
            return None, "the algebraic block ∂g/∂z could not be proved regular in ball arithmetic"
        L = _arb_mat(fl, np.vstack([B["fz"], B["ez"]]) if nd else B["fz"])
        X = X - L * K
    n = nx + nd
    ent = [[X[i, j] for j in range(n)] for i in range(n)]
    return ent, ""


def _proved_region(fl, dl, mu: float, c: float, dop=None):
    """Proved rectangle data: dict(R, re_hi, w, empty) for the shift c, or (None, reason)."""
    nx, nd = dl.system.nx, dl.system.nd
    ent, why = _reduced_arb(fl, dl)
    if ent is None:
        return None, why
    n = nx + nd

    def absblock(r0, r1, c0, c1, shift=0.0):
        out = np.zeros((r1 - r0, c1 - c0))
        for i in range(r0, r1):
            for j in range(c0, c1):
                e = ent[i][j] - (shift if i == j else 0.0)
                out[i - r0, j - c0] = _up(e)
        return out

    Aabs = absblock(0, nx, 0, nx, shift=c)
    S = np.zeros((nx, nx))
    rho_n = 0.0
    loop = False
    if nd:
        Fab, Exab, Edab = absblock(0, nx, nx, n), absblock(nx, n, 0, nx), absblock(nx, n, nx, n)
        taus = np.asarray(dl.taus, dtype=float)
        Q = np.array([_up((fl.arb(float(t)) * fl.arb(mu)).exp()) for t in taus])
        P = Q[:, None] * Edab
        P = np.vectorize(lambda v: math.nextafter(v, math.inf) if v > 0 else 0.0)(P) if P.size else P
        rho_n = _rho_upper(fl, P)
        if rho_n >= 1.0:
            Edent = [row[nx:] for row in ent[nx:]]
            Nup, why = _loop_bound(fl, Edent, taus, mu, dop)
            loop = True
            if Nup is None:
                return None, (f"ρ(e^{{μτ}}|Ed|) of the delayed algebraic loop is not proved below 1 (bound "
                              f"{rho_n:.6g}) and the difference operator's bound was not proved: {why}")
        else:
            try:
                Inv = (_arb_mat(fl, np.eye(nd)) - _arb_mat(fl, P)).inv()
            except ZeroDivisionError:
                return None, "I − e^{μτ}|Ed| could not be inverted in ball arithmetic"
            Nup = _upper_matrix(Inv, fl) * Q[None, :]
            Nup = np.vectorize(lambda v: math.nextafter(v, math.inf) if v > 0 else 0.0)(Nup)
        Sa = _arb_mat(fl, Fab) * _arb_mat(fl, Nup) * _arb_mat(fl, Exab)
        S = _upper_matrix(Sa, fl)
    R = _rho_upper(fl, np.nextafter(Aabs + S, np.inf) * (Aabs + S > 0)) if nx else 0.0   # sum rounded up
    re_lo = -mu
    Ra = fl.arb(R)
    # a strict upper bound on c + R
    re_hi_up = float((fl.arb(c) + Ra).upper())
    re_hi = math.nextafter(re_hi_up, math.inf)
    if re_hi <= re_lo:
        return dict(R=R, re_hi=re_hi, w=0.0, empty=True, rho_neutral=rho_n, c=c, loop=loop), ""
    if c >= re_lo:
        w = math.nextafter(R, math.inf)
    else:
        d = fl.arb(re_lo) - fl.arb(c)
        w2 = Ra * Ra - d * d
        w = math.nextafter(float(w2.upper()) ** 0.5, math.inf) if float(w2.upper()) > 0 else 0.0
        w = math.nextafter(w * (1 + 4e-16), math.inf)
    return dict(R=R, re_hi=re_hi, w=w, empty=False, rho_neutral=rho_n, c=c, loop=loop), ""


# ---------------------------------------------------------------------------
# (b) the characteristic matrix in balls, segments proved
# ---------------------------------------------------------------------------

class _BallMatrix:
    """M(λ) of the full linearisation as an acb_mat, from the float blocks (exact conversion)."""

    def __init__(self, fl, dl):
        self.fl, self.dl = fl, dl
        s = dl.system
        nx, nz, nd = s.nx, s.nz, s.nd
        self.n = n = nx + nz + nd
        C0, G = dl.static_part()
        M0 = np.array(C0, dtype=float)
        M0[nx + nz:, nx + nz:] += np.eye(nd)
        self.M0 = fl.acb_mat(_arb_mat(fl, M0))
        Dx = np.zeros((n, n))
        Dx[:nx, :nx] = np.eye(nx)
        self.Dx = fl.acb_mat(_arb_mat(fl, Dx))
        self.nd = nd
        if nd:
            S = np.zeros((n, nd))
            S[nx + nz + np.arange(nd), np.arange(nd)] = 1.0
            self.S = fl.acb_mat(_arb_mat(fl, S))
            self.G = fl.acb_mat(_arb_mat(fl, G))
            self.taus = [fl.arb(float(t)) for t in np.asarray(dl.taus, dtype=float)]
        self.I = fl.acb_mat(_arb_mat(fl, np.eye(n)))
        self.sqrt_n = fl.arb(n).sqrt()

    def ball(self, a: complex, b: complex):
        """A complex ball (a box) holding the segment [a, b]."""
        fl = self.fl

        def iv(lo, hi):
            lo, hi = min(lo, hi), max(lo, hi)
            m = 0.5 * (lo + hi)
            r = 0.5 * (hi - lo) * (1 + 4.5e-16) + abs(m) * 2.3e-16 + 1e-300   # covers the rounding of m
            return fl.arb(m, r) if hi > lo else fl.arb(lo)
        return fl.acb(iv(a.real, b.real), iv(a.imag, b.imag))

    def at(self, lam):
        fl = self.fl
        M = self.M0 + self.Dx * lam
        if self.nd:
            D = fl.acb_mat(self.nd, self.nd)
            for k, t in enumerate(self.taus):
                D[k, k] = (-lam * t).exp()
            M = M - self.S * (D * self.G)
        return M

    def point_det(self, z: complex):
        return self.at(self.fl.acb(z.real, z.imag)).det()

    def float_matrix(self, lam):
        return self.dl.char_matrix(lam)


class _LoopMatrix(_BallMatrix):
    """I − diag(z^{m_k})·Ed of a commensurate loop (z = e^{−λh}, row k delayed by m_k h), in balls."""

    def __init__(self, fl, Edent, m):
        self.fl = fl
        nd = len(Edent)
        self.n = nd
        self.m = [int(v) for v in m]
        self.Ed = fl.acb_mat(fl.arb_mat(Edent))
        self.Edf = np.array([[float(e.mid()) for e in row] for row in Edent])
        self.I = fl.acb_mat(_arb_mat(fl, np.eye(nd)))
        self.sqrt_n = fl.arb(nd).sqrt()

    def powers(self, z):
        D = self.fl.acb_mat(self.n, self.n)
        for k, mk in enumerate(self.m):
            D[k, k] = z ** mk
        return D

    def at(self, z):
        return self.I - self.powers(z) * self.Ed

    def float_matrix(self, zs):
        zs = np.asarray(zs, dtype=complex).ravel()
        P = zs[:, None] ** np.array(self.m, dtype=float)[None, :]
        return np.eye(self.n)[None] - P[:, :, None] * self.Edf[None]


def _inverses(bm, mids: np.ndarray):
    """Float inverses of M at the midpoints (None where singular)."""
    M = np.asarray(bm.float_matrix(mids), dtype=complex)
    out = []
    try:
        inv = np.linalg.inv(M)
        out = [inv[i] for i in range(mids.size)]
    except np.linalg.LinAlgError:
        for i in range(mids.size):
            try:
                out.append(np.linalg.inv(M[i]))
            except np.linalg.LinAlgError:
                out.append(None)
    return out


def _segment_phase(bm, Ya, a, b, pdet):
    """The phase change of det M along [a, b], enclosed, or None when this segment is not proved.

    C(λ) = Y·M(λ) on the ball λ covering the segment: with E = C − I and ‖E‖_F ≤ q < 1, every eigenvalue
    μ_j of C has |μ_j − 1| ≤ q and Σ_j |μ_j − 1| ≤ ‖E‖_* ≤ √n q, so Σ_j |arg μ_j| ≤ √n·asin q; below π/2,
    det C(λ) = det Y·det M(λ) stays in the open right half-plane on the whole segment (cheap test). Else
    the ball det(C(λ)) itself must lie in Re > 0. Either way the phase of det M moves by less than π and
    equals the principal argument of det M(b)/det M(a)."""
    fl = bm.fl
    C = Ya * bm.at(bm.ball(a, b))
    E = C - bm.I
    q = (E.conjugate().transpose() * E).trace().real.sqrt()
    inside = bool(q < 1) and bool(q.asin() * bm.sqrt_n < fl.arb.pi() / 2)
    if not inside:
        inside = bool(C.det().real > 0)
    if not inside:
        return None
    da, db = pdet(a), pdet(b)
    if 0 in da or 0 in db:
        return None
    ph = (db / da).arg()
    return ph if float(ph.abs_upper()) < math.pi else None


def _prove_path(bm: _BallMatrix, pts, budget: int, stats: dict, keep=None):
    """The phase change of det M along the polyline pts, enclosed (an arb), or (None, where).

    Every segment is proved free of zeros with a phase change below π; failing ones are halved."""
    fl = bm.fl
    pts = [complex(p) for p in pts]
    cache: dict = {}

    def pdet(z):
        v = cache.get(z)
        if v is None:
            v = cache[z] = bm.point_det(z)
        return v

    todo = [(pts[i], pts[i + 1], 0) for i in range(len(pts) - 1)]
    total = fl.arb(0)
    while todo:
        mids = np.array([0.5 * (a + b) for a, b, _ in todo], dtype=complex)
        Ys = _inverses(bm, mids)
        nxt: list = []
        for (a, b, depth), Y in zip(todo, Ys):
            ok = False
            if Y is not None and np.all(np.isfinite(Y)):
                Ya = fl.acb_mat(Y.tolist())
                ph = _segment_phase(bm, Ya, a, b, pdet)
                stats["segments"] = stats.get("segments", 0) + 1
                if ph is not None and float(ph.rad()) < _ARG_WIDTH:
                    total += ph
                    ok = True
                    if keep is not None:
                        keep.append((a, b))
            if ok:
                continue
            if depth >= _MAX_DEPTH or stats.get("segments", 0) + len(nxt) >= budget:
                why = ("the segment budget" if depth < _MAX_DEPTH else f"{_MAX_DEPTH} bisections")
                return None, (f"the segment near λ = {0.5 * (a + b):.6g} could not be enclosed away from zero "
                              f"within {why} (a root on or very near the contour)")
            m = 0.5 * (a + b)
            nxt += [(a, m, depth + 1), (m, b, depth + 1)]
        todo = nxt
    return total, ""


def _loop_bound(fl, Edent, taus, mu: float, dop):
    """Entrywise N ≥ |(I − E(λ)Ed)⁻¹E(λ)| on Re λ ≥ −μ for a loop whose delays are exactly commensurate,
    proved: the loop polynomial free of zeros inside a polygon around |z| = e^{μh} (winding number 0, every
    side enclosed away from zero), then (maximum principle) the resolvent enclosed on the sides."""
    from fractions import Fraction
    if dop is None or not dop.commensurate:
        return None, ("the delays of the loop are not commensurate (the torus bound of Hale's strong "
                      "stability is computed in floating point only)")
    tg = [Fraction(float(t)) for t in dop.taus]
    q0 = int(round(float(dop.taus[0]) / dop.h))
    h = tg[0] / q0
    if any(t != int(n) * h for t, n in zip(tg, dop.n)):
        return None, "the delays are commensurate only to rounding, not exactly in binary floating point"
    mrow = [int(dop.n[int(np.searchsorted(dop.taus, float(t)))]) for t in taus]
    harb = fl.arb(h.numerator) / h.denominator
    r = float((fl.arb(mu) * harb).exp().upper()) * (1 + 1e-12)
    lm = _LoopMatrix(fl, Edent, mrow)
    nside = max(64, 8 * max(mrow))
    R = r / math.cos(math.pi / nside) * (1 + 1e-12)          # the polygon holds the disc |z| ≤ r
    pts = [R * complex(math.cos(2 * math.pi * j / nside), math.sin(2 * math.pi * j / nside))
           for j in range(nside)]
    pts.append(pts[0])
    stats: dict = {}
    sides: list = []
    ph, why = _prove_path(lm, pts, 200_000, stats, keep=sides)
    k = _integer_multiple(fl, ph, 2)
    if k != 0:
        return None, why or "the loop polynomial's winding number around the disc was not proved zero"
    N = np.zeros((lm.n, lm.n))
    todo = [(a, b, 0) for a, b in sides]
    while todo:
        a, b, depth = todo.pop()
        zb = lm.ball(a, b)
        try:
            G = lm.at(zb).solve(lm.powers(zb))
        except ZeroDivisionError:
            G = None
        if G is not None:
            up = _upper_matrix(G, fl)
            mid = np.array([[abs(complex(G[i, j].mid())) for j in range(lm.n)] for i in range(lm.n)])
            if np.max(up - mid) <= 0.05 * np.max(mid) + 1e-300 or depth >= 24:
                N = np.maximum(N, up)
                continue
        if depth >= 24:
            return None, "the loop's resolvent could not be enclosed on the polygon"
        m = 0.5 * (a + b)
        todo += [(a, m, depth + 1), (m, b, depth + 1)]
    return np.vectorize(lambda v: math.nextafter(v, math.inf) if v > 0 else 0.0)(N), ""


def _integer_multiple(fl, phase, turns: int):
    """k when the ball ``phase`` excludes every multiple of turns·π but k·turns·π (which it must contain:
    the exact phase change is such a multiple), else None."""
    if phase is None:
        return None
    unit = fl.arb.pi() * turns
    k = int(round(float(phase.mid()) / float(unit.mid())))
    if phase > unit * (k - 1) and phase < unit * (k + 1) and phase.overlaps(unit * k):
        return k
    return None


def _box_path(re_lo: float, re_hi: float, w: float, dl, cm, max_points: int):
    """The upper half of the box boundary, sampled adaptively in floats (the points of the ball proof)."""
    from .contour import _winding
    n0 = 64
    right = re_hi + 1j * np.linspace(0.0, w, n0, endpoint=False)
    top = np.linspace(re_hi, re_lo, n0, endpoint=False) + 1j * w
    left = re_lo + 1j * np.linspace(w, 0.0, n0 + 1)
    pts = np.concatenate([right, top, left])
    res = _winding(cm, pts, False, max_points, return_path=True)
    return res[4] if res[2] else pts


def _enclose_roots(bm, dl, cm, roots, mu, budget, stats):
    """Squares around the upper-half roots, strictly right of Re λ = −μ, with proved multiplicities.

    Returns (list of (centre, half-side, multiplicity), total with conjugates) or (None, reason)."""
    up = roots[roots.imag >= 0]
    allr = np.concatenate([roots, roots.conj()])
    out, total = [], 0
    for z in up:
        others = np.abs(allr - z)
        others = others[others > 1e-300]
        r = 1e-6 * max(1.0, abs(z))
        if others.size:
            r = min(r, 0.3 * float(np.min(others)))
        r = min(r, 0.5 * (z.real + mu))
        if z.imag > 0:
            r = min(r, 0.5 * z.imag)
        if not r > 0:
            return None, f"the root λ = {z:.6g} is not strictly right of Re λ = {-mu:g}"
        zc = complex(z.real, 0.0) if z.imag == 0 else z
        sq = [zc + r * (1 - 1j), zc + r * (1 + 1j), zc + r * (-1 + 1j), zc + r * (-1 - 1j), zc + r * (1 - 1j)]
        pts = []
        for a, b in zip(sq[:-1], sq[1:]):
            pts += list(a + (b - a) * np.arange(8) / 8)
        pts.append(sq[0])
        ph, why = _prove_path(bm, pts, budget, stats)
        k = _integer_multiple(bm.fl, ph, 2)
        if k is None or k < 1:
            return None, (why or f"the winding number around λ = {z:.6g} was not proved positive")
        out.append((z, r, k))
        total += k * (2 if z.imag > 0 else 1)
    return out, total


def prove(dl, mu: float, c: float, box, roots, max_points: int, dop=None) -> dict:
    """Everything the ball-arithmetic proof establishes (see the module docstring).

    Returns dict(proved, reason, bound, count, roots (list of (centre, half-side, multiplicity)),
    box, segments)."""
    from .determinant import _Det
    fl = _flint()
    cm = _Det(dl)
    stats: dict = {}
    res = dict(proved=False, reason="", bound=math.inf, count=None, roots=[], box=None, segments=0)
    sy = dl.system
    if sy.nx == 0 and (sy.nz == 0 or sy.nd == 0):
        ent, why = _reduced_arb(fl, dl) if sy.nz else ([], "")
        if ent is None:
            res["reason"] = why
            return res
        res.update(proved=True, bound=0.0, count=0,
                   reason="det M does not depend on λ (no state, the algebraic block proved regular)")
        return res
    reg, why = _proved_region(fl, dl, mu, c, dop)
    if reg is None:
        res["reason"] = why
        return res
    re_lo = -mu + 0.0
    res["loop"] = reg["loop"]
    if reg["empty"]:
        res.update(proved=True, bound=abs(c) + reg["R"], count=0, box=None,
                   reason=f"the disc |λ − {c:.6g}| ≤ {reg['R']:.6g} does not reach Re λ = {re_lo:g}")
        return res
    re_hi = max(reg["re_hi"], box[1] if box else reg["re_hi"])
    w = max(reg["w"], box[2] if box else reg["w"])
    res["box"] = (re_lo, re_hi, w)
    res["bound"] = math.hypot(max(abs(re_lo), abs(re_hi)), w)
    bm = _BallMatrix(fl, dl)
    pts = _box_path(re_lo, re_hi, w, dl, cm, max_points)
    ph, why = _prove_path(bm, pts, max_points, stats)
    res["segments"] = stats.get("segments", 0)
    k = _integer_multiple(fl, ph, 1)
    if k is None:
        res["reason"] = why or "the enclosed phase change on the boundary holds more than one multiple of π"
        return res
    res["count"] = k
    if k < 0:
        res["reason"] = f"the enclosed count is negative ({k})"
        return res
    inside = roots[roots.real > re_lo] if roots.size else roots
    if k:
        sq, total = _enclose_roots(bm, dl, cm, inside, mu, max_points, stats)
        res["segments"] = stats.get("segments", 0)
        if sq is None:
            res["reason"] = total
            return res
        if total != k:
            res["reason"] = (f"the proved count {k} differs from the {total} roots enclosed around the "
                             "floating-point roots")
            return res
        res["roots"] = sq
    elif inside.size:
        res["reason"] = (f"the proved count 0 differs from the {inside.size} floating-point roots with "
                         f"Re λ > {re_lo:g}")
        return res
    res["proved"] = True
    return res
