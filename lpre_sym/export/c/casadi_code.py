"""CasADi's generated C made embeddable: file-local bodies, C literals, single precision (times kept double).

:func:`_casadi_code` reduces CasADi's code of a list of Functions to its
helpers and static bodies (its exported API would clash between two models
linked together); the rest are the small C-text helpers every emitter uses.
"""

from __future__ import annotations

import re
from typing import List, Sequence, Tuple

import casadi as ca
import numpy as np

from ...errors import CompilerError

__all__ = []


def _cse(f: ca.Function) -> ca.Function:
    """``f`` rebuilt with common subexpressions merged (CasADi's ``cse`` option; SX only)."""
    if not f.is_a("SXFunction"):
        return f
    xs = f.sx_in()
    return ca.Function(f.name(), xs, f.call(xs), f.name_in(), f.name_out(), {"cse": True})


def _body_scalars(code: str, body: str) -> int:
    """Number of ``casadi_real`` scalars a generated body declares (its stack frame at -O0)."""
    m = re.search(r"^static int " + body + r"\(.*?\n(.*?)^\}", code, flags=re.M | re.S)
    if not m:
        return 0
    decl = re.findall(r"^\s*casadi_real ((?:a\d+(?:, )?)+);", m.group(1), flags=re.M)
    return sum(d.count("a") for d in decl)


def _casadi_code(funs: Sequence[ca.Function], prefix: str) -> Tuple[str, List[str]]:
    """CasADi's C for ``funs`` reduced to its helpers and static bodies; returns (code, body names in order).

    CasADi's exported API (``f_n_in``, ``f_sparsity_out``, ...) is dropped: our wrappers call the
    bodies directly, and the exported symbols would clash between two models linked together.
    """
    cg = ca.CodeGenerator(f"{prefix}casadi.c", {
        "with_header": False, "main": False, "mex": False, "cpp": False, "verbose": False,
        "casadi_real": "double", "casadi_int": "int", "prefix": prefix, "with_export": True,
    })
    for f in funs:
        cg.add(_cse(f))
    text = cg.dump()
    layout_error = CompilerError(f"unexpected layout of CasADi {ca.CasadiMeta.version()}'s generated code; "
                                 "this version is not supported by lpre_sym's code generator")
    cut = text.find("/* Configuration this file was compiled with */")
    if cut < 0:
        raise layout_error
    preamble = text[:cut]
    head = r"static int (casadi_f\d+)\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, casadi_real\* w, int mem\) \{\n"
    bodies = [(m.group(1), m.group(0)) for m in re.finditer("^" + head + r".*?^\}\n", text, flags=re.M | re.S)]
    if len(bodies) != len(funs):
        raise layout_error
    parts = [preamble]
    for nm, body in bodies:
        if re.search(r"\bcasadi_s\d+\b", body):
            raise layout_error
        body = re.sub("^" + head, lambda m: m.group(0) + "  (void)arg; (void)res; (void)iw; (void)w; (void)mem;\n",
                      body, count=1, flags=re.M)
        # our callers pass every argument and result (an empty one is never read or written):
        # no NULL test per element
        body = re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", body)
        body = re.sub(r"if \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)", r"\2", body)
        parts.append(body + "\n")
    code = "".join(parts)
    code = re.sub(r"^#define casadi_s\d+ CASADI_PREFIX\(s\d+\)\n", "", code, flags=re.M)
    # CasADi's helpers (casadi_sq, casadi_fmax, ...) become file-local
    code = re.sub(r"^(casadi_real|casadi_int|void|int) (casadi_[a-z0-9_]+)\(", r"static \1 \2(", code, flags=re.M)
    if re.search(r"#include\s*<(?!math\.h>)", code):
        raise CompilerError("CasADi's code includes a header other than <math.h>; cannot make it self-contained")
    return code, [nm for nm, _ in bodies]


def _cstr(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _cnum(v: float) -> str:
    v = float(v)
    if np.isnan(v):
        return "NAN"
    if np.isinf(v):
        return "HUGE_VAL" if v > 0 else "(-HUGE_VAL)"
    r = repr(v)
    return r if ("." in r or "e" in r) else r + ".0"


def _array(ctype: str, name: str, items: Sequence[str], pad: str) -> str:
    body = ", ".join(items) if items else pad
    return f"{ctype} {name}[] = {{{body}}};\n"


#: The brackets of C text a single-precision build keeps as written (:func:`_keep`): times stay double.
_KEEP_OPEN, _KEEP_CLOSE = "@t", "@"

_C_TOKENS = re.compile(r'(/\*.*?\*/|"(?:\\.|[^"\\])*"|//[^\n]*|@t[^@\n]*@)', re.S)


_C_FLOAT_LITERAL = re.compile(r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")


def _keep(text: str) -> str:
    """C text that :func:`_single` leaves as written (a time's ``double``, a time's literal); every
    emitted file goes through :func:`_unkeep`, which drops the brackets."""
    return f"{_KEEP_OPEN}{text}{_KEEP_CLOSE}"


def _tnum(v: float) -> str:
    """A C literal of a time, s (or of a fraction of a step): double in every build."""
    return _keep(_cnum(v))


def _unkeep(text: str) -> str:
    """The C text with the brackets of :func:`_keep` removed (comments and strings left alone)."""
    parts = _C_TOKENS.split(text)
    for i in range(1, len(parts), 2):
        tok = parts[i]
        if tok.startswith(_KEEP_OPEN) and tok.endswith(_KEEP_CLOSE):
            parts[i] = tok[len(_KEEP_OPEN):-len(_KEEP_CLOSE)]
    return "".join(parts)


def _single(text: str) -> str:
    """The generated C in single precision: every ``double`` a ``float``, every floating literal an
    ``f`` literal (no silent promotion to double), ``<tgmath.h>`` (C++: ``<math.h>``, overloaded) so
    that sqrt, pow, sin, fmax, ... take their float versions, ``HUGE_VALF``. Comments, string literals
    and the text of :func:`_keep` (the times, double in every build) are left alone."""
    parts = _C_TOKENS.split(text)
    for i in range(0, len(parts), 2):
        seg = re.sub(r"\bdouble\b", "float", parts[i])
        seg = _C_FLOAT_LITERAL.sub(r"\1f", seg)
        seg = re.sub(r"\bHUGE_VAL\b", "HUGE_VALF", seg)
        parts[i] = seg.replace("#include <math.h>", _FLOAT_MATH)
    return "".join(parts)


#: The math header of a single-precision build: C's type-generic one; a C++ compiler's <math.h> has the
#: float overloads already (and its <tgmath.h> would take isfinite out of the global namespace).
_FLOAT_MATH = "#ifdef __cplusplus\n#include <math.h>\n#else\n#include <tgmath.h>\n#endif"


def _work_decl(funs, U):
    """Local work arrays of a direct call (none when the bodies need none)."""
    sz_iw = max([int(f.sz_iw()) for f in funs] + [0])
    sz_w = max([int(f.sz_w()) for f in funs] + [0])
    decl, iw, w = "", "0", "0"
    if sz_iw:
        decl += f"  casadi_int iw[{sz_iw}];\n"
        iw = "iw"
    if sz_w:
        decl += f"  casadi_real w[{sz_w}];\n"
        w = "w"
    return decl, iw, w, 8 * sz_w + 4 * sz_iw

