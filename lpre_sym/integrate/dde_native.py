"""The compiled loops of the method of steps: the fixed-step and the adaptive DDE drivers in C.

The C here is the twin of the Python loops of :mod:`lpre_sym.integrate.dde_fixed`
and :mod:`lpre_sym.integrate.dde_adaptive`: the same Hermite reads of the history
(:data:`HERMITE_C`, :data:`COUNT_C`, which :func:`lpre_sym.codegen` emits too),
the same steps and step control, around CasADi's generated step.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
from typing import Any, Dict, List

import casadi as ca
import numpy as np

from ..core.cache import cached_library
from ..core.compiler import c_compiler, compiler_identity
from ..core.native import address as _addr
from ..errors import SimulationError
from .adaptive import _adaptive_failure, _adaptive_notes, _why
from .base import Transient

__all__ = ["_HERMITE_C", "_COUNT_C"]


# the cubic Hermite interpolant of the history (value and slope at tq in [T[i], T[i+1]]), as DenseHistory reads it
_HERMITE_C = r"""
static void lpre_herm(const double *T, const double *E, const double *Dl, const double *Dr, int nd, long long i,
                      int k, double tq, double *v, double *dv) {
  double ta = T[i], hh = T[i + 1] - ta, s = (tq - ta) / hh, s2 = s * s, s3 = s2 * s;
  double y0 = E[i * nd + k], y1 = E[(i + 1) * nd + k], d0 = Dr[i * nd + k] * hh, d1 = Dl[(i + 1) * nd + k] * hh;
  *v = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * d0 + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * d1;
  *dv = ((6 * s2 - 6 * s) * (y0 - y1) + (3 * s2 - 4 * s + 1) * d0 + (3 * s2 - 2 * s) * d1) / hh;
}
"""


# numpy's searchsorted of the history's times (the adaptive driver and codegen's dense history)
_COUNT_C = r"""
/* the number of T[0..n) at or before tq (right) or before it (left): numpy's searchsorted */
static long long lpre_count(const double *T, long long n, double tq, int right) {
  long long lo = 0, hi = n, mid;
  while (lo < hi) {
    mid = lo + (hi - lo) / 2;
    if (right ? T[mid] <= tq : T[mid] < tq) lo = mid + 1; else hi = mid;
  }
  return lo;
}
"""


_DRIVER = _HERMITE_C + r"""
/* lpre_sym DDE driver: the fixed-step loop with the cubic Hermite history, around dde_packed. */

/* a read of a history with jumps of step inputs (DenseHistory._mixed): the last point at or before tq + snap
   (from the right) or before tq - snap (from the left), the zero-length piece of a jump read as its right
   point; *q: where this read was the step before */
static void lpre_jread(const double *HT, const double *HE, const double *HDl, const double *HDr, int nd, long long n,
                       int k, double tq, int left, double snap, long long *q, double *v, double *dv) {
  long long i = *q;
  if (left) {
    while (i > 0 && !(HT[i] < tq - snap)) --i;
    while (i < n - 2 && HT[i + 1] < tq - snap) ++i;
  } else {
    while (i > 0 && HT[i] > tq + snap) --i;
    while (i < n - 2 && HT[i + 1] <= tq + snap) ++i;
  }
  *q = i;
  if (HT[i + 1] == HT[i]) { *v = HE[(i + 1) * nd + k]; *dv = HDr[(i + 1) * nd + k]; }
  else lpre_herm(HT, HE, HDl, HDr, nd, i, k, tq, v, dv);
}

