"""CasADi Functions compiled to C and called on numpy's memory through ctypes.

:func:`compiled` generates a Function's C with CasADi, compiles it into the
verified cache (:func:`lpre_sym.core.cache.cached_library`) and returns a
:class:`CFunction`, which passes numpy arrays in place (CasADi's own call
converts every double to a DM). :func:`address` is the fast data pointer of a
C-contiguous array.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re

import casadi as ca
import numpy as np

from .cache import cached_library
from .compiler import c_compiler, compiler_identity

__all__ = ["compiled", "CFunction", "address"]


def compiled(F: ca.Function, model_name: str) -> "CFunction":
    """``F`` as C: CasADi's code generation and the system compiler, called through ctypes.

    Cached in the JIT cache directory (:func:`lpre_sym.core.cache.cache_dir`) under
    ``<model>-dde-<hash>.so``, the hash of the Function and the compiler, through
    :func:`lpre_sym.core.cache.cached_library` (verified by its record before it is loaded).

    Raises
    ------
    CompilerError
        No working C compiler, or the generated code did not compile.
    """
    cc = c_compiler()
    flags = ["-O2", "-ffp-contract=off", "-shared", "-fPIC"]   # no fused multiply-adds: the same rounding as numpy
    key = hashlib.sha256("\0".join([ca.CasadiMeta.version(), F.serialize(), compiler_identity(tuple(cc)), " ".join(cc),
                                     " ".join(flags)]).encode()).hexdigest()[:24]
    base = re.sub(r"[^A-Za-z0-9_]", "_", model_name) or "model"

    def write_sources(work):
        src = f"dde_{key}.c"
        cg = ca.CodeGenerator(src)
        cg.add(F)
        cg.generate(work + os.sep)
        return [src]

    path, _ = cached_library(f"{base}-dde", key, write_sources, (F.name(),), cc=cc, flags=flags)
    return CFunction(F, path)


class CFunction:
    """A code-generated CasADi Function called with pointers to numpy arrays (dense arguments).

    CasADi's own call converts every double between numpy and DM (about 0.1 µs each), which dominates a
    compiled step; here the arguments are passed in place and the results written into numpy arrays.
    Calling returns the results as arrays of the Function's output shapes.
    """

    def __init__(self, F: ca.Function, path: str):
        self.F, self.path = F, path
        self.lib = ctypes.CDLL(path)
        name = F.name()
        self.fn = getattr(self.lib, name)
        work = getattr(self.lib, f"{name}_work")
        ll = ctypes.c_longlong
        n = [ll(), ll(), ll(), ll()]
        work(*[ctypes.byref(v) for v in n])
        self.n_arg, self.n_res = max(n[0].value, F.n_in()), max(n[1].value, F.n_out())
        self.iw = np.zeros(max(1, n[2].value), dtype=np.int64)
        self.w = np.zeros(max(1, n[3].value))
        vp = ctypes.c_void_p   # the argument and result tables (arrays of addresses), iw, w: as addresses
        self.fn.argtypes = [ctypes.POINTER(vp), ctypes.POINTER(vp), vp, vp, ctypes.c_int]
        self.fn.restype = ctypes.c_int
        self.shapes_in = [(F.size1_in(i), F.size2_in(i)) for i in range(F.n_in())]
        self.shapes_out = [(F.size1_out(i), F.size2_out(i)) for i in range(F.n_out())]
        for i in range(F.n_in()):
            if not F.sparsity_in(i).is_dense():  # pragma: no cover - our Functions are dense
                raise TypeError("CFunction needs dense inputs")

    def __call__(self, *args):
        """The Function's outputs at ``args`` (one per input, reshaped to its (rows, columns), column-major)."""
        argv = (ctypes.c_void_p * self.n_arg)()   # per call: calls in threads overlap
        keep = []
        for i, (a, (r, c)) in enumerate(zip(args, self.shapes_in)):
            a = np.asarray(a, dtype=float)
            if a.shape != (r, c):
                if a.size != r * c:
                    raise ValueError(f"argument {i}: shape {a.shape}, expected {(r, c)}")
                a = a.reshape(r, c, order="F")
            a = np.asfortranarray(a)
            keep.append(a)
            argv[i] = a.ctypes.data if a.size else None   # (read-only inputs too: .ctypes, not the buffer)
        outs = [np.empty((c, r)) for r, c in self.shapes_out]  # C order (c, r) = column-major (r, c)
        resv = (ctypes.c_void_p * self.n_res)()
        for i, o in enumerate(outs):
            resv[i] = address(o) if o.size else None
        iw, w = np.zeros_like(self.iw), np.zeros_like(self.w)   # per call: calls in threads overlap
        rc = self.fn(argv, resv, address(iw), address(w), 0)
        if rc:  # pragma: no cover - generated code returns 0
            raise RuntimeError(f"the compiled function {self.F.name()} returned {rc}")
        return [o.T for o in outs]


def address(a: np.ndarray) -> int:
    """The address of a C-contiguous array's data, through the buffer protocol (a quarter of the time of
    ``a.ctypes.data``, which builds a ctypes object per call); empty and read-only arrays through ``.ctypes``."""
    if a.size and a.flags.writeable:
        try:
            return ctypes.addressof(ctypes.c_char.from_buffer(a.data))
        except (ValueError, TypeError, BufferError):   # pragma: no cover - not C-contiguous
            pass
    return a.ctypes.data

