"""Compiled simulation: the generated C of a stepper compiled and loaded with ctypes (``simulate(..., jit=True)``).

:func:`jit_stepper` generates the C of :func:`lpre_sym.codegen`, compiles it
with the system C compiler into the verified cache
(:mod:`lpre_sym.core.cache`, keyed by a hash of the stepper graph, names,
defaults and compiler) and loads it as a :class:`JitStepper`.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
from pathlib import Path
from typing import List, Optional, Sequence

import casadi as ca
import numpy as np

from ..core.cache import JIT_FLAGS as _JIT_FLAGS, cached_library
from ..core.compiler import c_compiler, compiler_identity as _compiler_identity
from ..core.native import address as _address
from ..errors import ArgumentTypeError, SpecError
from .c.emit import _emit
from .c.generate import _prepare
from .c.target import _Target

__all__ = ["jit_stepper", "JitStepper"]

_CODEGEN_VERSION = "5"  # bump when the generated C changes, to invalidate JIT caches


class JitStepper:
    """A compiled stepper loaded with ctypes (see :func:`jit_stepper`).

    Attributes
    ----------
    path : str
        The shared library.
    name, method, h, nx, nz, nu, np, ny, nhist, nucol
        As in the generated header (``nucol`` input columns per step).
    x0, z0, u0, p0 : numpy.ndarray
        The model's default values (``p0`` without the frozen parameters).
    p_index : numpy.ndarray of int
        Positions of the library's parameters in the model's parameter vector.
    frozen : dict
        Parameters fixed at generation because they set delay times (name -> value).
    real : str
        ``"double"`` or ``"float"`` (then every array passed and returned is ``float32``).
    stepper
        The :class:`lpre_sym.Stepper` it was generated from.
    """

    def __init__(self, target: _Target, path: str, lib: ctypes.CDLL, stepper=None):
        self._t = target
        self.path = path
        self._lib = lib
        self.stepper = stepper
        self.name, self.method, self.h = target.name, target.method, target.h
        self.nx, self.nz, self.nu, self.np = target.nx, target.nz, target.nu, target.np_
        self.ny, self.nhist, self.nucol = target.ny, target.nhist, target.nucol
        self.x0, self.z0, self.u0, self.p0 = target.x0, target.z0, target.u0, target.p0
        self.p_index = np.asarray(target.p_index, dtype=int)
        self.frozen = dict(target.frozen)
        self.real = target.real
        self._dtype = np.float32 if target.real == "float" else np.float64
        self._ctype = ctypes.c_float if target.real == "float" else ctypes.c_double
        N = target.name
        # every pointer a c_void_p, passed as an int (the data address of a numpy array, taken once per array
        # and call through the buffer protocol: no ctypes pointer object per argument and call)
        dp = ip = vp = ctypes.c_void_p
        sig = {
            "work_size": ([], ctypes.c_size_t),
            "init": ([vp, dp, dp, dp, ctypes.c_double], ctypes.c_int),   # t0: NAME_time, double in every build
            "set_history": ([vp, dp], ctypes.c_int),
            "get_history": ([vp, dp], ctypes.c_int),
            "instance_run": ([vp, dp, ctypes.c_int, dp, ctypes.c_int, dp, dp, dp, ip, ip], ctypes.c_int),
            "instance_run_sampled": ([vp, dp, ctypes.c_longlong, dp, ctypes.c_longlong, vp, ctypes.c_longlong, dp,
                                      dp, dp, ip, vp], ctypes.c_int),
            "step": ([dp, dp, dp, dp], ctypes.c_int),
            "simulate": ([dp, dp, dp, ctypes.c_int, dp], ctypes.c_int),
        }
        # a model with approximant states: the caller (simulate) has started them by the start rule
        init = "init_as_given" if hasattr(lib, f"{N}_init_as_given") else "init"
        self._c = {}
        for key, (args, ret) in sig.items():
            f = getattr(lib, f"{N}_{init if key == 'init' else key}")
            f.argtypes, f.restype = args, ret
            self._c[key] = f
        self._size = int(self._c["work_size"]())
        # an empty vector's pointer: any valid one (C has no zero-length arrays), made once
        self._empty = np.zeros(1, dtype=self._dtype)
        self._empty_ll = np.zeros(1, dtype=np.int64)
        self._empty_addr = _address(self._empty)
        self._empty_ll_addr = _address(self._empty_ll)
        self._init, self._run_s, self._get_h = self._c["init"], self._c["instance_run_sampled"], self._c["get_history"]
        self._ncols = self.nu * self.nucol

    def _vec(self, v, n, what):
        if type(v) is np.ndarray and v.dtype == self._dtype and v.ndim == 1 and v.size == n \
                and v.flags.c_contiguous:
            return v   # already what the C takes: no conversion
        a = np.ascontiguousarray(np.asarray(v, dtype=self._dtype).ravel())
        if a.size != n:
            raise SpecError(f"model {self.name!r} (compiled): `{what}` needs {n} values, got {a.size}")
        return a

    def _ptr(self, a):
        """The address of a C-contiguous array of the library's type, as an int (None for None)."""
        if a is None:
            return None
        if a.size == 0:  # an empty vector: any valid pointer (C has no zero-length arrays)
            return self._empty_addr
        if a.dtype != self._dtype:
            raise ArgumentTypeError(f"expected a {self.real} array, got {a.dtype}")
        return _address(a)

    def _instance(self, x0, hist0, u0, p, t0):
        inst = ctypes.create_string_buffer(self._size)
        x0 = self._vec(x0, self.nx, "x0")
        p = self._vec(p, self.np, "p")
        u0 = self._vec(u0, self.nu, "u0")
        rc = self._init(inst, self._ptr(x0), self._ptr(u0), self._ptr(p), float(t0))
        if hist0 is not None and self.nhist:
            self._c["set_history"](inst, self._ptr(self._vec(hist0, self.nhist, "hist0")))
        return inst, rc, p

    def initial_history(self, x0=None, u0=None, p=None, t0: float = 0.0) -> np.ndarray:
        """The history of a constant past, as ``NAME_init`` makes it.

        Parameters
        ----------
        x0 : array_like (nx,), optional
            The start states (default :attr:`x0`, the model's).
        u0 : array_like (nu,), optional
            The inputs of the past (default :attr:`u0`).
        p : array_like (np,), optional
            The library's parameters (default :attr:`p0`; frozen parameters excluded).
        t0 : float
            The start time.
        """
        inst, _, _ = self._instance(self.x0 if x0 is None else x0, None, self.u0 if u0 is None else u0,
                                    self.p0 if p is None else p, t0)
        out = np.zeros(self.nhist, dtype=self._dtype)
        self._c["get_history"](inst, self._ptr(out))
        return out

    def simulate(self, x0, hist0, U, p, t0=0.0, *, outputs=False):
        """Step over the rows of ``U`` from ``x0`` with history ``hist0`` (the Stepper's layout).

        Parameters
        ----------
        x0 : array_like (nx,)
        hist0 : array_like (nhist,)
            E.g. ``Stepper.initial_history(...)``.
        U : array_like (n, nu * nucol)
            One row per step (the step's ``u`` matrix, column-major).
        p : array_like (np,)
        t0 : float
            Time of ``x0``.
        outputs : bool, keyword-only
            Also return the outputs ``Y`` (n, ny), delay-dependent ones included.

        Returns
        -------
        X : ndarray (n, nx)
            Row k the state after k+1 steps.
        Z : ndarray (n, nz)
            The algebraic variables after each step.
        status : ndarray (n,)
            Each step's code (:data:`STATUS_CODES`: 0 clean, 1 Newton not converged);
            the run stops at a non-finite step (code 2), which is also given to the rows after it
            (their values are NaN).
        """
        ncols = self._ncols
        U = np.asarray(U, dtype=self._dtype)
        n = int(U.shape[0]) if U.ndim else 0
        U = np.ascontiguousarray(U.reshape(n, ncols))
        if n >= 2 ** 31:
            raise SpecError("too many steps for one call (at most 2**31 - 1)")
        first = U[0, : self.nu] if n and self.nu else self.u0
        inst, _, p = self._instance(x0, hist0, first, p, t0)
        dt = self._dtype
        X, Z, Y = np.empty((n, self.nx), dt), np.empty((n, self.nz), dt), np.empty((n, self.ny), dt)
        status = np.zeros(max(n, 1), dtype=np.intc)
        done = ctypes.c_int(0)
        rc = self._c["instance_run"](inst, self._ptr(U), ncols, self._ptr(p), n, self._ptr(X), self._ptr(Z),
                                     self._ptr(Y), _address(status), ctypes.byref(done))
        if rc == 3:
            raise SpecError("the compiled stepper rejected its arguments")
        status = status[:n].astype(float)
        if done.value < n:  # stopped at a non-finite step
            status[done.value:] = 2.0
            for A in (X, Z, Y):
                A[done.value:] = np.nan
        return (X, Z, Y, status) if outputs else (X, Z, status)

    def run_sampled(self, x0, hist0, p, t0, n_steps, keep=None, u=None, u_block=None, chunk=65536, out=None,
                    history_out=None):
        """Run ``n_steps`` steps and store only the steps ``keep`` (all when None), in C.

        Parameters
        ----------
        x0, hist0, p, t0
            As in :meth:`simulate`.
        n_steps : int
        keep : array_like of int, optional
            Increasing 0-based step indices; row j of the results is the point after step ``keep[j] + 1``.
        u : array_like (nu * nucol,), optional
            Inputs held over the whole run (default the model's).
        u_block : callable, optional
            ``u_block(a, b) -> (b - a, nu * nucol)`` array: the inputs of steps a..b-1 (time-varying
            inputs, generated chunk by chunk so that their memory stays bounded).
        chunk : int
            Steps per C call when ``u_block`` is given.
        out : tuple of ndarray, optional
            ``(X, Z, Y, status)`` to write into (C-contiguous float64 / intc arrays of the shapes below).
        history_out : ndarray (nhist,), optional
            Receives the history after the last step done (``NAME_get_history``), e.g. the counters of a
            multistep method.

        Returns
        -------
        X, Z, Y : ndarray (n_keep, nx), (n_keep, nz), (n_keep, ny)
        status : ndarray of int (n_keep,)
            The largest code of the steps since the previous stored row.
        n_done : int
            Steps done (fewer than n_steps: stopped at a non-finite step).
        last : tuple of ndarray or None
            ``(x, z, y)`` of the failing step (the run stopped at a non-finite value), else None.
        """
        n_steps = int(n_steps)
        ncols, dt = self._ncols, self._dtype
        if keep is None:
            keep_a, n_keep = None, n_steps
        else:
            keep_a = np.ascontiguousarray(np.asarray(keep, dtype=np.int64).ravel())
            n_keep = keep_a.size
            if n_keep and (keep_a[0] < 0 or keep_a[-1] >= n_steps or (n_keep > 1 and
                                                                      np.any(keep_a[1:] <= keep_a[:-1]))):
                raise SpecError("keep must be increasing step indices within [0, n_steps)")
        if u_block is None:
            uu = self._vec(self.u0 if u is None else u, ncols, "u") if ncols else self._empty[:0]
            first = uu[: self.nu]
        else:
            first = np.asarray(u_block(0, 1), float).reshape(1, ncols)[0, : self.nu] if n_steps and ncols \
                else self.u0
        inst, _, pp = self._instance(x0, hist0, first, p, t0)
        if out is None:
            out = (np.empty((n_keep, self.nx), dt), np.empty((n_keep, self.nz), dt), np.empty((n_keep, self.ny), dt),
                   np.zeros(n_keep, dtype=np.intc))
        X, Z, Y, S = out
        for A, n_c in ((X, self.nx), (Z, self.nz), (Y, self.ny)):
            if A.shape != (n_keep, n_c) or A.dtype != dt or not A.flags.c_contiguous:
                raise SpecError(f"out: expected C-contiguous {self.real} arrays of shape ({n_keep}, {n_c})")
        if S.shape != (n_keep,) or S.dtype != np.intc or not S.flags.c_contiguous:
            raise SpecError(f"out: expected a C-contiguous intc status array of shape ({n_keep},)")
        if history_out is not None and (history_out.shape != (self.nhist,) or not history_out.flags.c_contiguous):
            raise SpecError(f"history_out: expected a C-contiguous array of shape ({self.nhist},)")
        run = self._run_s
        done = ctypes.c_longlong(0)
        pdone = ctypes.addressof(done)
        ip = ctypes.addressof(inst)
        pp_a = self._ptr(pp)
        # the outputs' addresses once; a span of steps writes from row r0 on (a row is n_c values)
        base = [(_address(A) if A.shape[1] and n_keep else None, A.shape[1] * A.itemsize) for A in (X, Z, Y)]
        s_base = _address(S) if n_keep else None
        total = 0
        failed = False
        spans = ((0, n_steps),) if u_block is None else [(a, min(a + int(chunk), n_steps))
                                                          for a in range(0, n_steps, int(chunk))]
        for a, b in spans:
            if keep_a is None:
                ka, nk, r0 = None, b - a, a
            else:
                lo, hi = np.searchsorted(keep_a, [a, b])
                ka, nk, r0 = (keep_a[lo:hi] - a if a else keep_a[lo:hi]), int(hi - lo), int(lo)
            if u_block is None:
                pu, stride = self._ptr(uu), 0
            else:
                ublk = np.ascontiguousarray(np.asarray(u_block(a, b), dt).reshape(b - a, ncols))
                pu, stride = self._ptr(ublk), ncols
            pk = None if ka is None else (_address(ka) if ka.size else self._empty_ll_addr)
            if nk:
                pX, pZ, pY = (None if b0 is None else b0 + r0 * rb for b0, rb in base)
                pS = s_base + r0 * S.itemsize
            else:
                pX = pZ = pY = pS = None
            rc = run(ip, pu, stride, pp_a, b - a, pk, nk, pX, pZ, pY, pS, pdone)
            if rc == 3:
                raise SpecError("the compiled stepper rejected its arguments")
            total += int(done.value)
            if rc == 2:
                failed = True
                break
        if history_out is not None:
            if history_out.dtype == dt:   # written in place
                self._get_h(ip, self._ptr(history_out))
            else:
                hn = np.zeros(self.nhist, dt)
                self._get_h(ip, self._ptr(hn))
                history_out[:] = hn
        return X, Z, Y, S, total, (self._state(inst) if failed else None)

    def _state(self, inst):
        """(x, z, y) of an instance (the struct's first three arrays)."""
        dims = [max(n, 1) for n in (self.nx, self.nz, self.ny)]
        raw = np.frombuffer(inst, dtype=self._dtype, count=sum(dims))
        o1, o2 = dims[0], dims[0] + dims[1]
        return raw[: self.nx].copy(), raw[o1:o1 + self.nz].copy(), raw[o2:o2 + self.ny].copy()

    def step(self, x, hist, u, p, t=0.0):
        """One step: ``(x_next, hist_next, z_next, status, y_next)`` like the Stepper's ``step`` Function.

        Parameters
        ----------
        x : array_like (nx,)
            The states at ``t``.
        hist : array_like (nhist,)
            The history at ``t`` (the Stepper's layout).
        u : array_like (nu * nucol,)
            The step's ``u`` matrix, column-major (a row of ``U`` in :meth:`simulate`).
        p : array_like (np,)
            The library's parameters.
        t : float
            The time of ``x``.
        """
        u = self._vec(u, self.nu * self.nucol, "u")
        X, Z, Y, st = self.simulate(x, hist, u.reshape(1, -1), p, t, outputs=True)
        # the history after the step: rerun with the instance kept
        inst, _, pp = self._instance(x, hist, u[: self.nu], p, t)
        xn = np.zeros(self.nx, self._dtype)
        self._c["instance_run"](inst, self._ptr(u), 0, self._ptr(pp), 1, self._ptr(xn), None, None, None, None)
        hn = np.zeros(self.nhist, self._dtype)
        self._c["get_history"](inst, self._ptr(hn))
        return X[0], hn, Z[0], int(st[0]), Y[0]

    def c_step(self, x, u, p):
        """``NAME_step`` itself (constant past): ``(x_next, return code)``.

        Parameters
        ----------
        x : array_like (nx,)
            The states; the past is constant at ``x``, ``u``, ``p``.
        u : array_like (nu,)
            The inputs, held in every input column of the step.
        p : array_like (np,)
            The library's parameters.
        """
        xn = np.zeros(self.nx, self._dtype)
        rc = self._c["step"](self._ptr(self._vec(x, self.nx, "x")), self._ptr(self._vec(u, self.nu, "u")),
                             self._ptr(self._vec(p, self.np, "p")), self._ptr(xn))
        return xn, int(rc)

    def c_simulate(self, x0, u, p, n_steps):
        """``NAME_simulate`` itself: ``(x_out (n_steps, nx), return code)``.

        Parameters
        ----------
        x0 : array_like (nx,)
            The start states; the past is constant at ``x0``.
        u : array_like (nu,)
            The inputs, held over the whole run.
        p : array_like (np,)
            The library's parameters.
        n_steps : int
            The number of steps; row k of ``x_out`` is the state after k+1 steps.
        """
        out = np.full((int(n_steps), self.nx), np.nan, dtype=self._dtype)
        rc = self._c["simulate"](self._ptr(self._vec(x0, self.nx, "x0")), self._ptr(self._vec(u, self.nu, "u")),
                                 self._ptr(self._vec(p, self.np, "p")), int(n_steps), self._ptr(out))
        return out, int(rc)

    def __repr__(self):
        return f"<JitStepper {self.name!r} ({self.method}, h={self.h:g}) {self.path}>"