CASADI_SYMBOL_EXPORT long long lpre_dde_run(long long N, int nx, int nz, int nd, int nu, int nc, int ny, double snap,
    const double *ts, const double *hs, const double *UU, const double *p, const double *tau, const double *c,
    const double *epast, double *x, double *z, double *HT, double *HE, double *HDl, double *HDr,
    double *X, double *Z, double *O, casadi_int *iw, casadi_real *wk, double *wv, long long *ptr) {
  long long n = 1, i, *q;
  int j, k, left, nw = nd * nc + 2 * nd + nu * nc + nu + 2, no = 3 * nd + 1 + ny, nuu = nu * nc + nu, np2 = nc + 2;
  double t0 = HT[0], t, h, tq, v, dv;
  const casadi_real *arg[4];
  casadi_real *res[3];
  for (i = 0; i < N; ++i) {
    t = ts[i];
    h = hs[i];
    for (j = 0; j < nc; ++j) {
      /* with jumps (snap > 0): a stage after the step's start reads from the left */
      left = snap > 0 && c[j] > 0 && h > 0;
      for (k = 0; k < nd; ++k) {
        tq = t + c[j] * h - tau[k];
        if (left ? tq <= t0 : tq < t0) { v = epast[k]; dv = 0.0; }
        else if (n == 1) { v = HE[k]; dv = HDr[k]; }
        else if (snap > 0) lpre_jread(HT, HE, HDl, HDr, nd, n, k, tq, left, snap, &ptr[k * np2 + j], &v, &dv);
        else {
          q = &ptr[k * np2 + j];
          while (*q < n - 2 && HT[*q + 1] <= tq) ++*q;
          lpre_herm(HT, HE, HDl, HDr, nd, *q, k, tq, &v, &dv);
        }
        wv[j * nd + k] = v;
        if (j == nc - 1) {
          if (left) {                        /* the slope at the step's end, from after */
            if (tq < t0) dv = 0.0;
            else if (n == 1) dv = HDr[k];
            else lpre_jread(HT, HE, HDl, HDr, nd, n, k, tq, 0, snap, &ptr[k * np2 + nc + 1], &v, &dv);
          }
          wv[nd * nc + nd + k] = dv;
        }
      }
    }
    for (k = 0; k < nd; ++k) {               /* the slope at the step's end, from before */
      tq = t + h - tau[k];
      if (tq <= t0) dv = 0.0;
      else if (n == 1) dv = HDr[k];
      else if (snap > 0) lpre_jread(HT, HE, HDl, HDr, nd, n, k, tq, 1, snap, &ptr[k * np2 + nc], &v, &dv);
      else {
        q = &ptr[k * np2 + nc];
        while (*q < n - 2 && HT[*q + 1] < tq) ++*q;
        lpre_herm(HT, HE, HDl, HDr, nd, *q, k, tq, &v, &dv);
      }
      wv[nd * nc + k] = dv;
    }
    for (j = 0; j < nuu; ++j) wv[nd * nc + 2 * nd + j] = UU[i * nuu + j];
    wv[nw - 2] = t;
    wv[nw - 1] = h;
    arg[0] = x; arg[1] = z; arg[2] = wv; arg[3] = p;
    res[0] = X + i * nx; res[1] = Z + i * nz; res[2] = O + i * no;
    if (dde_packed(arg, res, iw, wk, 0)) return -1;
    for (j = 0; j < nx; ++j) x[j] = X[i * nx + j];
    for (j = 0; j < nz; ++j) z[j] = Z[i * nz + j];
    HT[n] = t + h;
    for (k = 0; k < nd; ++k) {
      HE[n * nd + k] = O[i * no + k];
      HDl[n * nd + k] = O[i * no + nd + k];
      HDr[n * nd + k] = O[i * no + 2 * nd + k];
    }
    ++n;
    if (!(O[i * no + 3 * nd] < 2.0)) return i + 1;   /* non-finite: stop */
  }
  return N;
}
"""


class _Driver:
    """A compiled loop: the step (CasADi code generation, with ``extra`` Functions) and a hand-written driver,
    :data:`_DRIVER` (the fixed-step loop, ``lpre_dde_run``) or :data:`_ADAPT_DRIVER` (``lpre_dde_adapt``)."""

    def __init__(self, one: ca.Function, model_name: str, source: str = _DRIVER, symbol: str = "lpre_dde_run",
                 extra=()):
        cc = c_compiler()
        flags = ["-O2", "-ffp-contract=off", "-shared", "-fPIC"]   # no fused multiply-adds: the same rounding as numpy
        funs = [one, *extra]
        key = hashlib.sha256("\0".join([ca.CasadiMeta.version(), *[F.serialize() for F in funs], source,
                                         compiler_identity(tuple(cc)), " ".join(cc), " ".join(flags)]
                                        ).encode()).hexdigest()[:24]
        base = re.sub(r"[^A-Za-z0-9_]", "_", model_name) or "model"

        def write_sources(work):
            src = f"dde_{key}.c"
            cg = ca.CodeGenerator(src)
            for F in funs:
                cg.add(F)
            cg.generate(work + os.sep)
            with open(os.path.join(work, src), "a") as fh:
                fh.write(source)
            return [src]

        so, self.lib = cached_library(f"{base}-dde", key, write_sources, (symbol,), cc=cc, flags=flags)
        self.run = getattr(self.lib, symbol)
        self.run.restype = ctypes.c_longlong if symbol == "lpre_dde_run" else ctypes.c_int
        if symbol == "lpre_dde_run":   # the pointers as numpy's .ctypes.data (an int)
            self.run.argtypes = [ctypes.c_longlong] + [ctypes.c_int] * 6 + [ctypes.c_double] + [ctypes.c_void_p] * 20
        self.sz_arg = max(1, *[F.sz_arg() for F in funs])
        self.sz_res = max(1, *[F.sz_res() for F in funs])
        if symbol == "lpre_dde_adapt":  # every argument a pointer (numpy's .ctypes.data, an int)
            self.run.argtypes = [ctypes.c_void_p] * 32
            self.start = self.lib.lpre_dde_start
            self.start.argtypes = [ctypes.c_void_p] * 6
            self.start.restype = ctypes.c_int
        self.iw = np.zeros(max(1, *[F.sz_iw() for F in funs]), dtype=np.int64)
        self.wk = np.zeros(max(1, *[F.sz_w() for F in funs]))
        self.path = so
        self._spare: List[Any] = []   # workspaces of finished runs (see workspace)
        self._addrs: Dict[int, Any] = {}   # a few arrays the runs pass again (the memoised plan's): their addresses

    def address(self, a: np.ndarray) -> int:
        """The data address of a C-contiguous array that runs pass again and again (a memoised step plan), taken
        once: the array is held with its address, so that its id cannot be reused for another (a few are kept)."""
        hit = self._addrs.get(id(a))
        if hit is not None and hit[0] is a:
            return hit[1]
        v = _addr(a)
        if len(self._addrs) >= 8:
            self._addrs.pop(next(iter(self._addrs)), None)
        self._addrs[id(a)] = (a, v)
        return v

    def workspace(self):
        """Work arrays and argument tables for one run: ``(iw, w, arg, res)`` as addresses, and the objects to
        keep. ctypes releases the GIL during the C call, so runs in threads must not share them: a run takes
        one from the driver's spares (a list: pop and append are atomic), or new ones, and gives them back
        with :meth:`release` (a run nested in a callable past finds none spare and gets its own)."""
        try:
            return self._spare.pop()
        except IndexError:
            pass
        iw, wk = np.zeros_like(self.iw), np.zeros_like(self.wk)
        argv, resv = (ctypes.c_void_p * self.sz_arg)(), (ctypes.c_void_p * self.sz_res)()
        return (_addr(iw), _addr(wk), ctypes.addressof(argv), ctypes.addressof(resv)), \
            (iw, wk, argv, resv)

    def release(self, work, keep):
        """Give back a :meth:`workspace` after its run (a few are kept)."""
        if len(self._spare) < 4:
            self._spare.append((work, keep))


def _run_driver(drv, ds, ts, hs, Uall, Udall, p, tau, epast, x0, z0, e0, ed0, t0, snap=0.0):
    """Run the compiled loop; returns (X, Z, O) as (rows, N) arrays (O: e, edot left/right, status, y).
    ``snap``: the history's read tolerance with jumps of step inputs (0: none).

    The loop's small arrays and its history live in one block (one allocation, one address, the others at
    their offsets); the step plan's arrays (``ts``, ``hs``) are the memoised plan's, their addresses kept by
    the driver; the work arrays are a spare of the driver's (:meth:`_Driver.workspace`)."""
    s = ds.system
    N, nc = hs.size, ds.ncol
    nx, nz, nd, nu, ny = s.nx, s.nz, s.nd, s.nu, s.ny
    no = 3 * nd + 1 + ny
    f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    ts, hs = f64(ts), f64(hs)
    nw = nd * nc + 2 * nd + nu * nc + nu + 2
    p, tau, c, epast = (np.asarray(a, dtype=float).ravel() for a in (p, tau, ds.c, epast))
    # the block: x, z, p, tau, c, epast, wv (zeros), the history's T, E, dE left, dE right (N + 1 points each)
    sizes = (nx, nz, p.size, tau.size, c.size, epast.size, nw, N + 1, (N + 1) * nd, (N + 1) * nd, (N + 1) * nd)
    offs = np.cumsum((0,) + sizes).tolist()
    fb = np.empty(offs[-1] + 1)
    x, z, pb, taub, cb, eb, wv, HT = (fb[offs[i]:offs[i + 1]] for i in range(8))
    x[:], z[:], pb[:], taub[:], cb[:], eb[:] = x0, z0, p, tau, c, epast
    wv[:] = 0.0
    HT[0] = t0
    for i, v in ((8, e0), (9, ed0), (10, ed0)):
        fb[offs[i]:offs[i] + nd] = v
    base = _addr(fb)
    X, Z, O = np.empty((N, nx)), np.empty((N, nz)), np.empty((N, no))   # (rows the loop did not reach: NaN)
    if nu:
        UU = f64(np.hstack([Uall, Udall]))
        a_uu = _addr(UU)
    else:
        a_uu = base      # no inputs: any valid pointer
    ptr = np.zeros(max(1, nd * (nc + 2)), dtype=np.int64)
    work, keep = drv.workspace()
    try:
        small = [base + 8 * o for o in offs[2:6]]          # p, tau, c, epast
        hist = [base + 8 * o for o in offs[7:11]]          # T, E, dE left, dE right
        done = drv.run(N, nx, nz, nd, nu, nc, ny, float(snap), drv.address(ts), drv.address(hs), a_uu, *small,
                       base, base + 8 * offs[1], *hist, _addr(X) if X.size else base, _addr(Z) if Z.size else base,
                       _addr(O), work[0], work[1], base + 8 * offs[6], _addr(ptr))
    finally:
        drv.release(work, keep)
    if done < 0:  # pragma: no cover - generated code returns 0
        raise RuntimeError("the compiled DDE step failed")
    for A in (X, Z, O):   # the loop writes every row of the steps it did
        A[done:] = np.nan
    return X.T, Z.T, O.T, int(done)


