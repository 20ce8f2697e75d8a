"""Linear multistep steps in C: the starter's stages or the multistep formula, chosen per step."""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...integrate.multistep import _newton_residual
from .casadi_code import _body_scalars, _casadi_code, _cnum, _work_decl
from .common import _c_clock, _c_limits, _c_newton, _c_nonfinite_exit, _Kernel, _lu_solve_c, _z_newton_function
from .target import _Target

__all__ = []


@dataclass
class _Bodies:
    """The names of the CasADi bodies a multistep step calls ("": not generated) and their work arrays."""

    f_rhs: str
    f_newton: str
    f_out: str
    f_implicit: str
    iw: str
    w: str

    def call(self, body: str) -> str:
        """The C statement that calls ``body`` with the step's arg, res and work arrays."""
        return f"  {body}(arg, res, {self.iw}, {self.w}, 0);\n"


def _z_by_newton(t: _Target) -> bool:
    """Whether the step iterates the algebraic variables by Newton (an implicit one-step formula solves
    z with x instead)."""
    lmm = t.stepper.method
    return bool(t.nz) and (int(lmm.steps) > 1 or not lmm.implicit)


def _newton_formula(t: _Target) -> bool:
    """Whether the formula is solved by Newton iterations: an implicit one with unknowns (a model without
    states or algebraic variables has nothing to solve, and ISO C has no empty arrays)."""
    return bool(t.stepper.method.implicit) and t.nx + t.nz > 0


def _input_column(t: _Target, cf) -> int:
    """The input column of the stage time t + cf h (0 when the inputs are held over the step)."""
    return 0 if t.nucol == 1 else {0.0: 0, 0.5: 1, 1.0: 2}[float(cf)]


def _ms_functions(t: _Target) -> list:
    """The CasADi Functions of the step, in the order of their bodies: the right-hand side, the Newton
    iteration of z (see :func:`_z_by_newton`), the outputs, the implicit formula's residual and Jacobian."""
    st = t.stepper
    s, lmm = st.system, st.method
    args = [s.x, s.z, s.u, s.p]
    funs = [ca.Function("rhs", args, [s.f], ["x", "z", "u", "p"], ["f"])]
    if _z_by_newton(t):
        funs.append(_z_newton_function(s, st.newton_tol))
    if t.ny:
        funs.append(ca.Function("out", args, [s.y], ["x", "z", "u", "p"], ["y"]))
    if _newton_formula(t):
        R = _newton_residual(s, float(lmm.beta[int(lmm.steps)]) * float(t.h))
        w_, kn_, u_, p_ = R.sx_in()
        r_, J_ = R.call([w_, kn_, u_, p_])
        funs.append(ca.Function("implicit", [w_, kn_, u_, p_], [r_, ca.densify(J_)], ["w", "known", "u", "p"],
                                ["r", "J"]))
    return funs


def _ms_newton(t: _Target, b: _Bodies, xname: str, ucol: int) -> str:
    """The C of the Newton iterations of z at ``xname`` inside a branch of the step (indented by four)."""
    return _c_newton(t.name.upper(), b.f_newton, b.iw, b.w, t.stepper.newton_iters, xname, ucol,
                     indent="    ", set_z_arg=True)


def _ms_advance_head(t: _Target, decl: str) -> str:
    """The C that opens NAME_advance: its locals (the derivative, the starter's stages, z and Newton's
    scratch, the call arrays) and z from the history."""
    N, U = t.name, t.name.upper()
    k, ns = int(t.stepper.method.steps), int(t.stepper.starter.stages)
    nxd = f"{U}_DIM({U}_NX)"
    c = [f"static int {N}_advance({N}_instance *inst, const double *u, const double *p, double *x_next) {{\n"
         f"  const double *x = inst->x;\n  double *hist = inst->hist;\n"
         f"  double fn[{nxd}];\n"]
    if k > 1:
        c += [f"  double k{i}[{nxd}];\n" for i in range(1, ns)]
        if ns > 1:
            c.append(f"  double xs[{nxd}];\n")
    if t.nz:
        c.append(f"  double z[{U}_DIM({U}_NZ)];\n"
                 + (f"  double zn[{U}_DIM({U}_NZ)], ez = 0.0;\n" if _z_by_newton(t) else ""))
    c.append(f"  const casadi_real *arg[4];\n  casadi_real *res[2];\n{decl}"
             f"  int i, it, bad = 0, newton_bad = 0, departing = 0, arrived = 0, start;\n  double c;\n"
             "  (void)it;\n")
    if t.nz:
        c.append(f"  for (i = 0; i < {U}_NZ; ++i) z[i] = hist[{t.stepper.hist_slices['z'].start} + i];\n")
    c.append("  arg[1] = " + ("z" if t.nz else "0") + ";\n  arg[3] = p;\n")
    return "".join(c)


