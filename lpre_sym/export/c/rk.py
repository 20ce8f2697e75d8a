"""Runge–Kutta steps in C: plain loops over the stages, or CasADi's code of the whole step graph.

Without exact delays, multirate groups or step-lagging, the stages, the
physical limits, the finiteness check and the Newton iterations of a DAE are
plain C loops around CasADi's right-hand side (:func:`_loop_kernel`);
otherwise the stepper's whole step graph is called (:func:`_graph_kernel`),
its shift registers recognised as ring buffers (:func:`_ring_structure`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import casadi as ca
import numpy as np

from .casadi_code import _body_scalars, _casadi_code, _cnum, _work_decl
from .common import _c_clock, _c_limits, _c_newton, _c_nonfinite_exit, _Kernel, _z_newton_function
from .target import _Target

__all__ = []


@dataclass
class _Ring:
    """The history as ring buffers, and the reduced step Function that uses it.

    Block b is ``hist[o_b : o_b + L_b]``; a shifting block holds a register,
    most recent first (``hist_next[o] = new``, ``hist_next[o + j] = hist[o + j - 1]``),
    stored as a ring: logical entry j is ``ring[o + (head_b + j) % L_b]``.
    A fixed block (``hist_next[o] = hist[o]``) never changes.
    """

    blocks: List[Tuple[int, int, bool]]   # (offset, length, shifts)
    taps: List[Tuple[int, int]]           # (block, logical position) of each sample one step reads
    fn: ca.Function                       # step_r(x, taps, u, p, t) -> (x_next, new, z_next, status, y_next)


def _ring_structure(fn: ca.Function) -> Optional[_Ring]:
    nh = int(fn.size1_in(1))
    if nh == 0:
        return None
    xs = fn.sx_in()
    outs = fn.call(xs)
    hist, hn = xs[1], outs[1]
    if hn.numel() != nh or not hn.is_dense():
        return None
    pos = {hist[i].element_hash(): i for i in range(nh)}
    src = [pos.get(hn[i].element_hash(), -1) if hn[i].is_symbolic() else -1 for i in range(nh)]
    blocks, i = [], 0
    while i < nh:
        if src[i] == i:
            blocks.append((i, 1, False))
            i += 1
        elif src[i] == -1:
            o = i
            i += 1
            while i < nh and src[i] == i - 1:
                i += 1
            blocks.append((o, i - o, True))
        else:
            return None
    shifting = [b for b in blocks if b[2]]
    new = ca.vertcat(*[hn[o] for o, _, _ in shifting]) if shifting else ca.SX(0, 1)
    others = ca.vertcat(outs[0], new, outs[2], outs[3], outs[4])
    used = sorted(set(ca.jacobian_sparsity(others, hist).get_col()))
    where = {}
    for b, (o, L, _) in enumerate(blocks):
        for j in range(L):
            where[o + j] = (b, j)
    taps = [where[r] for r in used]
    tap_sym = ca.vertcat(*[hist[r] for r in used]) if used else ca.SX.sym("taps", 0)
    fr = ca.Function("step_r", [xs[0], tap_sym, xs[2], xs[3], xs[4]], [outs[0], new, outs[2], outs[3], outs[4]],
                     ["x", "taps", "u", "p", "t"], ["x_next", "new", "z_next", "status", "y_next"])
    if fr.has_free():
        return None
    return _Ring(blocks=blocks, taps=taps, fn=fr)


def _loop_eligible(t: _Target) -> bool:
    """The loop emitter covers steps without exact delays, multirate groups or step-lagging."""
    st = t.stepper
    if st is None or t.nhist != t.nz or t.delays or getattr(st, "substeps", None) or getattr(st, "step_lag", ()):
        return False
    tab = getattr(st, "method", None)
    sl = getattr(st, "hist_slices", {})
    return (hasattr(tab, "A") and not t.frozen and (t.nz == 0 or sl.get("z") == slice(0, t.nz))
            and int(t.fn.size1_out(4)) == t.ny)


def _loop_kernel(t: _Target) -> _Kernel:
    """RK stages, limits, finiteness check as C loops around CasADi's right-hand side (and Newton step)."""
    N, U = t.name, t.name.upper()
    st = t.stepper
    s = st.system
    tab = st.method
    A, b, c = np.asarray(tab.A, float), np.asarray(tab.b, float), np.asarray(tab.c, float)
    h = float(t.h)
    ns = int(tab.stages)
    u_times = np.asarray(st.u_times, float)
    col = (lambda cf: 0) if st.input_mode == "hold" else (lambda cf: int(np.argmin(np.abs(u_times - cf))))
    args = [s.x, s.z, s.u, s.p]
    funs = [ca.Function("rhs", args, [s.f], ["x", "z", "u", "p"], ["f"])]
    if t.nz:
        funs.append(_z_newton_function(s, st.newton_tol))
    if t.ny:
        funs.append(ca.Function("out", args, [s.y], ["x", "z", "u", "p"], ["y"]))
    extra = [f for f in (t.zsolve, t.hist0) if f is not None]
    code, names = _casadi_code(funs + extra, f"{N}_cs_")
    f_rhs = names[0]
    f_nwt = names[1] if t.nz else ""
    f_out = names[1 + (1 if t.nz else 0)] if t.ny else None
    roles = {}
    rest = names[len(funs):]
    if t.zsolve is not None:
        roles["zsolve"] = rest.pop(0)
    if t.hist0 is not None:
        roles["hist0"] = rest.pop(0)
    decl, iw, w, wbytes = _work_decl(funs, U)
    call = lambda f: f"  {f}(arg, res, {iw}, {w}, 0);\n"  # noqa: E731
    L: List[str] = []
    a = L.append
    nxd = f"{U}_DIM({U}_NX)"
    a(f"static int {N}_advance({N}_instance *inst, const double *u, const double *p, double *x_next) {{\n"
      f"  const double *x = inst->x;\n")
    for i in range(ns):
        a(f"  double k{i}[{nxd}];\n")
    needs_xs = any(np.any(A[i, :i] != 0) for i in range(ns))
    if needs_xs:
        a(f"  double xs[{nxd}];\n")
    if t.nz:
        a(f"  double z[{U}_DIM({U}_NZ)], zn[{U}_DIM({U}_NZ)], ez = 0.0;\n  int it, newton_bad = 0;\n")
    a(f"  const casadi_real *arg[4];\n  casadi_real *res[2];\n{decl}  int i, bad = 0;\n")
    if t.nz:
        a(f"  for (i = 0; i < {U}_NZ; ++i) z[i] = inst->hist[i];\n")
    a("  arg[1] = " + ("z" if t.nz else "0") + ";\n  arg[3] = p;\n")

    for i in range(ns):
        terms = [(float(A[i, j]) * h, j) for j in range(i) if float(A[i, j]) != 0.0]
        a(f"  /* stage {i}: t + {float(c[i])!r} h */\n")
        if terms:
            expr = "x[i]" + "".join(f" + {_cnum(cij)} * k{j}[i]" for cij, j in terms)
            a(f"  for (i = 0; i < {U}_NX; ++i) xs[i] = {expr};\n")
            xname = "xs"
        else:
            xname = "x"
        ucol = col(float(c[i]))
        if t.nz:
            a(_c_newton(U, f_nwt, iw, w, st.newton_iters, xname, ucol))
        a(f"  arg[0] = {xname}; arg[2] = u + {U}_NU * {ucol}; res[0] = k{i};\n" + call(f_rhs))
    comb = []
    for j in range(ns):
        bj = float(b[j])
        if bj == 0.0:
            continue
        comb.append(f"k{j}[i]" if bj == 1.0 else f"{_cnum(bj)} * k{j}[i]")
    a(f"  for (i = 0; i < {U}_NX; ++i) {{\n"
      f"    x_next[i] = x[i] + {_cnum(h)} * ({' + '.join(comb) if comb else '0.0'});\n"
      f"    bad |= !isfinite(x_next[i]);\n  }}\n")
    a(_c_nonfinite_exit(N, 0))
    a(_c_limits(t.limits))
    uend = col(1.0)
    if t.nz:
        a(_c_newton(U, f_nwt, iw, w, st.newton_iters, "x_next", uend))
    if t.ny:
        a(f"  arg[0] = x_next; arg[2] = u + {U}_NU * {uend}; res[0] = inst->y;\n" + call(f_out))
    if t.nz:
        a(f"  for (i = 0; i < {U}_NZ; ++i) {{\n    inst->z[i] = inst->hist[i] = z[i];\n"
          f"    bad |= !isfinite(z[i]);\n  }}\n")
    if t.ny:
        a(f"  for (i = 0; i < {U}_NY; ++i) bad |= !isfinite(inst->y[i]);\n")
    a(f"  for (i = 0; i < {U}_NX; ++i) inst->x[i] = x_next[i];\n" + _c_clock(N) +
      f"  if (bad) return {U}_NONFINITE;\n")
    a(f"  return {'newton_bad ? ' + U + '_NEWTON : ' if t.nz else ''}{U}_OK;\n}}\n\n")
    frame = (8 * (max(t.nx, 1) * (ns + (1 if needs_xs else 0)) + 3 * max(t.nz, 1) + 1) + 48 + wbytes + 256
             + max(8 * _body_scalars(code, f) + 256 for f in names[:len(funs)]))
    return _Kernel(code=code, advance="".join(L), bodies=roles, ring=None, hist_next=False, frame=frame,
                   storage="", kind=f"C loops over the {ns} {t.method} stages around CasADi's right-hand side")