_ADAPT_CHUNK = 1 << 18   # steps (accepted or not) per call of the C loop: Python sees Ctrl-C between calls

# the adaptive driver's integer block: its dimensions, then its state, then the history reads' hints
_NDIMS, _NIST = 14, 9


# the quintic Hermite interpolant of three points (DenseHistory's degree 5): the operations of _quintic_hermite
_QUINTIC_C = r"""
static void lpre_quint(double x0, double x1, double x2, double y0, double y1, double y2, double d0, double d1,
                       double d2, double t, double *v, double *dv) {
  double h1 = x1 - x0, h2 = x2 - x1, h02 = x2 - x0, f01 = (y1 - y0) / h1, f12 = (y2 - y1) / h2;
  double f001 = (f01 - d0) / h1, f011 = (d1 - f01) / h1, f112 = (f12 - d1) / h2, f122 = (d2 - f12) / h2;
  double c3 = (f011 - f001) / h1, f0112 = (f112 - f011) / h02, f1122 = (f122 - f112) / h2;
  double c4 = (f0112 - c3) / h02, c5 = ((f1122 - f0112) / h02 - c4) / h02;
  double u0 = t - x0, u1 = t - x1, u2 = t - x2, q, dq;
  q = c4 + u2 * c5;
  dq = c5;
  dq = q + u1 * dq;
  q = c3 + u1 * q;
  dq = q + u1 * dq;
  q = f001 + u1 * q;
  dq = q + u0 * dq;
  q = d0 + u0 * q;
  dq = q + u0 * dq;
  *v = y0 + u0 * q;
  *dv = dq;
}
"""