def _ms_derivative(t: _Target, b: _Bodies) -> str:
    """The C of the derivative fn at the current point (0 for a state resting at a stop, where a state
    departing from one sets ``departing``) and of ``start``: whether the starter takes this step."""
    k = int(t.stepper.method.steps)
    c = ["  arg[0] = x; arg[2] = u; res[0] = fn;\n" + b.call(b.f_rhs)]
    for i, lo, hi in t.limits:
        c.append(f"  {{  /* {t.x_names[i]} */\n    int rest = 0;\n    double v = fn[{i}];\n")
        if math.isfinite(lo):
            c.append(f"    if (x[{i}] <= {_cnum(lo)}) {{ if (v <= 0.0) rest = 1; if (v > 0.0) departing = 1; }}\n")
        if math.isfinite(hi):
            c.append(f"    if (x[{i}] >= {_cnum(hi)}) {{ if (v >= 0.0) rest = 1; if (v < 0.0) departing = 1; }}\n")
        c.append(f"    if (rest) fn[{i}] = 0.0;\n  }}\n")
    c.append(f"  c = departing ? 1.0 : hist[{t.stepper.hist_slices['count'].start}];\n"
             f"  start = c < {_cnum(k - 0.5)};\n")
    return "".join(c)


def _ms_starter(t: _Target, b: _Bodies) -> str:
    """The C of the starter's branch (its Runge–Kutta stages to x_next, each with z by Newton) and the
    opening of the formula's branch; for a one-step formula only the opening of its block."""
    U = t.name.upper()
    st = t.stepper
    lmm, tab = st.method, st.starter
    k, h, ns = int(lmm.steps), float(t.h), int(tab.stages)
    if k == 1:
        return "  {  /* the one-step formula: " + lmm.name + " (no starter) */\n"
    A, bw, cs = np.asarray(tab.A, float), np.asarray(tab.b, float), np.asarray(tab.c, float)
    kname = lambda j: "fn" if j == 0 else f"k{j}"  # noqa: E731
    c = ["  if (start) {  /* the starter: " + tab.name + " */\n"]
    for i in range(1, ns):
        terms = "".join(f" + {_cnum(float(A[i, j]) * h)} * {kname(j)}[i]" for j in range(i) if float(A[i, j]) != 0.0)
        c.append(f"    for (i = 0; i < {U}_NX; ++i) xs[i] = x[i]{terms};\n")
        if t.nz:
            c.append(_ms_newton(t, b, "xs", _input_column(t, cs[i])))
        c.append(f"    arg[0] = xs; arg[2] = u + {U}_NU * {_input_column(t, cs[i])}; res[0] = k{i};\n  "
                 + b.call(b.f_rhs))
    terms = "".join(f" + {_cnum(float(bw[j]) * h)} * {kname(j)}[i]" for j in range(ns) if float(bw[j]) != 0.0)
    c.append(f"    for (i = 0; i < {U}_NX; ++i) x_next[i] = x[i]{terms};\n")
    if t.nz:
        c.append(_ms_newton(t, b, "x_next", _input_column(t, 1.0)))
    c.append("  } else {  /* the multistep formula: " + lmm.name + " */\n")
    return "".join(c)


def _ms_known_part(t: _Target) -> str:
    """The C expression (of the loop index i) of the formula's known part, sum over the past points of
    h beta_j f_j - alpha_j x_j, from the history (x_{n-k+1+j}, f_{n-k+1+j} in slot k - 2 - j) and x, fn."""
    st = t.stepper
    lmm, sl = st.method, st.hist_slices
    k, h, nx = int(lmm.steps), float(t.h), t.nx
    o_x, o_f = sl["x_past"].start, sl["f_past"].start
    expr = "0.0"
    for j in range(k):
        xj = "x[i]" if j == k - 1 else f"hist[{o_x + (k - 2 - j) * nx} + i]"
        fj = "fn[i]" if j == k - 1 else f"hist[{o_f + (k - 2 - j) * nx} + i]"
        if lmm.alpha[j] != 0.0:
            expr = f"{expr} - {_cnum(float(lmm.alpha[j]))} * {xj}"
        if lmm.beta[j] != 0.0:
            expr = f"{expr} + {_cnum(float(lmm.beta[j]) * h)} * {fj}"
    return expr


