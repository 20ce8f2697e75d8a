"""Linear multistep steps in C: the starter's stages or the multistep formula, chosen per step."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ...integrate.multistep import _newton_residual
from .casadi_code import _body_scalars, _casadi_code, _cnum, _work_decl
from .common import _c_limits, _c_nonfinite_exit, _Kernel, _lu_solve_c, _z_newton_function
from .target import _Target

__all__ = []


def _multistep_kernel(t: _Target) -> _Kernel:
    """A linear multistep step in C: the starter's stages or the multistep formula, chosen per step.

    The same arithmetic, in the same order, as :mod:`lpre_sym.integrate.multistep`'s step: the derivative at the
    current point (0 for a state resting at a stop), the starter while fewer than k points are valid,
    else the formula (explicit, or Newton iterations with a dense LU for an implicit method), the
    finiteness check, the limits (reaching a stop restarts the history), the history shifted by one.
    """
    N, U = t.name, t.name.upper()
    st = t.stepper
    s = st.system
    lmm, tab = st.method, st.starter
    k, h, nx, nz = int(lmm.steps), float(t.h), t.nx, t.nz
    sl = st.hist_slices
    o_x, o_f, o_z = sl["x_past"].start, sl["f_past"].start, sl["z"].start
    o_c, o_ns, o_nst = sl["count"].start, sl["starter_steps"].start, sl["starts"].start
    col = (lambda cf: 0) if t.nucol == 1 else (lambda cf: {0.0: 0, 0.5: 1, 1.0: 2}[float(cf)])
    args = [s.x, s.z, s.u, s.p]
    funs = [ca.Function("rhs", args, [s.f], ["x", "z", "u", "p"], ["f"])]
    z_newton = bool(nz) and (k > 1 or not lmm.implicit)   # an implicit one-step formula solves z with x
    if z_newton:
        funs.append(_z_newton_function(s, st.newton_tol))
    if t.ny:
        funs.append(ca.Function("out", args, [s.y], ["x", "z", "u", "p"], ["y"]))
    nw = nx + nz
    if lmm.implicit:
        R = _newton_residual(s, float(lmm.beta[k]) * h)
        w_, kn_, u_, p_ = R.sx_in()
        r_, J_ = R.call([w_, kn_, u_, p_])
        funs.append(ca.Function("implicit", [w_, kn_, u_, p_], [r_, ca.densify(J_)], ["w", "known", "u", "p"],
                                ["r", "J"]))
    extra = [f for f in (t.zsolve, t.hist0) if f is not None]
    code, names = _casadi_code(funs + extra, f"{N}_cs_")
    it_names = iter(names)
    f_rhs = next(it_names)
    f_nwt = next(it_names) if z_newton else None
    f_out = next(it_names) if t.ny else None
    f_imp = next(it_names) if lmm.implicit else None
    roles = {}
    if t.zsolve is not None:
        roles["zsolve"] = next(it_names)
    if t.hist0 is not None:
        roles["hist0"] = next(it_names)
    decl, iw, w, wbytes = _work_decl(funs, U)
    call = lambda f: f"  {f}(arg, res, {iw}, {w}, 0);\n"  # noqa: E731
    nxd = f"{U}_DIM({U}_NX)"
    L = []
    a = L.append
    if lmm.implicit:
        a(_lu_solve_c(f"{N}_lu_solve"))
    a(f"static int {N}_advance({N}_instance *inst, const double *u, const double *p, double *x_next) {{\n"
      f"  const double *x = inst->x;\n  double *hist = inst->hist;\n"
      f"  double fn[{nxd}];\n")
    ns = int(tab.stages)
    if k > 1:
        for i in range(1, ns):
            a(f"  double k{i}[{nxd}];\n")
        if ns > 1:
            a(f"  double xs[{nxd}];\n")
    if nz:
        a(f"  double z[{U}_DIM({U}_NZ)];\n" + (f"  double zn[{U}_DIM({U}_NZ)], ez = 0.0;\n" if z_newton else ""))
    a(f"  const casadi_real *arg[4];\n  casadi_real *res[2];\n{decl}"
      f"  int i, it, bad = 0, newton_bad = 0, departing = 0, arrived = 0, start;\n  double c;\n")
    a("  (void)it;\n")
    if nz:
        a(f"  for (i = 0; i < {U}_NZ; ++i) z[i] = hist[{o_z} + i];\n")
    a("  arg[1] = " + ("z" if nz else "0") + ";\n  arg[3] = p;\n")

    def newton(xname, ucol):
        a(f"    arg[0] = {xname}; arg[1] = z; arg[2] = u + {U}_NU * {ucol}; res[0] = zn; res[1] = &ez;\n"
          f"    for (it = 0; it < {int(st.newton_iters)}; ++it) {{\n      {call(f_nwt).strip()}\n"
          f"      for (i = 0; i < {U}_NZ; ++i) z[i] = zn[i];\n    }}\n"
          f"    if (ez > 0.0) newton_bad = 1;\n")

    # the derivative at the current point; 0 for a state resting at a stop, a departure restarts
    a(f"  arg[0] = x; arg[2] = u; res[0] = fn;\n" + call(f_rhs))
    for i, lo, hi in t.limits:
        a(f"  {{  /* {t.x_names[i]} */\n    int rest = 0;\n    double v = fn[{i}];\n")
        if math.isfinite(lo):
            a(f"    if (x[{i}] <= {_cnum(lo)}) {{ if (v <= 0.0) rest = 1; if (v > 0.0) departing = 1; }}\n")
        if math.isfinite(hi):
            a(f"    if (x[{i}] >= {_cnum(hi)}) {{ if (v >= 0.0) rest = 1; if (v < 0.0) departing = 1; }}\n")
        a(f"    if (rest) fn[{i}] = 0.0;\n  }}\n")
    a(f"  c = departing ? 1.0 : hist[{o_c}];\n  start = c < {_cnum(k - 0.5)};\n")
    # the starter
    A, b, cs = np.asarray(tab.A, float), np.asarray(tab.b, float), np.asarray(tab.c, float)
    if k > 1:
        a("  if (start) {  /* the starter: " + tab.name + " */\n")
    kname = lambda j: "fn" if j == 0 else f"k{j}"  # noqa: E731
    for i in range(1, ns if k > 1 else 1):
        terms = "".join(f" + {_cnum(float(A[i, j]) * h)} * {kname(j)}[i]" for j in range(i) if float(A[i, j]) != 0.0)
        a(f"    for (i = 0; i < {U}_NX; ++i) xs[i] = x[i]{terms};\n")
        if nz:
            newton("xs", col(cs[i]))
        a(f"    arg[0] = xs; arg[2] = u + {U}_NU * {col(cs[i])}; res[0] = k{i};\n  " + call(f_rhs))
    if k > 1:
        terms = "".join(f" + {_cnum(float(b[j]) * h)} * {kname(j)}[i]" for j in range(ns) if float(b[j]) != 0.0)
        a(f"    for (i = 0; i < {U}_NX; ++i) x_next[i] = x[i]{terms};\n")
        if nz:
            newton("x_next", col(1.0))
        a("  } else {  /* the multistep formula: " + lmm.name + " */\n")
    else:
        a("  {  /* the one-step formula: " + lmm.name + " (no starter) */\n")
    al, be = lmm.alpha, lmm.beta

    def past(kind, j):   # x_{n-k+1+j} / f_{n-k+1+j}, j < k - 1: slot k - 2 - j of the history
        slot = k - 2 - j
        base = o_x if kind == "x" else o_f
        return f"hist[{base + slot * nx} + i]"
    expr = "0.0"
    for j in range(k):
        xj = "x[i]" if j == k - 1 else past("x", j)
        fj = "fn[i]" if j == k - 1 else past("f", j)
        if al[j] != 0.0:
            expr = f"{expr} - {_cnum(float(al[j]))} * {xj}"
        if be[j] != 0.0:
            expr = f"{expr} + {_cnum(float(be[j]) * h)} * {fj}"
    if lmm.implicit:
        a(f"    double *w = inst->ms_w, *r = inst->ms_r, *J = inst->ms_J, *kn = inst->ms_kn;\n"
          f"    for (i = 0; i < {U}_NX; ++i) kn[i] = {expr};\n"
          f"    for (i = 0; i < {U}_NX; ++i) w[i] = x[i] + {_cnum(h)} * fn[i];  /* Euler predictor */\n"
          + (f"    for (i = 0; i < {U}_NZ; ++i) w[{U}_NX + i] = z[i];\n" if nz else "") +
          f"    arg[0] = w; arg[1] = kn; arg[2] = u + {U}_NU * {col(1.0)}; res[0] = r; res[1] = J;\n"
          f"    for (it = 0; it < {int(st.newton_iters)}; ++it) {{\n"
          f"      {call(f_imp).strip()}\n"
          f"      {N}_lu_solve({nw}, J, r);\n"
          f"      for (i = 0; i < {nw}; ++i) w[i] -= r[i];\n    }}\n"
          f"    for (i = 0; i < {nw}; ++i) if (fabs(r[i]) - {_cnum(float(st.newton_tol))} * (1.0 + fabs(w[i])) > 0.0)"
          f" newton_bad = 1;\n"
          f"    for (i = 0; i < {U}_NX; ++i) x_next[i] = w[i];\n"
          + (f"    for (i = 0; i < {U}_NZ; ++i) z[i] = w[{U}_NX + i];\n" if nz else "") +
          f"    arg[1] = " + ("z" if nz else "0") + ";\n")
    else:
        a(f"    for (i = 0; i < {U}_NX; ++i) x_next[i] = {expr};\n")
        if nz:
            newton("x_next", col(1.0))
    a("  }\n")
    uend = col(1.0)
    # finiteness before the limits (the Python step checks x, z and y at the unclamped point)
    a(f"  for (i = 0; i < {U}_NX; ++i) bad |= !isfinite(x_next[i]);\n")
    if nz:
        a(f"  for (i = 0; i < {U}_NZ; ++i) bad |= !isfinite(z[i]);\n")
    if t.ny:
        a(f"  arg[0] = x_next; arg[1] = {'z' if nz else '0'}; arg[2] = u + {U}_NU * {uend}; res[0] = inst->y;\n"
          + call(f_out) + f"  for (i = 0; i < {U}_NY; ++i) bad |= !isfinite(inst->y[i]);\n")
    a(_c_nonfinite_exit(U, nz))
    a(_c_limits(t.limits, arrived=True))
    if t.limits and t.ny:
        a(f"  arg[0] = x_next; res[0] = inst->y;\n" + call(f_out))
    if k > 1 and t.limits:   # leaving a stop in a step of the formula restarts the history too
        conds = []
        for i, lo, hi in t.limits:
            if math.isfinite(lo):
                conds.append(f"(x[{i}] <= {_cnum(lo)} && x_next[{i}] > {_cnum(lo)})")
            if math.isfinite(hi):
                conds.append(f"(x[{i}] >= {_cnum(hi)} && x_next[{i}] < {_cnum(hi)})")
        a(f"  if (!start && ({' || '.join(conds)})) arrived = 1;\n")
    # the history, shifted by one step: x_{n-1} <- x_n, f_{n-1} <- f_n, ...
    if k > 1:
        a(f"  for (i = {(k - 1) * nx} - 1; i >= {nx}; --i) {{\n"
          f"    hist[{o_x} + i] = hist[{o_x} + i - {nx}];\n    hist[{o_f} + i] = hist[{o_f} + i - {nx}];\n  }}\n"
          f"  for (i = 0; i < {U}_NX; ++i) {{\n    hist[{o_x} + i] = x[i];\n    hist[{o_f} + i] = fn[i];\n  }}\n")
    if nz:
        a(f"  for (i = 0; i < {U}_NZ; ++i) inst->z[i] = hist[{o_z} + i] = z[i];\n")
    a(f"  hist[{o_c}] = arrived ? 1.0 : fmin(c + 1.0, {_cnum(float(k))});\n"
      f"  if (start) {{\n    hist[{o_ns}] += 1.0;\n    if (c < 1.5) hist[{o_nst}] += 1.0;\n  }}\n"
      f"  for (i = 0; i < {U}_NX; ++i) inst->x[i] = x_next[i];\n"
      f"  inst->steps += 1;\n  inst->t = inst->t0 + (double)inst->steps * {U}_H;\n"
      f"  return newton_bad ? {U}_NEWTON : {U}_OK;\n}}\n\n")
    fields, fbytes = "", 0
    if lmm.implicit:
        fields = (f"  double ms_w[{nw}], ms_r[{nw}], ms_kn[{U}_DIM({U}_NX)];  /* Newton of the implicit step */\n"
                  f"  double ms_J[{nw * nw}];\n")
        fbytes = 8 * (2 * nw + max(nx, 1) + nw * nw)
    frame = (8 * (max(nx, 1) * (ns + 1) + 3 * max(nz, 1) + 2) + 64 + wbytes + 256
             + max(8 * _body_scalars(code, f) + 256 for f in names[:len(funs)]) + (256 if lmm.implicit else 0))
    kind = (f"the {lmm.label} formula" + (f" and its {tab.name} starter" if k > 1 else "")
            + " as C loops around CasADi's right-hand side"
            + ("\n * (Newton iterations with a dense LU for the implicit step)" if lmm.implicit else ""))
    return _Kernel(code=code, advance="".join(L), bodies=roles, ring=None, hist_next=False, frame=frame,
                   storage="", kind=kind, fields=fields, fields_bytes=fbytes)


def _multistep_header(t: _Target) -> str:
    """The header's account of a multistep step: the formula, the starter, the history layout."""
    st = t.stepper
    lmm, k, sl = st.method, int(st.method.steps), st.hist_slices

    def combo(coef, v):
        idx = lambda j: "n" + (f"{j - k + 1:+d}" if j != k - 1 else "")  # noqa: E731
        return " + ".join(f"({c}) {v}_{{{idx(j)}}}" for j, c in enumerate(coef) if c != 0)
    rng = lambda key: f"[{sl[key].start}, {sl[key].stop})"  # noqa: E731
    text = (f" * Each step: the linear {k}-step method {lmm.label} (order {lmm.order}),\n"
            f" *   {combo(lmm.exact_alpha, 'x')} = h ({combo(lmm.exact_beta, 'f')}),\n"
            + (f" * solved for x_{{n+1}} by {st.newton_iters} Newton iterations (dense LU) from the Euler predictor;\n"
               if lmm.implicit else ""))
    if k == 1:
        return text + (f" * then the physical limits, the algebraic variables and outputs. A one-step formula needs\n"
                       f" * no past points and no starter; {t.name}_step takes one step of it.\n"
                       f" * History (hist, {t.nhist} doubles): z_n at {rng('z')}, then the valid-point count and the\n"
                       f" * starter counters (always 1, 0, 0: no starter).\n")
    return text + (
        f" * while fewer than {k} points are valid the starter {st.starter.name} takes the step (the first\n"
        f" * {k - 1} step(s) after {t.name}_init, and again after a state reaches or leaves a stop, where its\n"
        f" * derivative in the history is 0). Then the physical limits, the algebraic variables and outputs.\n"
        f" * History (hist, {t.nhist} doubles): x_{{n-1}}..x_{{n-{k - 1}}} at {rng('x_past')}, "
        f"f_{{n-1}}..f_{{n-{k - 1}}} at {rng('f_past')},\n"
        f" * z_n at {rng('z')}, valid points at {sl['count'].start}, starter steps at {sl['starter_steps'].start}, "
        f"starts at {sl['starts'].start}.\n"
        f" * {t.name}_step takes one starter step (it keeps no history); use the instance API for the method.\n")