_ADAPT_DRIVER = "#include <string.h>\n" + _HERMITE_C + _COUNT_C + _QUINTIC_C + r"""
/* lpre_sym DDE adaptive driver: run_adaptive's loop (step control, landing, the sliding Hermite history,
   the output) around dde_adaptive. Resumable: it returns to Python when the output or the history needs
   more room (1, 2), when the run failed (3), for the values of a callable past (4), after a chunk of steps
   (5: Python sees an interrupt between calls), and when it is done (0). */

/* the history of the delayed expressions (DenseHistory.__call__). A callable past (past = 1) is read by
   Python: a first pass collects the step's times in the past (collect = 1), the run returns to Python,
   which evaluates them in one call, and the step is taken again, reading them back in the same order. */
typedef struct {
  const double *HT, *HE, *HDl, *HDr, *HM, *epast, *qv, *qdv;
  double t0, *qt, *qk;
  long long n, nq;
  int nd, past, collect, mid;
} lpre_hist;

/* *cur: where this (delay, column) read last time, a hint (the reads move forward with the steps) */
static void lpre_look(lpre_hist *H, int k, double tq, int right, long long *cur, double *v, double *dv) {
  long long i = *cur, n = H->n, a;
  const double *T = H->HT;
  if (right ? tq < H->t0 : tq <= H->t0) {
    if (!H->past) { *v = H->epast[k]; *dv = 0.0; }
    else if (H->collect) { H->qt[H->nq] = tq; H->qk[H->nq] = k; ++H->nq; *v = 0.0; *dv = 0.0; }
    else { *v = H->qv[H->nq]; *dv = H->qdv[H->nq]; ++H->nq; }
  } else if (n == 1) { *v = H->HE[k]; *dv = H->HDr[k]; }
  else {
    /* the last point at or before tq (right) or before it (left), -1 if none: numpy's searchsorted - 1 */
    if (i >= 0 && i < n && (right ? T[i] <= tq : T[i] < tq)) {
      while (i + 1 < n && (right ? T[i + 1] <= tq : T[i + 1] < tq)) ++i;
    } else i = lpre_count(T, n, tq, right) - 1;
    *cur = i;
    if (i < 0) i = 0;
    if (i > n - 2) i = n - 2;
    /* degree 5: the quintic over the interval's step (from the point before its midpoint), else the cubic */
    a = H->HM[i + 1] != 0.0 ? i : i - 1;
    if (H->mid && n >= 3 && (H->HM[i + 1] != 0.0 || H->HM[i] != 0.0) && a >= 0 && a + 2 < n)
      lpre_quint(T[a], T[a + 1], T[a + 2], H->HE[a * H->nd + k], H->HE[(a + 1) * H->nd + k],
                 H->HE[(a + 2) * H->nd + k], H->HDr[a * H->nd + k], H->HDl[(a + 1) * H->nd + k],
                 H->HDl[(a + 2) * H->nd + k], tq, v, dv);
    else lpre_herm(H->HT, H->HE, H->HDl, H->HDr, H->nd, i, k, tq, v, dv);
  }
}

/* the start point (constant past, no algebraic variables): [t0; x; z; u; p] -> [e_past; e; de/dt; y; u(t0)] */
CASADI_SYMBOL_EXPORT int lpre_dde_start(const double *in, double *out, casadi_int *iw, casadi_real *wk,
                                        const casadi_real **arg, casadi_real **res) {
  arg[0] = in;
  res[0] = out;
  return dde_start(arg, res, iw, wk, 0);
}

CASADI_SYMBOL_EXPORT int lpre_dde_adapt(const long long *dims, const double *prm, double *st, long long *ist,
    double *x, double *z, const double *p, const double *tau, const double *c, const double *epast,
    const double *tgt, const double *brk, double *HT, double *HE, double *HDl, double *HDr, double *HM,
    double *OT, double *OX, double *OZ, double *OYU, casadi_int *iw, casadi_real *wk, double *wv, double *ov,
    double *qt, double *qk, const double *qv, const double *qdv, long long *cur, const casadi_real **arg,
    casadi_real **res) {
  int nx = (int)dims[0], nz = (int)dims[1], nd = (int)dims[2], np = (int)dims[3], nc = (int)dims[4];
  long long max_steps = dims[5], nt = dims[6], nb = dims[7], hcap = dims[8], ocap = dims[9];
  double t0 = prm[0], t_end = prm[1], eps = prm[2], rtol = prm[3], atol = prm[4], tau_min = prm[5];
  double h_min = prm[6], expo = prm[7], window = prm[8];
  double t = st[0], hc = st[1], h_try, land, tq, v, dv, e_norm, r, sc, a, fac, tn, fl;
  long long steps = ist[0], rejected = ist[1], newton_bad = ist[2], ti = ist[3], bi = ist[4], nh = ist[5];
  long long nout = ist[6], keep, live, chunk = dims[12], iters = 0;
  int j, k, i, has_land, bad, rc = 0, iD = nx + nz, iDd = nx + nz + nd * nc, ip = iDd + 2 * nd;
  int nyu = (int)dims[11], mid = (int)dims[13], iDm = ip + np + 2, iDdm = iDm + nd * nc, nrd = nd * (nc + 1);
  const double *xn, *zn, *en, *edl, *edr, *errv, *em, *yu;
  double hh;
  lpre_hist Hs;
  Hs.HT = HT; Hs.HE = HE; Hs.HDl = HDl; Hs.HDr = HDr; Hs.HM = HM; Hs.epast = epast; Hs.qv = qv; Hs.qdv = qdv;
  Hs.t0 = t0; Hs.qt = qt; Hs.qk = qk; Hs.nd = nd; Hs.past = (int)dims[10]; Hs.mid = mid;
  xn = ov; zn = ov + nx; en = zn + nz; edl = en + nd; edr = edl + nd; errv = edr + nd; em = errv + nx + 1;
  yu = em + 3 * nd * mid;
  while (t < t_end - eps) {
    if (++iters > chunk) { rc = 5; break; }
    if (nout >= ocap) { rc = 1; break; }
    if (nd && nh + 1 + mid > hcap) {       /* compact: drop the points older than the window */
      keep = lpre_count(HT, nh, HT[nh - 1] - window, 1) - 1;
      if (keep < 0) keep = 0;
      if (keep > 0 && HM[keep] != 0.0) --keep;   /* a midpoint keeps its step's start */
      live = nh - keep;
      if (live + 1 + mid > hcap) { rc = 2; break; }
      memmove(HT, HT + keep, (size_t)live * sizeof(double));
      memmove(HE, HE + keep * nd, (size_t)(live * nd) * sizeof(double));
      memmove(HDl, HDl + keep * nd, (size_t)(live * nd) * sizeof(double));
      memmove(HDr, HDr + keep * nd, (size_t)(live * nd) * sizeof(double));
      memmove(HM, HM + keep, (size_t)live * sizeof(double));
      nh = live;
      for (i = 0; i < nrd * (1 + mid); ++i) cur[i] -= keep;
    }
    h_try = hc < t_end - t ? hc : t_end - t;
    land = t_end;
    has_land = 1;
    if (nt && ti < nt && tgt[ti] - t <= h_try) { h_try = tgt[ti] - t; land = tgt[ti]; }
    while (bi < nb && brk[bi] <= t + eps) ++bi;
    if (bi < nb && brk[bi] - t <= h_try) { h_try = brk[bi] - t; land = brk[bi]; }
    if (h_try > tau_min) { h_try = tau_min; has_land = 0; }
    Hs.n = nh;
    Hs.nq = 0;
    Hs.collect = Hs.past && !ist[7];
    for (k = 0; k < nd; ++k) {
      for (j = 0; j < nc; ++j) {
        tq = t + h_try * c[j] - tau[k];
        lpre_look(&Hs, k, tq, 1, cur + k * (nc + 1) + j, &v, &dv);
        wv[iD + j * nd + k] = v;
        if (j == nc - 1) {
          wv[iDd + nd + k] = dv;
          lpre_look(&Hs, k, tq, 0, cur + k * (nc + 1) + nc, &v, &dv);
          wv[iDd + k] = dv;
        }
      }
    }
    hh = 0.5 * h_try;                       /* the half step's delays (the history's midpoint) */
    for (k = 0; k < nd * mid; ++k) {
      for (j = 0; j < nc; ++j) {
        tq = t + hh * c[j] - tau[k];
        lpre_look(&Hs, k, tq, 1, cur + nrd + k * (nc + 1) + j, &v, &dv);
        wv[iDm + j * nd + k] = v;
        if (j == nc - 1) {
          wv[iDdm + nd + k] = dv;
          lpre_look(&Hs, k, tq, 0, cur + nrd + k * (nc + 1) + nc, &v, &dv);
          wv[iDdm + k] = dv;
        }
      }
    }
    if (Hs.collect && Hs.nq) { ist[8] = Hs.nq; rc = 4; break; }   /* Python reads the past; then again */
    ist[7] = 0;
    for (i = 0; i < nx; ++i) wv[i] = x[i];
    for (i = 0; i < nz; ++i) wv[nx + i] = z[i];
    for (i = 0; i < np; ++i) wv[ip + i] = p[i];
    wv[ip + np] = t;
    wv[ip + np + 1] = h_try;
    tn = t + h_try;                         /* where the step's end is recorded if accepted */
    if (has_land && fabs(t + h_try - land) <= 1e-12 * (fabs(land) > 1.0 ? fabs(land) : 1.0)) tn = land;
    wv[iDm + mid * (nd * nc + 2 * nd)] = tn;
    arg[0] = wv;
    res[0] = ov;
    if (dde_adaptive(arg, res, iw, wk, 0)) { rc = -1; break; }
    fl = errv[nx];
    e_norm = 0.0;
    bad = 0;
    for (i = 0; i < nx; ++i) {
      a = fabs(x[i]) > fabs(xn[i]) ? fabs(x[i]) : fabs(xn[i]);
      sc = atol + rtol * a;
      r = fabs(errv[i]) / sc;
      if (r != r || xn[i] != xn[i] || x[i] != x[i]) bad = 1;
      else if (r > e_norm) e_norm = r;
      if (!isfinite(xn[i])) bad = 1;
    }
    if (bad || !isfinite(e_norm) || fl >= 2) e_norm = INFINITY;
    if (e_norm <= 1.0) {
      ++steps;
      if (mid) {                            /* the half step's end, before the step's */
        HT[nh] = t + hh;
        HM[nh] = 1.0;
        for (k = 0; k < nd; ++k) {
          HE[nh * nd + k] = em[k]; HDl[nh * nd + k] = em[nd + k]; HDr[nh * nd + k] = em[2 * nd + k];
        }
        ++nh;
      }
      t = tn;
      for (i = 0; i < nx; ++i) x[i] = xn[i];
      for (i = 0; i < nz; ++i) z[i] = zn[i];
      if (fl > 0) ++newton_bad;
      if (nd) {
        HT[nh] = t;
        HM[nh] = 0.0;
        for (k = 0; k < nd; ++k) {
          HE[nh * nd + k] = en[k]; HDl[nh * nd + k] = edl[k]; HDr[nh * nd + k] = edr[k];
        }
        ++nh;
      }
      if (!nt || (ti < nt && fabs(t - tgt[ti]) <= 1e-12 * (fabs(t) > 1.0 ? fabs(t) : 1.0))) {
        OT[nout] = t;
        for (i = 0; i < nx; ++i) OX[nout * nx + i] = x[i];
        for (i = 0; i < nz; ++i) OZ[nout * nz + i] = z[i];
        for (i = 0; i < nyu; ++i) OYU[nout * nyu + i] = yu[i];
        ++nout;
        if (nt) ++ti;
      }
      if (e_norm == 0.0) fac = 5.0;
      else {
        fac = 0.9 * pow(e_norm, -expo);
        fac = fac > 0.2 ? fac : 0.2;
        fac = fac < 5.0 ? fac : 5.0;
      }
      if (h_try >= hc * (1 - 1e-12) || fac < 1) hc = h_try * fac;
    } else {
      ++rejected;
      if (isinf(e_norm)) fac = 0.2;
      else {
        fac = 0.9 * pow(e_norm, -expo);
        fac = fac > 0.1 ? fac : 0.1;
      }
      hc = h_try * fac;
    }
    if (steps + rejected >= max_steps || hc < h_min) { rc = 3; break; }
  }
  st[0] = t; st[1] = hc;
  ist[0] = steps; ist[1] = rejected; ist[2] = newton_bad; ist[3] = ti; ist[4] = bi; ist[5] = nh; ist[6] = nout;
  return rc;
}
"""