def _ms_formula(t: _Target, b: _Bodies) -> str:
    """The C of the formula's branch, closed: x_next by the explicit formula (then z by Newton), or by
    Newton iterations of the implicit formula on (x, z) with the dense LU from the Euler predictor."""
    N, U = t.name, t.name.upper()
    st = t.stepper
    nz, expr, uend = t.nz, _ms_known_part(t), _input_column(t, 1.0)
    if not _newton_formula(t):
        return (f"    for (i = 0; i < {U}_NX; ++i) x_next[i] = {expr};\n"
                + (_ms_newton(t, b, "x_next", uend) if nz else "") + "  }\n")
    nw = t.nx + nz
    return (f"    double *w = inst->ms_w, *r = inst->ms_r, *J = inst->ms_J, *kn = inst->ms_kn;\n"
            f"    for (i = 0; i < {U}_NX; ++i) kn[i] = {expr};\n"
            f"    for (i = 0; i < {U}_NX; ++i) w[i] = x[i] + {_cnum(float(t.h))} * fn[i];  /* Euler predictor */\n"
            + (f"    for (i = 0; i < {U}_NZ; ++i) w[{U}_NX + i] = z[i];\n" if nz else "") +
            f"    arg[0] = w; arg[1] = kn; arg[2] = u + {U}_NU * {uend}; res[0] = r; res[1] = J;\n"
            f"    for (it = 0; it < {int(st.newton_iters)}; ++it) {{\n"
            f"      {b.call(b.f_implicit).strip()}\n"
            f"      {N}_lu_solve({nw}, J, r);\n"
            f"      for (i = 0; i < {nw}; ++i) w[i] -= r[i];\n    }}\n"
            f"    for (i = 0; i < {nw}; ++i) if (fabs(r[i]) - {_cnum(float(st.newton_tol))} * (1.0 + fabs(w[i])) > 0.0)"
            f" newton_bad = 1;\n"
            f"    for (i = 0; i < {U}_NX; ++i) x_next[i] = w[i];\n"
            + (f"    for (i = 0; i < {U}_NZ; ++i) z[i] = w[{U}_NX + i];\n" if nz else "") +
            "    arg[1] = " + ("z" if nz else "0") + ";\n  }\n")


def _ms_checks(t: _Target, b: _Bodies) -> str:
    """The C after the branches: the finiteness check of x_next, z and the outputs at the unclamped point
    (as the Python step checks them), the limits with ``arrived`` (the outputs again if they clamp) and,
    for a k-step formula, ``arrived`` when a state leaves a stop too (both restart the history)."""
    U = t.name.upper()
    nz, k, uend = t.nz, int(t.stepper.method.steps), _input_column(t, 1.0)
    c = [f"  for (i = 0; i < {U}_NX; ++i) bad |= !isfinite(x_next[i]);\n"]
    if nz:
        c.append(f"  for (i = 0; i < {U}_NZ; ++i) bad |= !isfinite(z[i]);\n")
    if t.ny:
        c.append(f"  arg[0] = x_next; arg[1] = {'z' if nz else '0'}; arg[2] = u + {U}_NU * {uend}; res[0] = inst->y;\n"
                 + b.call(b.f_out) + f"  for (i = 0; i < {U}_NY; ++i) bad |= !isfinite(inst->y[i]);\n")
    c.append(_c_nonfinite_exit(t.name, nz))
    c.append(_c_limits(t.limits, arrived=True))
    if t.limits and t.ny:
        c.append("  arg[0] = x_next; res[0] = inst->y;\n" + b.call(b.f_out))
    if k > 1 and t.limits:
        conds = []
        for i, lo, hi in t.limits:
            if math.isfinite(lo):
                conds.append(f"(x[{i}] <= {_cnum(lo)} && x_next[{i}] > {_cnum(lo)})")
            if math.isfinite(hi):
                conds.append(f"(x[{i}] >= {_cnum(hi)} && x_next[{i}] < {_cnum(hi)})")
        c.append(f"  if (!start && ({' || '.join(conds)})) arrived = 1;\n")
    return "".join(c)


