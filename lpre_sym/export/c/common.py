"""The C every step emitter shares: the kernel record, the finiteness exit, the limits, the Newton iterations.

One emission of each piece: the physical limits (:func:`_c_limits`, with the
"reached a stop" test the multistep history needs), the exit of a non-finite
step (before the limits, which would clamp a NaN to a bound), the unrolled
Newton iterations of the algebraic variables (:func:`_c_newton`) and a dense
LU solve (:func:`_lu_solve_c`, also the model-exchange FMU's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

import casadi as ca

from ...core.graph_newton import newton_update
from .casadi_code import _cnum

__all__ = []


@dataclass
class _Kernel:
    """The step-specific part of the generated C (the rest is shared by both emitters)."""

    code: str                  # CasADi-generated helpers and bodies
    advance: str               # the static NAME_advance function
    bodies: Dict[str, str]     # role -> body name ("zsolve", "hist0")
    ring: Optional[Any]       # an rk._Ring: the history as ring buffers
    hist_next: bool            # the instance needs a second history buffer
    frame: int                 # stack bound of NAME_advance and what it calls, bytes
    storage: str
    kind: str
    fields: str = ""           # extra members of the instance struct (the kernel's scratch memory)
    fields_bytes: int = 0
    init: str = ""             # C at the end of NAME_init (after the algebraic start), before its checks
    init_funs: Tuple = ()      # ((body, Function), ...) the init calls through NAME_call
    delay_text: str = ""       # the header's paragraph on the exact delays (default: the shift registers')
    history_set: str = ""      # C at the end of NAME_set_history (after the history is replaced)


def _z_newton_function(s, newton_tol: float) -> ca.Function:
    """One Newton iteration of the algebraic variables, ``(x, z, u, p) -> (z_new, err)`` (err > 0: the
    increment is above ``newton_tol`` relative), as the loop kernels call it."""
    zn, err = newton_update(s.g, s.z, float(newton_tol))
    return ca.Function("newton", [s.x, s.z, s.u, s.p], [zn, err], ["x", "z", "u", "p"], ["z_new", "err"])


def _c_clock(N: str, indent: str = "  ") -> str:
    """The C that counts the step and sets the time from the count (in NAME_time: double in every build)."""
    return f"{indent}inst->steps += 1;\n{indent}inst->t = inst->t0 + ({N}_time)inst->steps * {N.upper()}_H;\n"


def _c_nonfinite_exit(N: str, nz: int) -> str:
    """The C that stores a non-finite step (before the limits: fmax/fmin would turn a NaN into a bound)
    and returns NONFINITE."""
    U = N.upper()
    return (f"  if (bad) {{  /* before the limits: fmax/fmin would turn a NaN into a bound */\n"
            f"    for (i = 0; i < {U}_NX; ++i) inst->x[i] = x_next[i];\n"
            + (f"    for (i = 0; i < {U}_NZ; ++i) inst->z[i] = z[i];\n" if nz else "")
            + _c_clock(N, "    ") +
            f"    return {U}_NONFINITE;\n  }}\n")


def _c_limits(limits, arrived: bool = False) -> str:
    """The C that clamps x_next to the states' limits; with ``arrived``, also sets ``arrived = 1`` when a
    state reaches a stop in this step (from x)."""
    out = []
    for i, lo, hi in limits:
        v = f"x_next[{i}]"
        for bound, op, cmp_new, cmp_old in ((lo, "fmax", "<", ">"), (hi, "fmin", ">", "<")):
            if math.isfinite(bound):
                b = _cnum(bound)
                if arrived:
                    out.append(f"  if ({v} {cmp_new} {b} && x[{i}] {cmp_old} {b}) arrived = 1;\n")
                out.append(f"  {v} = {op}({v}, {b});\n")
    return "".join(out)


def _lu_solve_c(fname: str) -> str:
    """C of ``static void FNAME(int n, double *A, double *b)``: A w = b in place by LU with partial pivoting.

    Shared by the implicit multistep kernel and the model-exchange FMU (:func:`lpre_sym.fmu`).
    """
    return (
        f"/* A w = b in place, A column-major n x n (LU with partial pivoting; a zero pivot gives a\n"
        f" * non-finite w, which the caller reports) */\n"
        f"static void {fname}(int n, double *A, double *b) {{\n"
        f"  int i, j, c;\n"
        f"  for (c = 0; c < n; ++c) {{\n"
        f"    int piv = c;\n    double big = fabs(A[c + c * n]), tmp;\n"
        f"    for (i = c + 1; i < n; ++i) if (fabs(A[i + c * n]) > big) {{ big = fabs(A[i + c * n]); piv = i; }}\n"
        f"    if (piv != c) {{\n"
        f"      for (j = 0; j < n; ++j) {{ tmp = A[c + j * n]; A[c + j * n] = A[piv + j * n]; A[piv + j * n] = tmp; }}\n"
        f"      tmp = b[c]; b[c] = b[piv]; b[piv] = tmp;\n    }}\n"
        f"    for (i = c + 1; i < n; ++i) {{\n"
        f"      double l = A[i + c * n] / A[c + c * n];\n"
        f"      if (l == 0.0) continue;\n"
        f"      for (j = c + 1; j < n; ++j) A[i + j * n] -= l * A[c + j * n];\n"
        f"      b[i] -= l * b[c];\n    }}\n  }}\n"
        f"  for (c = n - 1; c >= 0; --c) {{\n"
        f"    double v = b[c];\n    for (j = c + 1; j < n; ++j) v -= A[c + j * n] * b[j];\n"
        f"    b[c] = v / A[c + c * n];\n  }}\n}}\n\n"
    )



def _c_newton(U: str, f_newton: str, iw: str, w: str, iters: int, xname: str, ucol: int, *,
              indent: str = "  ", set_z_arg: bool = False) -> str:
    """The C of the unrolled Newton iterations of the algebraic variables at the state ``xname``: ``iters``
    calls of the Newton body ``f_newton`` (work arrays ``iw``, ``w``) with the inputs of column ``ucol``,
    each copying zn into z, then ``newton_bad = 1`` if the last increment was above the tolerance; every
    line starts with ``indent``, and with ``set_z_arg`` the first also points arg[1] at z."""
    p = indent
    z_arg = " arg[1] = z;" if set_z_arg else ""
    return (f"{p}arg[0] = {xname};{z_arg} arg[2] = u + {U}_NU * {ucol}; res[0] = zn; res[1] = &ez;\n"
            f"{p}for (it = 0; it < {int(iters)}; ++it) {{\n"
            f"{p}  {f_newton}(arg, res, {iw}, {w}, 0);\n"
            f"{p}  for (i = 0; i < {U}_NZ; ++i) z[i] = zn[i];\n"
            f"{p}}}\n"
            f"{p}if (ez > 0.0) newton_bad = 1;\n")