def _compiled_start(drv, work, s, H, x0, z0, u0, p, t0):
    """:func:`_start_point` for a constant past without algebraic variables, and the first output row, in
    one call of the compiled library: ``(z0, d0, [y0; u0])``."""
    nd, ny, nu = s.nd, s.ny, s.nu
    w0 = np.concatenate([[t0], x0, z0, u0, p]).astype(float)

    def build():
        out = np.empty(3 * nd + ny + nu)
        if drv.start(_addr(w0), _addr(out), *work):
            raise RuntimeError("the compiled DDE start failed")  # pragma: no cover - generated code returns 0
        if not np.all(np.isfinite(out[nd:2 * nd])):
            raise SimulationError(f"model {s.name!r}: the delayed expressions are not finite at the start point")
        return out
    out = build()
    eu, e0, ed0 = out[:nd], out[nd:2 * nd], out[2 * nd:3 * nd]
    H.append(np.array([t0]), e0[None, :], ed0[None, :])
    return np.array(z0, float), eu.copy(), out[3 * nd:].copy()


class _AdaptFrame:
    """The fixed part of a compiled adaptive run, from its values: the C loop's small arguments as two
    template blocks (floats, integers) and their offsets, the first output row, and what the result needs.
    Fills ``H`` with the start point; memoised for a constant past (a repeated call copies two blocks)."""

    def __init__(self, s, ds, H, yu0, x0, z0, d0, p, t0, t_end, h, eps, targets, ti, breaks, tau, rtol, atol,
                 tau_min, h_min, expo, max_steps, past):
        nx, nz, nd, nc, ny, nu = s.nx, s.nz, s.nd, ds.ncol, s.ny, s.nu
        self.cap = len(targets) + 1 if len(targets) else min(max(int(max_steps), 1) + 1, 4096)
        self.t0, self.x0, self.z0, self.yu0 = t0, np.array(x0, float), np.array(z0, float), np.array(yu0, float)
        self.h_min, self.max_steps, self.breaks, self.tau_min = h_min, max_steps, breaks, tau_min
        self.T0, self.E0, self.dE0 = H.T[H.n - 1:H.n].copy(), H.E[H.n - 1:H.n].copy(), H.dE[H.n - 1:H.n].copy()
        self.mid = mid = int(H.degree == 5)      # the steps' midpoints (the half step's delays and e)
        self.degree, self.per_step = H.degree, ds.rhs_evals_per_step * (1 + mid)
        nw = nx + nz + nd * nc + 2 * nd + s.np_ + 3 + mid * (nd * nc + 2 * nd)
        nq = max(1, nd * (nc + 1) * (1 + mid))   # the past's values a step reads at most
        # the small arguments as views of one float and one integer block: two pointers to take from numpy
        # (each .ctypes costs a µs), the others at their offsets
        parts = (("prm", 9), ("st", 2), ("x", nx), ("z", nz), ("p", s.np_), ("tau", nd), ("c", nc), ("epast", nd),
                 ("tgt", len(targets)), ("brk", len(breaks)), ("wv", nw),
                 ("ov", nx + nz + 3 * nd + nx + 1 + 3 * nd * mid + ny + nu),
                 ("qt", nq), ("qk", nq), ("qv", nq), ("qdv", nq))
        fb = np.zeros(sum(n for _, n in parts))
        F, off, o = {}, {}, 0
        for name, n in parts:
            F[name], off[name] = fb[o:o + n], 8 * o
            o += n
        F["prm"][:] = (t0, t_end, eps, rtol, atol, tau_min, h_min, expo, H.window)
        F["st"][:] = (t0, h)
        F["x"][:], F["z"][:], F["p"][:], F["tau"][:], F["c"][:] = x0, z0, p, tau, ds.c
        if past is None:
            F["epast"][:] = d0                   # a constant past: the delays' start values
        F["tgt"][:], F["brk"][:] = targets, breaks
        ncur = max(1, nd * (nc + 1) * (1 + mid))   # the history reads' hints (C)
        ib = np.zeros(_NDIMS + _NIST + ncur, dtype=np.int64)
        ib[:_NDIMS] = (nx, nz, nd, s.np_, nc, max_steps, len(targets), len(breaks), 0, self.cap,
                       int(past is not None and nd > 0), ny + nu, _ADAPT_CHUNK, mid)   # (8: the history's size)
        ib[_NDIMS:_NDIMS + _NIST] = (0, 0, 0, ti, 0, 0, 1, 0, 0)                 # (5: its points, per run)
        self.fb, self.ib = fb, ib
        self.off = off
        self.head = [off[n] for n in ("prm", "st")], [off[n] for n in ("x", "z", "p", "tau", "c", "epast", "tgt",
                                                                       "brk")]
        self.tail = [off[n] for n in ("wv", "ov", "qt", "qk", "qv", "qdv")]
        self.q = [(off[n] // 8, nq) for n in ("qt", "qk", "qv", "qdv")]


def _run_adaptive_driver(drv, work, fr, H, s, ds, mname, h, notes, names):
    """run_adaptive's loop in :data:`_ADAPT_DRIVER`: the same steps, history (``H``'s arrays, compacted in C)
    and results. The C loop returns here only when the output or the history needs more room (rare), and for
    each step that reads a callable past (its values in one vectorised call, as the Python loop does)."""
    nx, nz, nd, ny, nu = s.nx, s.nz, s.nd, s.ny, s.nu
    cap = fr.cap
    # the output's four arrays (t, x, z, [y; u]) in one block: one allocation and one address (they become arrays
    # of their own if the output grows)
    widths = (1, nx, nz, ny + nu)
    ob = np.empty(cap * sum(widths) + 1)
    starts = [cap * sum(widths[:i]) for i in range(4)]
    OT = ob[:cap]
    OX, OZ, OYU = (ob[a:a + cap * w].reshape(cap, w) for a, w in zip(starts[1:], widths[1:]))
    OT[0], OX[0], OZ[0] = fr.t0, fr.x0, fr.z0
    OYU[0] = fr.yu0
    fb, ib = fr.fb.copy(), fr.ib.copy()          # (the loop writes into them)
    fbase, ibase, obase = _addr(fb), _addr(ib), _addr(ob)
    dims, ist, cur = ib[:_NDIMS], ib[_NDIMS:_NDIMS + _NIST], ib[_NDIMS + _NIST:]
    dims[8], ist[5] = H.T.size, H.n
    st = fb[fr.off["st"] // 8:fr.off["st"] // 8 + 2]
    (a_prm, a_st), mid = fr.head
    ptrs = [ibase, fbase + a_prm, fbase + a_st, ibase + 8 * _NDIMS] + [fbase + o for o in mid] \
        + [_addr(a) for a in (H.T, H.E, H.dE, H.dEr, H.M)] + [obase + 8 * a for a in starts] + list(work[:2]) \
        + [fbase + o for o in fr.tail] + [ibase + 8 * (_NDIMS + _NIST)] + list(work[2:])
    while True:
        rc = drv.run(*ptrs)
        H.n = int(ist[5])
        if rc == 1:                              # more room for the output
            OT, OX, OZ, OYU = (np.concatenate([a, np.empty_like(a)]) for a in (OT, OX, OZ, OYU))
            dims[9] = OT.size
            ptrs[17:21] = [_addr(a) for a in (OT, OX, OZ, OYU)]
        elif rc == 2:                            # the history grows (or the memory error of DenseHistory)
            H._compact(1 + fr.mid)
            if H.lo:  # pragma: no cover - DenseHistory keeps lo = 0
                raise RuntimeError("the DDE history is not compact")
            cur[:] = -1                          # (the hints start again with a search)
            dims[8] = H.T.size
            ptrs[12:17] = [_addr(a) for a in (H.T, H.E, H.dE, H.dEr, H.M)]
        elif rc == 4:                            # the step's times in a callable past, in one call
            qt, qk, qv, qdv = (fb[o:o + n] for o, n in fr.q)
            m = int(ist[8])
            E, dE = H.past(qt[:m])
            cols, kq = np.arange(m), qk[:m].astype(int)
            qv[:m], qdv[:m] = E[kq, cols], dE[kq, cols]
            ist[7] = 1
        elif rc != 5:                            # 5: a chunk of steps done (Python may see a KeyboardInterrupt)
            break
    if rc == -1:  # pragma: no cover - generated code returns 0
        raise RuntimeError("the compiled DDE step failed")
    steps, rejected, newton_bad, nout = int(ist[0]), int(ist[1]), int(ist[2]), int(ist[6])
    # one transposed copy per block: each variable a contiguous row of it
    vals = dict(zip(s.x_names, OX[:nout].T.copy()))
    vals.update(zip(s.z_names, OZ[:nout].T.copy()))
    YU = OYU[:nout].T.copy()
    vals.update(zip(s.y_names, YU[:ny]))
    vals.update(zip(s.u_names, YU[ny:]))
    cost = {"steps": steps, "rhs_evals": fr.per_step * (steps + rejected), "rejected": rejected}

    def result():
        return Transient(OT[:nout].copy(), vals, names, cost, mname, h, notes, None, s.name)
    if rc == 3:
        raise _adaptive_failure(s, mname, _why(float(st[1]), fr.h_min, fr.max_steps), float(st[0]), steps, rejected,
                                result())
    _adaptive_notes(notes, newton_bad, nd, fr.breaks, fr.tau_min, fr.degree)
    return result()