def _ms_history_update(t: _Target) -> str:
    """The C that closes NAME_advance: the history shifted by one step (x_{n-1} <- x_n, f_{n-1} <- f_n,
    ...), z, the valid-point count and the starter counters stored, the new state and time."""
    N, U = t.name, t.name.upper()
    sl = t.stepper.hist_slices
    k, nx = int(t.stepper.method.steps), t.nx
    o_x, o_f, o_z = sl["x_past"].start, sl["f_past"].start, sl["z"].start
    c = []
    if k > 1:
        c.append(f"  for (i = {(k - 1) * nx} - 1; i >= {nx}; --i) {{\n"
                 f"    hist[{o_x} + i] = hist[{o_x} + i - {nx}];\n"
                 f"    hist[{o_f} + i] = hist[{o_f} + i - {nx}];\n  }}\n"
                 f"  for (i = 0; i < {U}_NX; ++i) {{\n    hist[{o_x} + i] = x[i];\n    hist[{o_f} + i] = fn[i];\n  }}\n")
    if t.nz:
        c.append(f"  for (i = 0; i < {U}_NZ; ++i) inst->z[i] = hist[{o_z} + i] = z[i];\n")
    c.append(f"  hist[{sl['count'].start}] = arrived ? 1.0 : fmin(c + 1.0, {_cnum(float(k))});\n"
             f"  if (start) {{\n    hist[{sl['starter_steps'].start}] += 1.0;\n"
             f"    if (c < 1.5) hist[{sl['starts'].start}] += 1.0;\n  }}\n"
             f"  for (i = 0; i < {U}_NX; ++i) inst->x[i] = x_next[i];\n"
             + _c_clock(N) +
             f"  return newton_bad ? {U}_NEWTON : {U}_OK;\n}}\n\n")
    return "".join(c)


def _multistep_kernel(t: _Target) -> _Kernel:
    """A linear multistep step in C: the starter's stages or the multistep formula, chosen per step.

    The same arithmetic, in the same order, as :mod:`lpre_sym.integrate.multistep`'s step: the derivative at the
    current point (0 for a state resting at a stop), the starter while fewer than k points are valid,
    else the formula (explicit, or Newton iterations with a dense LU for an implicit method), the
    finiteness check, the limits (reaching a stop restarts the history), the history shifted by one.
    """
    N, U = t.name, t.name.upper()
    st = t.stepper
    lmm, tab = st.method, st.starter
    k, nx, nz = int(lmm.steps), t.nx, t.nz
    funs = _ms_functions(t)
    extra = [f for f in (t.zsolve, t.hist0) if f is not None]
    code, names = _casadi_code(funs + extra, f"{N}_cs_")
    it_names = iter(names)
    f_rhs = next(it_names)
    f_newton = next(it_names) if _z_by_newton(t) else ""
    f_out = next(it_names) if t.ny else ""
    f_implicit = next(it_names) if _newton_formula(t) else ""
    roles = {}
    if t.zsolve is not None:
        roles["zsolve"] = next(it_names)
    if t.hist0 is not None:
        roles["hist0"] = next(it_names)
    decl, iw, w, wbytes = _work_decl(funs, U)
    b = _Bodies(f_rhs=f_rhs, f_newton=f_newton, f_out=f_out, f_implicit=f_implicit, iw=iw, w=w)
    advance = ((_lu_solve_c(f"{N}_lu_solve") if _newton_formula(t) else "") + _ms_advance_head(t, decl)
               + _ms_derivative(t, b) + _ms_starter(t, b) + _ms_formula(t, b) + _ms_checks(t, b)
               + _ms_history_update(t))
    nw = nx + nz
    fields, fbytes = "", 0
    if _newton_formula(t):
        fields = (f"  double ms_w[{nw}], ms_r[{nw}], ms_kn[{U}_DIM({U}_NX)];  /* Newton of the implicit step */\n"
                  f"  double ms_J[{nw * nw}];\n")
        fbytes = 8 * (2 * nw + max(nx, 1) + nw * nw)
    frame = (8 * (max(nx, 1) * (int(tab.stages) + 1) + 3 * max(nz, 1) + 2) + 64 + wbytes + 256
             + max(8 * _body_scalars(code, f) + 256 for f in names[:len(funs)]) + (256 if _newton_formula(t) else 0))
    kind = (f"the {lmm.label} formula" + (f" and its {tab.name} starter" if k > 1 else "")
            + " as C loops around CasADi's right-hand side"
            + ("\n * (Newton iterations with a dense LU for the implicit step)" if _newton_formula(t) else ""))
    return _Kernel(code=code, advance=advance, bodies=roles, ring=None, hist_next=False, frame=frame,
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
               if _newton_formula(t) else ""))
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