def _cache_key(t: _Target, cc: List[str], flags: Sequence[str]) -> str:
    hsh = hashlib.sha256()
    for part in (_CODEGEN_VERSION, ca.CasadiMeta.version(), t.fingerprint, t.name, t.method, repr(t.h), t.real,
                 t.fn.serialize(), *(f.serialize() if f is not None else "" for f in (t.zsolve, t.hist0)),
                 repr((t.x_names, t.z_names, t.u_names, t.p_names, t.delays, t.limits)),
                 t.dense.key() if t.dense is not None else "",
                 _compiler_identity(tuple(cc)), " ".join(cc), " ".join(flags)):
        hsh.update(str(part).encode())
        hsh.update(b"\0")
    for arr in (t.x0, t.z0, t.u0, t.p0):
        hsh.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    return hsh.hexdigest()[:32]


def jit_stepper(stepper_or_model, *, method: str = "rk4", h: float = 1e-3, delays=None,
                newton_iters: int = 4, name: Optional[str] = None, cache: Optional[os.PathLike] = None,
                flags: Sequence[str] = _JIT_FLAGS, real: str = "double",
                delay_history: Optional[str] = None) -> JitStepper:
    """Generate, compile and load a model's stepper as a shared library (``simulate(..., jit=True)``).

    The library is cached in :func:`cache_dir` (or ``cache``) under a hash of
    the stepper graph, names, default values, method, step and the compiler
    with its flags, beside a record of its size and sha256 written when it
    was built (``NAME-KEY.so.json``). A cached library is loaded only if it
    matches its record: a truncated, damaged or unrecorded file is rebuilt,
    never loaded (loading it could crash the process). Two processes
    building the same model at once both succeed (each compiles in a build
    directory of its own and renames the result into place); the build
    directories of killed runs are removed by the next build. A cache
    directory or cached file that another user could have written is never
    used (an :class:`~lpre_sym.errors.UntrustedCacheWarning` says why, and a
    private directory is used or the library rebuilt; see :func:`cache_dir`).

    Parameters
    ----------
    stepper_or_model : Stepper, Model or System
        A stepper from :func:`lpre_sym.build_stepper`, or a model
        (then ``method``, ``h``, ``delays``, ``newton_iters`` build the stepper).
    method : str, keyword-only
        A fixed-step method (as for :func:`lpre_sym.codegen`).
    h : float, keyword-only
        The step, s.
    delays : None, "exact", str or dict, keyword-only
        As for :func:`lpre_sym.codegen`.
    newton_iters : int, keyword-only
        Fixed Newton iterations of the algebraic solve (DAE models).
    name : str, keyword-only
        C prefix of the library (default the model's name).
    cache : path, keyword-only
        Cache directory (default :func:`cache_dir`).
    flags : sequence of str, keyword-only
        Compiler flags (default ``-std=c99 -O2 -fno-math-errno -fPIC -shared``).
    real : {"double", "float"}, keyword-only
        The C type (see :func:`lpre_sym.codegen`); with ``"float"`` the arrays
        passed and returned are ``float32``, the times (``t0``) double.
    delay_history : {None, "dense", "register"}, keyword-only
        As for :func:`codegen`: None (default) the dense history where it can
        run, as :func:`lpre_sym.simulate` (``"dense"``: a model, not a stepper; the
        library's ``stepper`` is None and its history has ``nhist = 0``
        values, the dense ring living in the instance).

    Returns
    -------
    JitStepper
        With ``simulate(x0, hist0, U, p, t0) -> (X, Z, status)`` and ``step(...)``.

    Raises
    ------
    CompilerError
        No C compiler (the message says how to install one), a ``CC`` that
        cannot be parsed, runs no compiler or writes no library, compilation
        failed, or the cache directory cannot be written (full disk,
        read-only: the message says to set ``LPRE_SYM_CACHE``).
    DelayError, ModelError
        As for :func:`lpre_sym.codegen`, before any work: a delay history too
        large for the generated code, a name too long for the cache's files.

    Examples
    --------
    >>> import lpre_sym as ls, numpy as np
    >>> m = ls.Model("decay"); x = m.state("x", 1.0); m.ode(x, -x)
    >>> js = jit_stepper(m, method="rk4", h=0.01)                        # doctest: +SKIP
    >>> X, Z, st = js.simulate([1.0], [], np.zeros((100, 0)), [], 0.0)   # doctest: +SKIP
    """
    t, stepper = _prepare(stepper_or_model, method=method, h=h, delays=delays, newton_iters=newton_iters,
                          name=name, real=real, delay_history=delay_history)
    cc = c_compiler()
    flags = tuple(flags)
    key = _cache_key(t, cc, flags)

    def write_sources(work):
        c_text, h_text, _ = _emit(t)
        Path(work, f"{t.name}.c").write_text(c_text)
        Path(work, f"{t.name}.h").write_text(h_text)
        return [f"{t.name}.c"]

    lib_path, lib = cached_library(t.name, key, write_sources, (f"{t.name}_work_size", f"{t.name}_instance_run"),
                                   cc=cc, flags=flags, cache=cache)
    return JitStepper(t, lib_path, lib, stepper)