def _relative_time(t: _Target):
    """``(step, i0)``: the step graph reading its time as ``t - t_start``, and the index of t_start in the
    history (None, and the graph as it is, without one).

    The shift registers' graph uses its time only as the steps since the history's start,
    ``(t - hist[i0]) / h`` (which breaking-point stencil to use). Given ``t - t_start`` (computed in C in
    NAME_time, double in every build) and 0 for ``hist[i0]``, it computes the same count without
    subtracting two large times in the floating type of the values (float in a single-precision build)."""
    sl = getattr(t.stepper, "hist_slices", {}) or {}
    if "t_start" not in sl:
        return t.fn, None
    i0 = sl["t_start"].start
    x, hist, u, p, trel = t.fn.sx_in()
    outs = t.fn.call([x, hist, u, p, trel])
    if not ca.is_equal(outs[1][i0], hist[i0]):   # not a pass-through: keep the graph as it is
        return t.fn, None
    new = [ca.substitute(o, hist[i0], ca.SX(0)) for o in outs]
    new[1][i0] = hist[i0]
    return ca.Function(t.fn.name(), [x, hist, u, p, trel], new, t.fn.name_in(), t.fn.name_out()), i0


def _graph_kernel(t: _Target) -> _Kernel:
    """The stepper's whole step graph (exact delays, multirate, step-lagging), called directly."""
    N, U = t.name, t.name.upper()
    fn, i0 = _relative_time(t)
    ring = _ring_structure(fn)
    step_fn = ring.fn if ring is not None else fn
    extra = [f for f in (t.zsolve, t.hist0) if f is not None]
    code, names = _casadi_code([step_fn] + extra, f"{N}_cs_")
    f_step = names[0]
    roles = {}
    rest = names[1:]
    if t.zsolve is not None:
        roles["zsolve"] = rest.pop(0)
    if t.hist0 is not None:
        roles["hist0"] = rest.pop(0)
    decl, iw, w, wbytes = _work_decl([step_fn], U)
    nnew = sum(1 for bl in ring.blocks if bl[2]) if ring else 0
    ntap = len(ring.taps) if ring else 0
    L: List[str] = []
    a = L.append
    a(f"static int {N}_advance({N}_instance *inst, const double *u, const double *p, double *x_next) {{\n"
      f"  double status = 0.0, t = (double)({'inst->t - inst->t_start' if i0 is not None else 'inst->t'});\n"
      f"  const casadi_real *arg[{max(5, int(step_fn.sz_arg()))}];\n  casadi_real *res[{max(5, int(step_fn.sz_res()))}];\n"
      f"{decl}")
    if ring:
        a(f"  double taps[{U}_DIM({U}_NTAP)], fresh[{U}_DIM({U}_NNEW)];\n  int i, k;\n"
          f"  for (i = 0; i < {U}_NTAP; ++i) {{\n"
          f"    int b = {N}_tap_blk[i], j = {N}_tap_pos[i] + inst->head[b];\n"
          f"    if (j >= {N}_blk_len[b]) j -= {N}_blk_len[b];\n"
          f"    taps[i] = inst->hist[{N}_blk_off[b] + j];\n  }}\n"
          f"  arg[1] = taps; res[1] = fresh;\n")
    elif t.nhist:
        a("  arg[1] = inst->hist; res[1] = inst->hist_next;\n")
    else:
        a("  arg[1] = 0; res[1] = 0;\n")
    a(f"  arg[0] = inst->x; arg[2] = u; arg[3] = p; arg[4] = &t;\n"
      f"  res[0] = x_next; res[2] = inst->z; res[3] = &status; res[4] = inst->y;\n"
      f"  {f_step}(arg, res, {iw}, {w}, 0);\n")
    if ring:
        a(f"  for (i = 0, k = 0; i < {U}_NBLK; ++i) {{\n"
          f"    if (!{N}_blk_new[i]) continue;\n"
          f"    inst->head[i] = inst->head[i] == 0 ? {N}_blk_len[i] - 1 : inst->head[i] - 1;\n"
          f"    inst->hist[{N}_blk_off[i] + inst->head[i]] = fresh[k++];\n  }}\n")
    elif t.nhist:
        a("  memcpy(inst->hist, inst->hist_next, sizeof inst->hist);\n")
    a(f"  memcpy(inst->x, x_next, sizeof(double) * {U}_DIM({U}_NX));\n" + _c_clock(N) +
      f"  if (status != status || status >= 2.0) return {U}_NONFINITE;\n"
      f"  return status != 0.0 ? {U}_NEWTON : {U}_OK;\n}}\n\n")
    frame = (8 * (max(ntap, 1) + max(nnew, 1) + 2) + 8 * 10 + wbytes + 256
             + 8 * _body_scalars(code, f_step) + 256)
    storage = ("ring buffers (a head index per register; one step reads only the samples it uses and "
               "writes one)" if ring else "a double-buffered shift register")
    fields, init, reset = "", "", ""
    if i0 is not None:   # the history's start time, kept in NAME_time (the graph reads t - t_start)
        fields = f"  {N}_time t_start;  /* the history's start time, s (its t_start entry, kept in {N}_time) */\n"
        init = "  inst->t_start = t0;\n"
        # a history whose t_start is NAME_init's t0 in the values' type keeps the exact t0
        reset = f"  if ((double)inst->t_start != hist[{i0}]) inst->t_start = ({N}_time)hist[{i0}];\n"
    return _Kernel(code=code, advance="".join(L), bodies=roles, ring=ring, hist_next=bool(t.nhist and not ring),
                   frame=frame, storage=storage, kind="CasADi's code of the whole step graph", fields=fields,
                   fields_bytes=8 if fields else 0, init=init, history_set=reset)

