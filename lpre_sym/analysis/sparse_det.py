"""The characteristic determinant of a large delay system through a sparse LU.

For models above :data:`SPARSE_MIN` unknowns n_x + n_z + n_d,
:class:`lpre_sym.analysis.determinant._Det` hands the evaluation to
:class:`_SparseDet`, which never forms a dense n×n matrix or an
eigen-decomposition. It works on the augmented characteristic matrix of
:class:`lpre_sym.DelayedLinearization` in w = [δx; δz; δd],

    M(λ) = [[λI − f_x, −f_z, −f_d], [−g_x, −g_z, −g_d], [−E(λ)e_x, −E(λ)e_z, I − E(λ)e_d]],

with delay row k scaled by s_k = min(1, e^{Re λ τ_k}) so that no entry
overflows (a positive factor: neither the zeros nor the phase change), and
det M = det(−g_z)·Δ(λ), Δ the determinant of the reduced matrix
(:mod:`lpre_sym.analysis.determinant`). At each λ one sparse LU
(``scipy.sparse.linalg.splu``, COLAMD ordering; or, where the pattern is
narrow-banded after a reverse Cuthill–McKee ordering — lines and chains —
LAPACK's banded ``zgbtrf``, :class:`lpre_sym.core.linalg.BandedSlogdet`)
gives log|Δ| and the phase of Δ from the diagonal of U and the signs of the
permutations; the
logarithmic derivative d log Δ/dλ (used to pace the contour sampling) is a
forward difference of log Δ over h = 10⁻⁷·max(1, |λ|), one more LU (near a
root, where h·|d log Δ/dλ| > 10⁻², a central one over 10⁻³/|d log Δ/dλ|).
Roots are refined not through d log Δ/dλ but by the two-sided Rayleigh
functional iteration on the nonlinear eigenproblem M(λ)v = 0 — with
x = M⁻¹v, y = M⁻ᴴu: λ ← λ − uᴴx/(yᴴM′(λ)x), v ← x/‖x‖, u ← y/‖y‖ — one LU
and two solves per step, quadratically convergent at a simple root.

Where the scaled augmented matrix loses accuracy (several delays and
min_k s_k below 10^{−10/(n_d−1)}, far in the left half-plane: the state form
is needed there, see :class:`lpre_sym.analysis.determinant._Det`) the dense
state form is evaluated instead, so the two paths agree everywhere.

The delay-coupled reduction (:func:`delay_coupling`): with a zero-free
diagonal (a bipartite matching) and the strongly connected components of
the pattern of M, M is block triangular and det M is the product of the
determinants of its diagonal blocks. A block containing no delay row whose
delayed entries fall inside it is a polynomial in λ — a delay on an input,
or in an open chain (no path from the delay back to its argument), enters
no block's transcendental part. The roots of those blocks are the finite
eigenvalues of a constant sparse pencil; when every block is polynomial,
the Newton starts are these eigenvalues (sparse shift-invert), exact.

Newton starts for large systems (:func:`sparse_seeds`): the eigenvalues of
the Padé-chain model of :func:`lpre_sym.analysis.contour._seed_eigenvalues`
assembled sparse, found by ``scipy.sparse.linalg.eigs`` in shift-invert mode
at shifts covering the box.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components, maximum_bipartite_matching

from ..core.linalg import BandedSlogdet, sparse_slogdet
from .linear import DelayedLinearization, check_index1
from .retarded import _acyclic, _expand, _expand_sparse

#: n_x + n_z + n_d above which the sparse path is taken (measured: see benchmarks/bench_spectrum.py).
SPARSE_MIN = 300
#: n_x + n_d up to which the sparse path also keeps the dense reduced matrices (region, validation).
DENSE_REDUCED_MAX = 400
_DENSE_SEED_MAX = 600  # seed pencils up to this size are solved dense (scipy.linalg.eig), larger by shift-invert
_H_REL = 1e-7        # the forward-difference step of d log Δ/dλ, relative to max(1, |λ|)
_KEYS = ("fx", "fz", "fd", "gx", "gz", "gd", "ex", "ez", "ed")


def _sparse_blocks(dl: DelayedLinearization) -> dict:
    """The Jacobian blocks of ``dl`` as CSR matrices (empty ones with their shapes)."""
    s = dl.system
    shape = dict(f=s.nx, g=s.nz, e=s.nd, x=s.nx, z=s.nz, d=s.nd)
    out = {}
    for k in _KEYS:
        v = dl.blocks.get(k) if hasattr(dl.blocks, "get") else None
        shp = (shape[k[0]], shape[k[1]])
        if v is None or (not sp.issparse(v) and np.size(v) == 0):
            out[k] = sp.csr_matrix(shp)
        else:
            out[k] = (v.tocsr() if sp.issparse(v) else sp.csr_matrix(np.asarray(v, dtype=float))).reshape(shp)
    return out


def _reduced_sparse(dl: DelayedLinearization, B: dict):
    """(A0, F, Ex, Ed) of the reduced form as sparse matrices (the algebraic variables eliminated)."""
    s = dl.system
    nx = s.nx
    P = sp.bmat([[B["fx"], B["fd"]], [B["ex"], B["ed"]]], format="csr") if (nx + s.nd) else sp.csr_matrix((0, 0))
    if s.nz:
        check_index1(s, B["gz"])
        R = sp.hstack([B["gx"], B["gd"]], format="csc")
        K = spla.spsolve(B["gz"].tocsc(), R) if R.nnz else sp.csc_matrix(R.shape)
        K = sp.csr_matrix(K).reshape(R.shape)
        Q = sp.vstack([B["fz"], B["ez"]], format="csr")
        P = (P - Q @ K).tocsr()
        P.data[np.abs(P.data) <= 1e-300] = 0.0
        P.eliminate_zeros()
    return P[:nx, :nx], P[:nx, nx:], P[nx:, :nx], P[nx:, nx:]


class _Pattern:
    """The augmented characteristic matrix on one CSC pattern: entry data as
    base + λ·[state diagonal] + s_k·[delay diagonal] − s_k e^{−λτ_k}·[delay row k]."""

    def __init__(self, nx, nz, nd, B, taus):
        n = nx + nz + nd
        self.n, self.nx, self.nz, self.nd, self.taus = n, nx, nz, nd, taus
        rows, cols, vals, tags = [], [], [], []

        def add(M, r0, c0, sign, tag):
            M = sp.coo_matrix(M)
            rows.append(M.row + r0)
            cols.append(M.col + c0)
            vals.append(sign * M.data)
            tags.append(np.full(M.nnz, tag))
        offs = dict(x=0, z=nx, d=nx + nz)
        for a, r0 in (("f", 0), ("g", nx)):
            for b in "xzd":
                add(B[a + b], r0, offs[b], -1.0, 0)
        for b in "xzd":
            add(B["e" + b], nx + nz, offs[b], 1.0, 3)
        add(sp.eye(nx, format="coo"), 0, 0, 1.0, 1)
        add(sp.eye(nd, format="coo"), nx + nz, nx + nz, 1.0, 2)
        r, c = np.concatenate(rows), np.concatenate(cols)
        v, t = np.concatenate(vals), np.concatenate(tags)
        key = c.astype(np.int64) * n + r              # CSC order: by column, then row
        uniq, inv = np.unique(key, return_inverse=True)
        nnz = uniq.size
        self.indices = (uniq % n).astype(np.int32)
        colidx = uniq // n
        self.indptr = np.searchsorted(colidx, np.arange(n + 1)).astype(np.int32)
        self.base = np.bincount(inv, weights=np.where(t == 0, v, 0.0), minlength=nnz)
        self.isx = np.bincount(inv, weights=np.where(t == 1, v, 0.0), minlength=nnz)
        self.eye = np.bincount(inv, weights=np.where(t == 2, v, 0.0), minlength=nnz)
        self.erow = np.bincount(inv, weights=np.where(t == 3, v, 0.0), minlength=nnz)
        row = self.indices.astype(np.int64)
        self.dk = np.where(row >= nx + nz, row - nx - nz, 0)
        self.indelay = row >= nx + nz
        self.nnz = nnz
        self._template = None

    def factors(self, lam):
        """(log s_k, s_k·e^{−λτ_k}) with s_k = min(1, e^{Re λ τ_k})."""
        x = -lam * self.taus
        logs = np.minimum(0.0, -x.real)
        ex = np.exp(np.minimum(x.real, 0.0) + 1j * x.imag)
        return logs, ex

    def data(self, lam, logs, ex):
        s = np.exp(logs)
        d = self.base + lam * self.isx
        if self.nd:
            d = d + np.where(self.indelay, s[self.dk] * self.eye - ex[self.dk] * self.erow, 0.0)
        return d.astype(complex)

    def ddata(self, lam, ex):
        """The λ-derivative of the unscaled entries, times the row scaling."""
        d = self.isx.astype(complex)
        if self.nd:
            d = d + np.where(self.indelay, (self.taus * ex)[self.dk] * self.erow, 0.0)
        return d

    def matrix(self, data):
        if self._template is None:
            self._template = sp.csc_matrix((np.zeros(self.nnz, complex), self.indices, self.indptr),
                                           shape=(self.n, self.n))
        M = self._template.copy()
        M.data = np.asarray(data, dtype=complex)
        return M

    def magnitude(self, lam, logs, ex):
        """Entrywise the size of the terms of the scaled matrix (for the relative residual)."""
        s = np.exp(logs)
        d = np.abs(self.base) + abs(lam) * np.abs(self.isx)
        if self.nd:
            d = d + np.where(self.indelay, s[self.dk] * np.abs(self.eye) + np.abs(ex[self.dk] * self.erow), 0.0)
        return d


def delay_coupling(dl: DelayedLinearization) -> dict:
    """Which variables the delays couple into the transcendental part of det M(λ).

    The pattern of the augmented characteristic matrix M(λ) (generic λ) is
    given a zero-free diagonal by a maximum bipartite matching; its strongly
    connected components are the diagonal blocks of a block-triangular form,
    so det M is the product of their determinants. A block is transcendental
    when a delay row has a delayed entry (of e_x, e_z, e_d) inside it;
    otherwise its determinant is a polynomial in λ.

    Returns a dict: ``transcendental`` (bool per unknown w = [x; z; d], the
    columns of the transcendental blocks), ``rows`` (the matched row of each
    column), ``coupled`` (bool per delay: its row lies in a transcendental
    block), ``blocks`` (the component label of each column).
    """
    s = dl.system
    nx, nz, nd = s.nx, s.nz, s.nd
    n = nx + nz + nd
    if n == 0:
        z = np.zeros(0, bool)
        return dict(transcendental=z, rows=np.zeros(0, int), coupled=np.zeros(nd, bool), blocks=np.zeros(0, int))
    pat = _Pattern(nx, nz, nd, _sparse_blocks(dl), np.asarray(dl.taus, float) if nd else np.zeros(0))
    ones = np.ones(pat.nnz)
    P = sp.csc_matrix((ones, pat.indices, pat.indptr), shape=(n, n)).tocsr()
    match = maximum_bipartite_matching(P, perm_type="column")    # match[row] = its column
    if np.any(match < 0):
        # structurally singular (cannot be for an index-1 DAE): treat everything as coupled
        return dict(transcendental=np.ones(n, bool), rows=np.arange(n), coupled=np.ones(nd, bool),
                    blocks=np.zeros(n, int))
    rows_of = np.empty(n, int)
    rows_of[match] = np.arange(n)
    # node = column; row r's entries (r, j) are edges match[r] -> j
    Pc = P.tocoo()
    G = sp.csr_matrix((np.ones(Pc.nnz), (match[Pc.row], Pc.col)), shape=(n, n))
    _, lab = connected_components(G, directed=True, connection="strong")
    trans_lab = set()
    coupled = np.zeros(nd, bool)
    E = sp.csr_matrix(np.zeros((0, n))) if not nd else sp.hstack(
        [_sparse_blocks(dl)[k] for k in ("ex", "ez", "ed")], format="csr")
    for k in range(nd):
        r = nx + nz + k
        cols = E.indices[E.indptr[k]:E.indptr[k + 1]][np.abs(E.data[E.indptr[k]:E.indptr[k + 1]]) > 0]
        here = lab[match[r]]
        if np.any(lab[cols] == here):
            trans_lab.add(int(here))
    trans = np.isin(lab, np.array(sorted(trans_lab), dtype=int))
    for k in range(nd):
        coupled[k] = bool(trans[match[nx + nz + k]])
    return dict(transcendental=trans, rows=rows_of, coupled=coupled, blocks=lab)


class _SparseDet:
    """Δ(λ), log|Δ| and d log Δ/dλ through a sparse LU of the scaled augmented matrix.

    The same face as :class:`lpre_sym.analysis.determinant._Det` (``slogdet``,
    ``dlog``, ``_eval``, ``residuals``, the reduced matrices and ``terms`` —
    sparse above :data:`DENSE_REDUCED_MAX` unknowns), plus ``newton`` (the
    Rayleigh-functional refinement) used by
    :func:`lpre_sym.analysis.contour._newton`.
    """

    sparse = True

    def __init__(self, dl: DelayedLinearization, dense=None):
        s = dl.system
        self._dense_factory = dense
        self.name = s.name
        self.dl = dl
        nx, nz, nd = s.nx, s.nz, s.nd
        self.nx, self.nz, self.nd = nx, nz, nd
        self.taus = np.asarray(dl.taus, dtype=float) if nd else np.zeros(0)
        B = _sparse_blocks(dl)
        A0, F, Ex, Ed = _reduced_sparse(dl, B)
        Ed = Ed.toarray()
        if Ed.size:
            Ed = np.where(np.abs(Ed) <= 1e-14 * max(1.0, float(np.max(np.abs(Ed)))), 0.0, Ed)
        self.neutral = not _acyclic(Ed != 0)
        self.small = nx + nd <= DENSE_REDUCED_MAX
        if self.small:
            # the dense reduced form (region, validated counts) exactly as the dense path has it
            A0d, Fd, Exd, _ = dl.reduced()
            if not nd:
                Fd, Exd = np.zeros((nx, 0)), np.zeros((0, nx))
            self.A0, self.F, self.Ex, self.Ed = A0d, Fd, Exd, Ed
            self.terms = None if self.neutral else _expand(Fd, Exd, Ed, self.taus)
        else:
            self.A0, self.F, self.Ex, self.Ed = A0.tocsr(), F.tocsr(), Ex.tocsr(), Ed
            self.terms = None if self.neutral else _expand_sparse(F, Ex, Ed, self.taus)
        self.b_ok, self.v_cond, self.polish = False, 1.0, False
        self.lamA = np.zeros(0, complex)
        self.s_th = 10.0 ** (-10.0 / (nd - 1)) if nd > 1 else 0.0
        self.n = nx + (nd if self.neutral or self.terms is None else 0)
        self.pat = _Pattern(nx, nz, nd, B, self.taus)
        if nz:
            sg, self._gz_log, _ = sparse_slogdet(-B["gz"].tocsc().astype(float))
            self._gz_sign = float(sg.real)
        else:
            self._gz_log, self._gz_sign = 0.0, 1.0
        self._dense = None
        self._coupling = None
        self._band = False      # the banded LU of the pattern: False until looked at, None when too wide

    # -- the dense state form where the scaled augmented matrix is not accurate --------------
    def _dense_det(self):
        if self._dense is None:
            if self._dense_factory is None:
                raise RuntimeError("the sparse determinant was made without its dense fallback; make it "
                                   "through lpre_sym.analysis.determinant._Det")
            self._dense = self._dense_factory(self.dl)
        return self._dense

    def _augmented_ok(self, lam):
        if self.neutral or self.terms is None or self.nd <= 1:
            return np.ones(lam.size, bool)
        smin = np.exp(np.min(np.minimum(0.0, lam.real[:, None] * self.taus[None, :]), axis=1))
        return smin >= self.s_th

    @property
    def coupling(self):
        """:func:`delay_coupling` of the model (computed once)."""
        if self._coupling is None:
            self._coupling = delay_coupling(self.dl)
        return self._coupling

    @property
    def transcendental(self) -> bool:
        """Whether det M(λ) has a transcendental factor at all (some delay lies in a loop)."""
        return bool(np.any(self.coupling["transcendental"]))

    # -- one point ---------------------------------------------------------------------------
    def _lu(self, lam):
        logs, ex = self.pat.factors(lam)
        M = self.pat.matrix(self.pat.data(lam, logs, ex))
        try:
            lu = spla.splu(M, permc_spec="COLAMD")
        except RuntimeError:            # exactly singular: λ is a root
            return None, logs, ex
        return lu, logs, ex

    def _logdet(self, lam):
        """(phase factor, log|Δ|) at one λ through one LU (banded where the pattern is narrow-banded)."""
        logs, ex = self.pat.factors(lam)
        data = self.pat.data(lam, logs, ex)
        if self._band is False:
            self._band = BandedSlogdet.of_pattern(self.pat.indices, self.pat.indptr, self.pat.n)
        if self._band is not None:
            sg, la = self._band.slogdet(data)
        else:
            sg, la, _ = sparse_slogdet(self.pat.matrix(data))
        if sg == 0:
            return 0.0 + 0j, -np.inf
        return sg * self._gz_sign, la - float(np.sum(logs)) - self._gz_log

    def _eval(self, lam, derivative, form=None):
        lam = np.asarray(lam, dtype=complex).ravel()
        sign = np.full(lam.size, np.nan, complex)
        logabs = np.full(lam.size, np.nan)
        dlog = np.full(lam.size, np.nan, complex)
        fin = np.isfinite(lam)
        if self.pat.n == 0:
            sign[fin], logabs[fin], dlog[fin] = 1.0, 0.0, 0.0
            return sign, logabs, dlog
        aug = self._augmented_ok(lam) & fin
        for i in np.flatnonzero(aug):
            z = lam[i]
            sign[i], logabs[i] = self._logdet(z)
            if derivative:
                if sign[i] == 0:
                    dlog[i] = np.inf
                    continue
                dlog[i] = self._difference(z, sign[i], logabs[i])
        rest = np.flatnonzero(~aug & fin)
        if rest.size:
            d = self._dense_det()
            sg, la, dl_ = d._a(lam[rest], derivative)
            sign[rest], logabs[rest] = sg, la
            if derivative:
                dlog[rest] = dl_
        return sign, logabs, dlog

    def _difference(self, z, sg, la):
        """d log Δ/dλ at z by a forward difference over h = 10⁻⁷·max(1, |z|); near a root (|h·d log Δ| >
        10⁻²) again by a central difference over h = 10⁻³/|d log Δ|, so that Newton on it converges too."""
        h = _H_REL * max(1.0, abs(z))
        sp_, lp = self._logdet(z + h)
        if sp_ == 0:
            return complex(np.inf)
        g = ((lp - la) + 1j * np.angle(sp_ / sg)) / h
        if abs(h * g) > 1e-2:
            h2 = max(1e-3 / abs(g), 1e-14 * max(1.0, abs(z)))
            sp_, lp = self._logdet(z + h2)
            sm, lm = self._logdet(z - h2)
            if sp_ == 0 or sm == 0:
                return complex(np.inf)
            g = ((lp - lm) + 1j * np.angle(sp_ / sm)) / (2 * h2)
        return g

    def slogdet(self, lam):
        """Phase factor and log|Δ|, batched."""
        sign, logabs, _ = self._eval(lam, False)
        return sign, logabs

    def dlog(self, lam, form=None):
        """d/dλ log Δ(λ), batched (a forward difference of log Δ; inf where Δ vanishes exactly)."""
        return self._eval(lam, True, form)[2]

    # -- refinement ------------------------------------------------------------------------------
    def newton(self, lam0, box, tol, maxit=60, real=False):
        """Roots from the starts lam0 by the two-sided Rayleigh functional iteration
        (see the module docstring); returns the converged ones, folded to Im λ ≥ 0.
        ``real``: real starts stay real (real steps)."""
        lam0 = np.asarray(lam0, dtype=complex).ravel()
        re_lo, re_hi, w = box
        diam = math.hypot(re_hi - re_lo, 2 * w)
        max_step = 0.25 * diam
        rng = np.random.default_rng(12345)
        n = self.pat.n
        v0 = rng.standard_normal(n) + (0 if real else 1j * rng.standard_normal(n))
        u0 = rng.standard_normal(n) + (0 if real else 1j * rng.standard_normal(n))
        out = []
        for z in lam0:
            z = complex(z.real, 0.0) if real else complex(z)
            v, u = v0.astype(complex), u0.astype(complex)
            done = False
            last = np.inf
            for _ in range(maxit):
                if not np.isfinite(z):
                    break
                lu, logs, ex = self._lu(z)
                if lu is None:
                    done = True
                    break
                x = lu.solve(v)
                y = lu.solve(u, trans="H")
                Mp = self.pat.matrix(self.pat.ddata(z, ex))
                a = np.vdot(u, x)
                b = np.vdot(y, Mp @ x)
                if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
                    break
                step = a / b
                if real:
                    step = complex(step.real, 0.0)
                if abs(step) > max_step:
                    step *= max_step / abs(step)
                z = z - step
                last = abs(step)
                nx_, ny_ = np.linalg.norm(x), np.linalg.norm(y)
                if not (nx_ > 0 and ny_ > 0 and np.isfinite(nx_) and np.isfinite(ny_)):
                    break
                v, u = x / nx_, y / ny_
                if (z.real < re_lo - diam or z.real > re_hi + diam or abs(z.imag) > w + diam):
                    break
                if last <= tol * max(1.0, abs(z)):
                    done = True
                    break
            if not done and last <= 1e3 * tol * max(1.0, abs(z)):
                done = True
            if done and np.isfinite(z):
                out.append(z)
        out = np.array(out, dtype=complex)
        return np.where(out.imag < 0, out.conj(), out)

    def residuals(self, roots):
        """σ_min of the scaled augmented matrix at each root relative to the size of its
        terms (for up to :data:`DENSE_REDUCED_MAX` unknowns the dense state form's, as the
        dense path)."""
        roots = np.asarray(roots, dtype=complex).ravel()
        if roots.size == 0 or self.n == 0:
            return np.zeros(roots.size)
        if self.small:
            return self._dense_det().residuals(roots)
        out = np.empty(roots.size)
        pat = self.pat
        for i, z in enumerate(roots):
            logs, ex = pat.factors(z)
            mag = pat.matrix(pat.magnitude(z, logs, ex)).tocsr()
            rs = np.asarray(mag.max(axis=1).todense()).ravel()
            rs[rs == 0] = 1.0
            Dr = sp.diags(1.0 / rs)
            T = (Dr @ mag).tocsc()
            cs = np.asarray(T.max(axis=0).todense()).ravel()
            cs[cs == 0] = 1.0
            Dc = sp.diags(1.0 / cs)
            T = (T @ Dc).tocsr()
            M = (Dr @ pat.matrix(pat.data(z, logs, ex)) @ Dc).tocsc()
            try:
                lu = spla.splu(M, permc_spec="COLAMD")
            except RuntimeError:
                out[i] = 0.0
                continue
            v = np.ones(M.shape[1], complex)
            for _ in range(8):
                v = lu.solve(lu.solve(v), trans="H")
                v /= np.linalg.norm(v)
            smin = np.linalg.norm(M @ v)
            uu = np.ones(T.shape[1])
            for _ in range(30):
                uu = T.T @ (T @ uu)
                uu /= np.linalg.norm(uu)
            out[i] = smin / np.linalg.norm(T @ uu)
        return out


# ---------------------------------------------------------------------------
# Newton starts: a sparse shift-invert eigen-solve of the Padé-chain model
# ---------------------------------------------------------------------------

def _seed_pencil(dl, cm, links, link_degree):
    """(A, e) of the sparse descriptor e·ẇ = A w of the model with delay k replaced by a chain of
    ``links[k]`` Padé links (no chain, d_k = 0, for a delay outside every loop)."""
    from ..delays.approximants import approximant
    s = dl.system
    B = _sparse_blocks(dl)
    nx, nz, nd = s.nx, s.nz, s.nd
    coupled = cm.coupling["coupled"] if nd else np.zeros(0, bool)
    reals = []
    for k in range(nd):
        if not coupled[k]:
            reals.append(None)
            continue
        spec = f"chain:{links[k]}*pade:{link_degree}" if links[k] > 1 else f"pade:{link_degree}"
        reals.append([np.asarray(v, dtype=float) for v in approximant(spec).realization()])
    nxi = [0 if r is None else r[0].shape[0] for r in reals]
    ns = nx + int(sum(nxi))
    N = ns + nz + nd
    cz, cd = ns, ns + nz
    blocks = []

    def put(M, r0, c0):
        M = sp.coo_matrix(M)
        if M.nnz:
            blocks.append((M.row + r0, M.col + c0, M.data))
    put(B["fx"], 0, 0)
    put(B["fz"], 0, cz)
    put(B["fd"], 0, cd)
    put(B["gx"], ns, 0)
    put(B["gz"], ns, cz)
    put(B["gd"], ns, cd)
    e = np.zeros(N)
    e[:nx] = 1.0
    off = nx
    for k, rk in enumerate(reals):
        rd = ns + nz + k
        put(sp.coo_matrix(([-1.0], ([0], [0])), shape=(1, 1)), rd, cd + k)
        if rk is None:
            continue
        Ak, Bk, Ck, Dk = rk
        nk = Ak.shape[0]
        put(Ak, off, off)
        for b, c0 in (("ex", 0), ("ez", cz), ("ed", cd)):
            row = B[b][k]
            put(sp.csr_matrix(Bk) @ row, off, c0)        # τ_k dξ/dt = A ξ + B r_k
            put(Dk[0, 0] * row, rd, c0)                   # d_k = C ξ + D r_k
        put(Ck.reshape(1, -1), rd, off)
        e[off:off + nk] = dl.taus[k]
        off += nk
    if blocks:
        r = np.concatenate([b[0] for b in blocks])
        c = np.concatenate([b[1] for b in blocks])
        v = np.concatenate([b[2] for b in blocks])
    else:
        r = c = np.zeros(0, int)
        v = np.zeros(0)
    A = sp.csc_matrix((v, (r, c)), shape=(N, N))
    return A, e


def _shift_invert(A, e, sigma, k):
    """Eigenvalues of the pencil (A, diag e) nearest sigma (those ARPACK returns), and the radius
    of the disc about sigma they fill."""
    N = A.shape[0]
    E = sp.diags(e.astype(complex))
    try:
        lu = spla.splu((A - sigma * E).tocsc().astype(complex), permc_spec="COLAMD")
    except RuntimeError:
        return np.zeros(0, complex), 0.0
    op = spla.LinearOperator((N, N), matvec=lambda x: lu.solve(e * np.asarray(x).ravel()), dtype=complex)
    kk = int(min(k, N - 2))
    if kk < 1:
        return np.zeros(0, complex), 0.0
    try:
        # a wide basis converges in about one pass (few ARPACK iterations: each costs BLAS start-ups
        # out of proportion to its size); seeds need no more than a few digits
        ncv = int(min(N - 1, max(3 * kk + 1, 80)))
        th = spla.eigs(op, k=kk, which="LM", return_eigenvectors=False, tol=1e-6, ncv=ncv, maxiter=300)
    except spla.ArpackNoConvergence as exc:
        th = exc.eigenvalues
    th = np.asarray(th, dtype=complex)
    th = th[np.abs(th) > 1e-14 * max(1.0, float(np.max(np.abs(th))) if th.size else 1.0)]
    lam = sigma + 1.0 / th
    # the k eigenvalues nearest sigma fill the disc up to the farthest of them (fewer, if ARPACK stopped early)
    rad = float(np.max(np.abs(lam - sigma))) if lam.size else 0.0
    return lam, rad


def sparse_seeds(dl, cm, box, links, link_degree, k=24, max_shifts=48) -> np.ndarray:
    """Newton starts for the box (re_lo, re_hi, ω): eigenvalues of the sparse Padé-chain pencil
    from shift-invert eigen-solves at shifts covering the upper half of the box (a pencil of at most
    ``_DENSE_SEED_MAX`` unknowns: all its finite eigenvalues, dense)."""
    A, e = _seed_pencil(dl, cm, links, link_degree)
    if A.shape[0] <= _DENSE_SEED_MAX:
        # a small pencil: every finite eigenvalue at once (ARPACK's iterations would cost more)
        with np.errstate(all="ignore"):
            lam = sla.eig(A.toarray(), np.diag(e), right=False)
        lam = lam[np.isfinite(lam)]
        return np.where(lam.imag < 0, lam.conj(), lam)
    re_lo, re_hi, w = box
    hi = min(re_hi, max(re_lo + 1.0, 0.25 * w, 1.0))
    gr = np.linspace(re_lo, hi, 9)
    gi = np.linspace(0.0, w, 17)
    G = (gr[None, :] + 1j * gi[:, None]).ravel()
    G = G[np.argsort(np.abs(G.real) + 0.1 * G.imag, kind="stable")]
    covered = np.zeros(G.size, bool)
    found = []
    jitter = 1e-7 * max(1.0, abs(re_lo), w)
    for _ in range(max_shifts):
        left = np.flatnonzero(~covered)
        if left.size == 0:
            break
        sigma = complex(G[left[0]]) + jitter * (1 + 1j)
        lam, rad = _shift_invert(A, e, sigma, k)
        found.append(lam)
        covered |= np.abs(G - sigma) <= max(rad, jitter)
        covered[left[0]] = True
    lam = np.concatenate(found) if found else np.zeros(0, complex)
    lam = lam[np.isfinite(lam)]
    return np.where(lam.imag < 0, lam.conj(), lam)
