"""The three generated files, NAME.h, NAME.c and example_main.c, around the kernel of the step.

:func:`_emit` chooses the step emitter (dense history, multistep, Runge–Kutta
loops or the whole step graph), then writes the header (the API, the sizes,
the return codes, an account of the step and the delays), the source (the
kernel, the model data, the instance API) and an example program.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Tuple

from ...errors import ModelError
from .casadi_code import _array, _body_scalars, _cnum, _cstr, _keep, _single, _tnum, _unkeep, _work_decl
from .common import _Kernel
from .dense import _dense_kernel
from .multistep import _multistep_header, _multistep_kernel
from .rk import _graph_kernel, _loop_eligible, _loop_kernel
from .target import MARKER, STATUS_CODES, _is_multistep, _Target

__all__ = []

_CC_LINE_FLAGS = "-std=c99 -O2 -fno-math-errno"
_HEAP_INSTANCE_BYTES = 4096  # NAME_step / NAME_simulate allocate a larger instance instead of stacking it


@dataclass
class _Layout:
    """The numbers of the generated files that depend on the kernel: the ring's blocks, registers that
    shift and samples read per step, whether NAME_step / NAME_simulate allocate their instance, and the
    bound of the stack one call uses."""

    nblk: int
    nnew: int
    ntap: int
    heap_inst: bool
    stack_bytes: int


def _choose_kernel(t: _Target) -> _Kernel:
    """The step's C from the emitter that fits: the dense history, a multistep method, Runge–Kutta loops,
    or CasADi's code of the whole step graph."""
    if t.dense is not None:
        return _dense_kernel(t)
    if _is_multistep(t.stepper):
        return _multistep_kernel(t)
    return _loop_kernel(t) if _loop_eligible(t) else _graph_kernel(t)


def _init_functions(t: _Target, kern: _Kernel) -> list:
    """The Functions NAME_init calls through NAME_call: the algebraic start, the history's start and the
    kernel's own."""
    return [f for f in (t.zsolve, t.hist0) if f is not None] + [f for _, f in kern.init_funs]


def _layout(t: _Target, kern: _Kernel) -> _Layout:
    """The ring's sizes, where the one-shot functions keep their instance, and the stack bound: the
    deepest call chain (NAME_step -> NAME_init / NAME_instance_step -> NAME_advance -> a body), each frame
    bounded by its arrays and scalars plus a fixed allowance for spills and saved registers."""
    ring = kern.ring
    nblk = len(ring.blocks) if ring else 0
    inst_bytes = (8 * (max(t.nx, 1) + max(t.nz, 1) + max(t.ny, 1) + max(t.nhist, 1) * (2 if kern.hist_next else 1)
                       + 3) + 4 * max(nblk, 1) + 16 + kern.fields_bytes)
    heap_inst = inst_bytes > _HEAP_INSTANCE_BYTES
    f_z, f_h0 = kern.bodies.get("zsolve"), kern.bodies.get("hist0")
    init_frame = (8 * (max(t.nz, 1) + 12) + 256
                  + max([8 * _body_scalars(kern.code, b) + 256 + 8 * int(f.sz_w()) + 4 * int(f.sz_iw())
                         for b, f in [(f_z, t.zsolve), (f_h0, t.hist0), *kern.init_funs] if b and f is not None] + [0]))
    api_frame = 8 * (max(t.nx, 1) + max(t.nu * t.nucol, 1)) + 256 + (0 if heap_inst else inst_bytes)
    return _Layout(nblk=nblk, nnew=sum(1 for b in ring.blocks if b[2]) if ring else 0,
                   ntap=len(ring.taps) if ring else 0, heap_inst=heap_inst,
                   stack_bytes=api_frame + max(kern.frame + 8 * max(t.nx, 1) + 256, init_frame))


def _header_summary(t: _Target, kern: _Kernel) -> str:
    """The opening of the header's comment: the model's sizes, the step, the step code, how to compile,
    the return codes."""
    N, U = t.name, t.name.upper()
    codes = "".join(f" *   {k} {U}_{v.split(':')[0]}:{v.split(':', 1)[1].replace('NAME_', N + '_')}\n"
                    for k, v in STATUS_CODES.items())
    return (f"/* {N}.h -- {MARKER}; do not edit (regenerate instead).\n"
            f" *\n"
            f" * Model {N}: fixed-step {t.method}, h = {t.h!r} s; {t.nx} states, {t.nz} algebraic variables,\n"
            f" * {t.nu} inputs, {t.np_} parameters, {t.ny} outputs. Self-contained C99: only the C library and <math.h>.\n"
            + (_single_text(N) if t.real == "float" else "")
            + (_multistep_header(t) if _is_multistep(t.stepper) else
               f" * Each step: the {t.method} stages (algebraic variables by a fixed number of Newton iterations at\n"
               f" * every stage), then the physical limits, then the algebraic variables and outputs at the new state.\n") +
            f" *\n"
            f" * Step code: {kern.kind}.\n"
            f" * Compile:  cc {_CC_LINE_FLAGS} -o {N}_example example_main.c {N}.c -lm\n"
            f" * (-fno-math-errno lets sqrt and pow be inlined; do not use -ffast-math: the NaN checks need IEEE.)\n"
            f" *\n"
            f" * Return codes of the int functions (a failing step still writes its result):\n{codes}"
            f" *\n")


def _header_delays(t: _Target, kern: _Kernel) -> str:
    """The header's paragraphs on the delays (the kernel's own account, or the shift registers' and the
    constant past of NAME_step / NAME_simulate) or on the algebraic start, then the frozen parameters or
    the constant delay times."""
    N, U = t.name, t.name.upper()
    c = []
    if t.delays and kern.delay_text:
        c.append(kern.delay_text)
    elif t.delays:
        c.append(f" * Exact delays: {t.nhist} history doubles (start time, algebraic variables, then one register per\n"
                 f" * delay of its expression at t, t-h, ..., most recent first) stored as {kern.storage}.\n"
                 f" * Register lengths from tau/h plus the interpolation stencil. A delay off the step grid is read by\n"
                 f" * interpolating across the solution's kinks at the breaking points, which costs order (RK4: second\n"
                 f" * order, measured in the tests); codegen(..., delay_history='dense') keeps the method's order.\n")
        c += [f" *   {dn}: tau = {tau!r} s = {tau / t.h:.6g} h -> {L} samples\n" for dn, tau, L in t.delays]
        c.append(f" * {N}_step and {N}_simulate keep nothing between calls, so they assume a CONSTANT PAST:\n"
                 f" * {N}_simulate starts from a past held at x0 (algebraic variables solved there) with the held\n"
                 f" * input; {N}_step takes one step from x as if x and u had been constant for longer than every\n"
                 f" * delay, so chained {N}_step calls do NOT delay anything. For true delays use the instance API\n"
                 f" * ({N}_init / {N}_instance_step / {N}_instance_run), which keeps the ring buffers.\n *\n")
    elif t.nz:
        c.append(f" * {N}_init, {N}_step and {N}_simulate start the algebraic variables by Newton from {N}_z0 at the\n"
                 f" * start state (code {U}_NEWTON if that fails); the instance keeps them between steps.\n *\n")
    if _has_rest(t):
        c.append(f" * Approximated delays: {N}_init and {N}_simulate set their states at rest for a constant past at\n"
                 f" * x0, u0, p (the entries of x0 for them are not read); {N}_init_as_given and {N}_step take x0 as\n"
                 f" * given.\n *\n")
    if t.frozen:
        c.append(" * Frozen parameters (they set delay times; the ring buffers and interpolation weights are fixed at\n"
                 " * generation, so they are NOT in the parameter vector p; regenerate to change them):\n")
        c += [f" *   {pn} = {pv!r}\n" for pn, pv in t.frozen]
        c.append(" *\n")
    elif t.delays and not (t.dense is not None and t.dense.tau_max):
        c.append(" * Delay times are constants of the model (no parameter sets them).\n *\n")
    return "".join(c)


def _header_notes(t: _Target, lay: _Layout) -> str:
    """The close of the header's comment: the physical limits, the target's notes, the input columns, and
    the memory (no global state, the stack bound, where NAME_step / NAME_simulate keep their instance)."""
    N, U = t.name, t.name.upper()
    c = []
    if t.limits:
        c.append(" * Physical limits (state clamped to [lo, hi] after each step; a NaN is reported, never clamped):\n")
        c += [f" *   {t.x_names[i]}: [{lo:g}, {hi:g}]\n" for i, lo, hi in t.limits]
        c.append(" *\n")
    c += [f" * Note: {note}\n" for note in t.notes]
    if t.nucol > 1:
        c.append(f" * Inputs: {t.nucol} columns per step (the inputs at the stage times, column-major NU x NUCOL).\n")
    c.append(f" * No global mutable state: a {N}_instance holds all memory kept between steps, so instances run\n"
             f" * independently (threads included); no call uses more than {U}_STACK_BYTES bytes of stack\n"
             f" * (an upper bound checked against gcc -fstack-usage). {N}_step / {N}_simulate "
             + (f"allocate their {N}_instance\n * with malloc ({U}_WORK_SIZE bytes; code {U}_NOMEM if that fails).\n"
                if lay.heap_inst else
                f"keep their {N}_instance\n * ({U}_WORK_SIZE bytes) on the stack (counted in {U}_STACK_BYTES).\n") +
             " */\n")
    return "".join(c)


def _header_data(t: _Target) -> str:
    """The header's guard and sizes (NAME_NX ... NAME_METHOD, the return codes, NAME_DIM) and the
    declarations of the model data: names, defaults, delays (and their bounds with run-time delays)."""
    N, U = t.name, t.name.upper()
    return (f"#ifndef {U}_H_INCLUDED\n#define {U}_H_INCLUDED\n\n#include <stddef.h>\n\n"
            f"#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n"
            f"#define {U}_NX {t.nx}  /* states: declaration order, then approximant states */\n"
            f"#define {U}_NZ {t.nz}  /* algebraic variables */\n"
            f"#define {U}_NU {t.nu}  /* inputs */\n"
            f"#define {U}_NUCOL {t.nucol}  /* input columns per step (1: held over the step) */\n"
            f"#define {U}_NP {t.np_}  /* parameters */\n"
            f"#define {U}_NY {t.ny}  /* outputs */\n"
            f"#define {U}_NHIST {t.nhist}  /* history doubles (exact delays; algebraic start values) */\n"
            f"#define {U}_NDELAY {len(t.delays)}  /* exact delays */\n"
            f"#define {U}_H {_tnum(t.h)}  /* step, s (a time: double in every build) */\n"
            f"#define {U}_METHOD {_cstr(t.method)}\n"
            + "".join(f"#define {U}_{v.split(':')[0]} {k}\n" for k, v in STATUS_CODES.items()) +
            f"/* times, s: a C double in every build (see the header's opening comment) */\n"
            f"typedef {_keep('double')} {N}_time;\n"
            f"/* dimension of a possibly empty array (ISO C has no zero-length arrays) */\n"
            f"#define {U}_DIM(n) ((n) > 0 ? (n) : 1)\n\n"
            f"/* names in vector order, each list ended by NULL */\n"
            f"extern const char *const {N}_state_names[];\n"
            f"extern const char *const {N}_algebraic_names[];\n"
            f"extern const char *const {N}_input_names[];\n"
            f"extern const char *const {N}_parameter_names[];\n"
            f"extern const char *const {N}_output_names[];\n"
            f"extern const char *const {N}_delay_names[];\n"
            f"/* defaults: start states, algebraic start guesses, input values, parameter values */\n"
            f"extern const double {N}_x0[];  /* {U}_NX */\n"
            f"extern const double {N}_z0[];  /* {U}_NZ */\n"
            f"extern const double {N}_u0[];  /* {U}_NU */\n"
            f"extern const double {N}_p0[];  /* {U}_NP */\n"
            f"extern const {N}_time {N}_delay_tau[];  /* {U}_NDELAY delays, s */\n"
            f"extern const int {N}_delay_length[];  /* {U}_NDELAY "
            f"{'history points each delay reads back' if t.dense else 'register lengths, samples'} */\n"
            + (f"#define {U}_TAU_RUNTIME 1  /* some delays are set by the parameters at {N}_init */\n"
               f"extern const {N}_time {N}_tau_max[];  /* {U}_NDELAY bounds of the delays, s (the ring is sized for them) */\n"
               if t.dense is not None and t.dense.tau_max else "") + "\n")


def _header_instance(t: _Target, kern: _Kernel, lay: _Layout) -> str:
    """The header's typedef of NAME_instance (the state, the history, the kernel's fields, the ring heads,
    the time), NAME_WORK_SIZE and NAME_STACK_BYTES."""
    N, U = t.name, t.name.upper()
    return (f"/* One simulation's memory. Read the fields; change them only through the functions. */\n"
            f"typedef struct {N}_instance {{\n"
            f"  double x[{U}_DIM({U}_NX)];  /* state at t */\n"
            f"  double z[{U}_DIM({U}_NZ)];  /* algebraic variables at t */\n"
            f"  double y[{U}_DIM({U}_NY)];  /* outputs at t (after the first step) */\n"
            f"  double hist[{U}_DIM({U}_NHIST)];  /* history, {'ring buffers' if kern.ring else 'shift register'} */\n"
            + (f"  double hist_next[{U}_DIM({U}_NHIST)];\n" if kern.hist_next else "")
            + kern.fields +
            f"  int head[{U}_DIM({lay.nblk})];  /* ring heads (the most recent sample) */\n"
            f"  {N}_time t;  /* time of x, s */\n"
            f"  {N}_time t0;  /* start time, s */\n"
            f"  long long steps;  /* steps since {N}_init (64-bit) */\n"
            f"}} {N}_instance;\n\n"
            f"#define {U}_WORK_SIZE (sizeof({N}_instance))  /* bytes per simulation */\n"
            f"#define {U}_STACK_BYTES {lay.stack_bytes}  /* upper bound of the stack one call uses, bytes */\n\n")


def _header_api(N: str, U: str, at_rest: bool = False) -> str:
    """The header's prototypes of the API, each with its comment (NAME_work_size ... NAME_strerror), and
    the close of the guard."""
    given = (f"/* {N}_init with x0 as given: the approximant states too (chained runs, a saved state). */\n"
             f"int {N}_init_as_given({N}_instance *inst, const double *x0, const double *u0, const double *p, "
             f"{N}_time t0);\n\n") if at_rest else ""
    return (f"/* Bytes of a {N}_instance (= {U}_WORK_SIZE), for callers that allocate it themselves. */\n"
            f"size_t {N}_work_size(void);\n\n"
            f"/* Start at x0 (NULL: {N}_x0) at time t0; the algebraic variables by Newton from {N}_z0; a constant\n"
            f" * past: every delay register holds the delayed expression at x0, u0 (NULL: {N}_u0), p (NULL: {N}_p0). */\n"
            f"int {N}_init({N}_instance *inst, const double *x0, const double *u0, const double *p, {N}_time t0);\n\n"
            + given +
            f"/* Replace the history by hist ({U}_NHIST doubles in the layout of lpre_sym's Stepper.hist). */\n"
            f"int {N}_set_history({N}_instance *inst, const double *hist);\n"
            f"/* Write the current history in that layout. */\n"
            f"int {N}_get_history(const {N}_instance *inst, double *hist);\n\n"
            f"/* One step with input u ({U}_NU*{U}_NUCOL values) and parameters p (NULL: defaults); the new state\n"
            f" * goes to x_next (may be NULL) and into the instance. */\n"
            f"int {N}_instance_step({N}_instance *inst, const double *u, const double *p, double *x_next);\n\n"
            f"/* n_steps steps; input row k at u + k*u_stride (u_stride 0: u held). Row k of x_out ({U}_NX),\n"
            f" * z_out ({U}_NZ), y_out ({U}_NY) -- each may be NULL -- after step k+1. With status_out NULL the run\n"
            f" * stops at the first failing step and returns its code; otherwise status_out[k] gets each step's\n"
            f" * code, the run continues through {U}_NEWTON steps, stops at {U}_NONFINITE and returns the\n"
            f" * largest code. *n_done (may be NULL): steps done. */\n"
            f"int {N}_instance_run({N}_instance *inst, const double *u, int u_stride, const double *p, int n_steps,\n"
            f"                    double *x_out, double *z_out, double *y_out, int *status_out, int *n_done);\n\n"
            f"/* Like {N}_instance_run with a 64-bit step count, storing only the steps listed in keep (n_keep\n"
            f" * increasing 0-based step indices; keep NULL: every step): row j of x_out, z_out, y_out (each may\n"
            f" * be NULL) is the point after step keep[j] + 1, status_out[j] (may be NULL) the largest code of the\n"
            f" * steps since the previous stored one. Runs through {U}_NEWTON steps, stops at the first {U}_NONFINITE\n"
            f" * (its values stay in the instance) and returns the largest code; *n_done (may be NULL): steps done. */\n"
            f"int {N}_instance_run_sampled({N}_instance *inst, const double *u, long long u_stride, const double *p,\n"
            f"                            long long n_steps, const long long *keep, long long n_keep, double *x_out,\n"
            f"                            double *z_out, double *y_out, int *status_out, long long *n_done);\n\n"
            f"/* One step from x with u ({U}_NU values, held) and p (NULL: defaults) to x_next; constant past. */\n"
            f"int {N}_step(const double *x, const double *u, const double *p, double *x_next);\n\n"
            f"/* n_steps steps from x0 with u held (NULL: defaults); x_out has n_steps*{U}_NX doubles, row k the\n"
            f" * state after k+1 steps. Constant past at x0. Stops at the first failing step. */\n"
            f"int {N}_simulate(const double *x0, const double *u, const double *p, int n_steps, double *x_out);\n\n"
            f"/* The meaning of a return code. */\n"
            f"const char *{N}_strerror(int code);\n\n"
            f"#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {U}_H_INCLUDED */\n")


def _source_data(t: _Target, kern: _Kernel, lay: _Layout) -> str:
    """The source's includes, the kernel's CasADi code, the model data (names, defaults, delays; the
    ring's block and tap tables), its sizes (NAME_NBLK ...), NAME_work_size and NAME_strerror."""
    N, U = t.name, t.name.upper()
    c = [f"/* {N}.c -- {MARKER}; do not edit (regenerate instead). API in {N}.h. */\n"
         f"#include <math.h>\n#include <stddef.h>\n{'#include <stdlib.h>' + chr(10) if lay.heap_inst else ''}"
         f"#include <string.h>\n#include \"{N}.h\"\n\n"
         f"/* ---- CasADi-generated code of the step (file-local; helpers prefixed {N}_cs_) ---- */\n",
         kern.code, "\n/* ---- model data ---- */\n"]
    for cname, names in (("state", t.x_names), ("algebraic", t.z_names), ("input", t.u_names),
                         ("parameter", t.p_names), ("output", t.y_names), ("delay", [d[0] for d in t.delays])):
        c.append(_array("const char *const", f"{N}_{cname}_names", [_cstr(n) for n in names] + ["NULL"], "NULL"))
    for cname, vals in (("x0", t.x0), ("z0", t.z0), ("u0", t.u0), ("p0", t.p0)):
        c.append(_array("const double", f"{N}_{cname}", [_cnum(v) for v in vals], "0.0"))
    c.append(_array(f"const {N}_time", f"{N}_delay_tau", [_tnum(d[1]) for d in t.delays], _tnum(0.0)))
    c.append(_array("const int", f"{N}_delay_length", [str(int(d[2])) for d in t.delays], "0"))
    ring = kern.ring
    if ring:
        c += [_array("static const int", f"{N}_blk_off", [str(b[0]) for b in ring.blocks], "0"),
              _array("static const int", f"{N}_blk_len", [str(b[1]) for b in ring.blocks], "1"),
              _array("static const int", f"{N}_blk_new", [str(int(b[2])) for b in ring.blocks], "0"),
              _array("static const int", f"{N}_tap_blk", [str(b) for b, _ in ring.taps], "0"),
              _array("static const int", f"{N}_tap_pos", [str(j) for _, j in ring.taps], "0")]
    c.append(f"#define {U}_NBLK {lay.nblk}\n#define {U}_NNEW {lay.nnew}\n#define {U}_NTAP {lay.ntap}\n"
             f"#define {U}_ZITER 50\n\n"
             f"size_t {N}_work_size(void) {{ return sizeof({N}_instance); }}\n\n"
             f"const char *{N}_strerror(int code) {{\n  switch (code) {{\n"
             + "".join(f"    case {k}: return {_cstr(v.replace('NAME_', N + '_'))};\n" for k, v in STATUS_CODES.items()) +
             "    default: return \"unknown return code\";\n  }\n}\n\n")
    return "".join(c)


def _source_call(t: _Target, kern: _Kernel) -> str:
    """The C of NAME_call, the one way NAME_init calls a CasADi body (at start-up, not in the step loop),
    with arg, res and work arrays for the largest of them; nothing if NAME_init calls none."""
    init_funs = _init_functions(t, kern)
    if not init_funs:
        return ""
    N, U = t.name, t.name.upper()
    idecl, iiw, iww, _ = _work_decl(init_funs, U)
    n_arg = max([5] + [int(f.sz_arg()) for f in init_funs])
    n_res = max([2] + [int(f.sz_res()) for f in init_funs])
    return (f"static void {N}_call(int (*f)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int),\n"
            f"                    const double **in, int n_in, double **out, int n_out) {{\n"
            f"  const casadi_real *arg[{n_arg}];\n  casadi_real *res[{n_res}];\n{idecl}  int i;\n"
            f"  for (i = 0; i < {n_arg}; ++i) arg[i] = i < n_in ? in[i] : 0;\n"
            f"  for (i = 0; i < {n_res}; ++i) res[i] = i < n_out ? out[i] : 0;\n"
            f"  f(arg, res, {iiw}, {iww}, 0);\n}}\n\n")


def _source_init(t: _Target, kern: _Kernel) -> str:
    """The C of NAME_init: the arguments checked, the instance cleared and started, the algebraic variables
    by Newton, the history's start, the kernel's init code, the finiteness checks."""
    N, U = t.name, t.name.upper()
    f_z, f_h0 = kern.bodies.get("zsolve"), kern.bodies.get("hist0")
    at_rest = _has_rest(t)
    c = [f"static int {N}_init_at({N}_instance *inst, const double *x0, const double *u0, const double *p, "
         f"{N}_time t0, int at_rest) {{\n" if at_rest else
         f"int {N}_init({N}_instance *inst, const double *x0, const double *u0, const double *p, {N}_time t0) {{\n",
         f"  int i, rc = {U}_OK;\n"]
    if f_z or f_h0 or kern.init_funs:
        c.append(f"  const double *in[5];\n  double *out[{3 if at_rest else 2}];\n")
    c.append(f"  if (!inst || !(t0 == t0)) return {U}_ARGS;\n"
             f"  memset(inst, 0, sizeof *inst);\n"
             f"  if (!x0) x0 = {N}_x0;\n  if (!u0) u0 = {N}_u0;\n  if (!p) p = {N}_p0;\n"
             f"  for (i = 0; i < {U}_NX; ++i) inst->x[i] = x0[i];\n"
             f"  for (i = 0; i < {U}_NZ; ++i) inst->z[i] = {N}_z0[i];\n"
             f"  for (i = 0; i < {U}_NY; ++i) inst->y[i] = NAN;\n"
             f"  inst->t = t0;\n  inst->t0 = t0;\n")
    if at_rest:   # approximant states at rest: x_rest comes with each iteration
        c.append(f"  {{\n    double znew[{U}_DIM({U}_NZ)] = {{0.0}}, xrest[{U}_DIM({U}_NX)], err = 1.0;\n    int it;\n"
                 f"    in[0] = inst->x; in[1] = inst->z; in[2] = u0; in[3] = p; out[0] = znew; out[1] = &err;\n"
                 f"    out[2] = xrest;\n"
                 f"    for (it = 0; it < {U}_ZITER; ++it) {{\n"
                 f"      {N}_call({f_z}, in, 4, out, 3);\n"
                 f"      memcpy(inst->z, znew, sizeof znew);\n"
                 f"      if (at_rest) memcpy(inst->x, xrest, sizeof xrest);\n"
                 f"      if (err <= 0.0) break;\n    }}\n"
                 f"    if (!(err <= 0.0)) rc = {U}_NEWTON;\n  }}\n")
    elif f_z:
        c.append(f"  {{\n    double znew[{U}_DIM({U}_NZ)], err = 1.0;\n    int it;\n"
                 f"    in[0] = inst->x; in[1] = inst->z; in[2] = u0; in[3] = p; out[0] = znew; out[1] = &err;\n"
                 f"    for (it = 0; it < {U}_ZITER; ++it) {{\n"
                 f"      {N}_call({f_z}, in, 4, out, 2);\n"
                 f"      memcpy(inst->z, znew, sizeof znew);\n"
                 f"      if (err <= 0.0) break;\n    }}\n"
                 f"    if (!(err <= 0.0)) rc = {U}_NEWTON;\n  }}\n")
    if f_h0:   # (the history's t_start entry is a value of its layout: float in a single build)
        c.append(f"  {{\n    double t0v = (double)t0;\n"
                 f"    in[0] = inst->x; in[1] = inst->z; in[2] = u0; in[3] = p; in[4] = &t0v; out[0] = inst->hist;\n"
                 f"    {N}_call({f_h0}, in, 5, out, 1);\n  }}\n")
    c.append(kern.init)
    c.append(f"  for (i = 0; i < {U}_NX; ++i) if (!isfinite(inst->x[i])) return {U}_NONFINITE;\n"
             f"  for (i = 0; i < {U}_NZ; ++i) if (!isfinite(inst->z[i])) return {U}_NONFINITE;\n"
             f"  for (i = 0; i < {U}_NHIST; ++i) if (!isfinite(inst->hist[i])) return {U}_NONFINITE;\n"
             f"  return rc;\n}}\n\n")
    if at_rest:
        args = f"{N}_instance *inst, const double *x0, const double *u0, const double *p, {N}_time t0"
        c.append(f"int {N}_init({args}) {{\n  return {N}_init_at(inst, x0, u0, p, t0, 1);\n}}\n\n"
                 f"int {N}_init_as_given({args}) {{\n  return {N}_init_at(inst, x0, u0, p, t0, 0);\n}}\n\n")
    return "".join(c)


def _has_rest(t: _Target) -> bool:
    """Whether the model has approximant states, which NAME_init starts at rest (and NAME_init_as_given not)."""
    return t.zsolve is not None and t.zsolve.n_out() == 3


def _source_history(t: _Target, kern: _Kernel) -> str:
    """The C of NAME_set_history and NAME_get_history: the history in the Stepper's layout (the ring
    buffers unrolled from their heads; the kernel's own C after a replacement)."""
    N, U = t.name, t.name.upper()
    ring = kern.ring
    if ring:
        get = (f"  for (i = 0; i < {U}_NBLK; ++i) {{\n    int j;\n"
               f"    for (j = 0; j < {N}_blk_len[i]; ++j) {{\n"
               f"      int k = j + inst->head[i];\n      if (k >= {N}_blk_len[i]) k -= {N}_blk_len[i];\n"
               f"      hist[{N}_blk_off[i] + j] = inst->hist[{N}_blk_off[i] + k];\n    }}\n  }}\n")
    else:
        get = f"  for (i = 0; i < {U}_NHIST; ++i) hist[i] = inst->hist[i];\n"
    return (f"int {N}_set_history({N}_instance *inst, const double *hist) {{\n  int i;\n"
            f"  if (!inst || (!hist && {U}_NHIST > 0)) return {U}_ARGS;\n"
            f"  for (i = 0; i < {U}_NHIST; ++i) inst->hist[i] = hist[i];\n"
            f"  for (i = 0; i < {U}_DIM({U}_NBLK); ++i) inst->head[i] = 0;\n{kern.history_set}  return {U}_OK;\n}}\n\n"
            f"int {N}_get_history(const {N}_instance *inst, double *hist) {{\n  int i;\n"
            f"  if (!inst || (!hist && {U}_NHIST > 0)) return {U}_ARGS;\n"
            + get + f"  return {U}_OK;\n}}\n\n")


def _source_instance_runs(N: str, U: str) -> str:
    """The C of NAME_instance_step, NAME_instance_run and NAME_instance_run_sampled, each around
    NAME_advance."""
    return (f"int {N}_instance_step({N}_instance *inst, const double *u, const double *p, double *x_next) {{\n"
            f"  double xn[{U}_DIM({U}_NX)];\n  int rc;\n"
            f"  if (!inst || (!u && {U}_NUCOL > 1 && {U}_NU > 0)) return {U}_ARGS;\n"
            f"  rc = {N}_advance(inst, u ? u : {N}_u0, p ? p : {N}_p0, xn);\n"
            f"  if (x_next) memcpy(x_next, xn, sizeof(double) * {U}_NX);\n  return rc;\n}}\n\n"
            f"int {N}_instance_run({N}_instance *inst, const double *u, int u_stride, const double *p, int n_steps,\n"
            f"                    double *x_out, double *z_out, double *y_out, int *status_out, int *n_done) {{\n"
            f"  double xn[{U}_DIM({U}_NX)];\n  int k, rc, worst = {U}_OK;\n"
            f"  if (n_done) *n_done = 0;\n"
            f"  if (!inst || n_steps < 0 || u_stride < 0 || (!u && (u_stride > 0 || ({U}_NUCOL > 1 && {U}_NU > 0))))\n"
            f"    return {U}_ARGS;\n"
            f"  if (!u) u = {N}_u0;\n  if (!p) p = {N}_p0;\n"
            f"  for (k = 0; k < n_steps; ++k) {{\n"
            f"    double *xk = x_out ? x_out + (size_t)k * {U}_NX : xn;\n"
            f"    rc = {N}_advance(inst, u + (size_t)k * (size_t)u_stride, p, xk);\n"
            f"    if (z_out) memcpy(z_out + (size_t)k * {U}_NZ, inst->z, sizeof(double) * {U}_NZ);\n"
            f"    if (y_out) memcpy(y_out + (size_t)k * {U}_NY, inst->y, sizeof(double) * {U}_NY);\n"
            f"    if (status_out) status_out[k] = rc;\n"
            f"    if (n_done) *n_done = k + 1;\n"
            f"    if (rc > worst) worst = rc;\n"
            f"    if (rc == {U}_NONFINITE || (rc != {U}_OK && !status_out)) break;\n  }}\n  return worst;\n}}\n\n"
            f"int {N}_instance_run_sampled({N}_instance *inst, const double *u, long long u_stride, const double *p,\n"
            f"                            long long n_steps, const long long *keep, long long n_keep, double *x_out,\n"
            f"                            double *z_out, double *y_out, int *status_out, long long *n_done) {{\n"
            f"  double xn[{U}_DIM({U}_NX)];\n  long long k, j = 0;\n  int rc, worst = {U}_OK, seg = {U}_OK;\n"
            f"  if (n_done) *n_done = 0;\n"
            f"  if (!inst || n_steps < 0 || u_stride < 0 || n_keep < 0 || (keep && n_keep > n_steps)\n"
            f"      || (!u && (u_stride > 0 || ({U}_NUCOL > 1 && {U}_NU > 0))))\n"
            f"    return {U}_ARGS;\n"
            f"  if (!u) u = {N}_u0;\n  if (!p) p = {N}_p0;\n"
            f"  for (k = 0; k < n_steps; ++k) {{\n"
            f"    int store = keep ? (j < n_keep && keep[j] == k) : 1;\n"
            f"    long long row = keep ? j : k;\n"
            f"    double *xk = (store && x_out) ? x_out + (size_t)row * {U}_NX : xn;\n"
            f"    rc = {N}_advance(inst, u + (size_t)k * (size_t)u_stride, p, xk);\n"
            f"    if (rc > seg) seg = rc;\n"
            f"    if (store) {{\n"
            f"      if (z_out) memcpy(z_out + (size_t)row * {U}_NZ, inst->z, sizeof(double) * {U}_NZ);\n"
            f"      if (y_out) memcpy(y_out + (size_t)row * {U}_NY, inst->y, sizeof(double) * {U}_NY);\n"
            f"      if (status_out) status_out[row] = seg;\n"
            f"      seg = {U}_OK;\n      ++j;\n    }}\n"
            f"    if (n_done) *n_done = k + 1;\n"
            f"    if (rc > worst) worst = rc;\n"
            f"    if (rc == {U}_NONFINITE) break;\n  }}\n  return worst;\n}}\n\n")


def _source_one_shot(N: str, U: str, heap_inst: bool, at_rest: bool = False) -> str:
    """The C of NAME_step and NAME_simulate: an instance of their own (malloc'ed with ``heap_inst``, else
    on the stack) started by NAME_init with the inputs held over the step's columns."""
    held = (f"  double uu[{U}_DIM({U}_NU * {U}_NUCOL)];\n  int i;\n"
            f"  if (!u) u = {N}_u0;\n"
            f"  for (i = 0; i < {U}_NU * {U}_NUCOL; ++i) uu[i] = u[i % {U}_DIM({U}_NU)];\n")
    if heap_inst:
        alloc = (f"  {N}_instance *inst = ({N}_instance *)malloc(sizeof *inst);\n  int rc;\n{held}"
                 f"  if (!inst) return {U}_NOMEM;\n")
        done = "  free(inst);\n  return rc;\n}\n"
    else:
        alloc = f"  {N}_instance inst_;\n  {N}_instance *inst = &inst_;\n  int rc;\n{held}"
        done = "  return rc;\n}\n"
    return (f"int {N}_step(const double *x, const double *u, const double *p, double *x_next) {{\n{alloc}"
            f"  if (!x || !x_next) rc = {U}_ARGS;\n"
            f"  else if ((rc = {N}_init{'_as_given' if at_rest else ''}(inst, x, u, p, {_tnum(0.0)})) == {U}_OK)"
            + (" " if not at_rest else "\n    ") + f"rc = {N}_instance_step(inst, uu, p, x_next);\n"
            + done + "\n"
            f"int {N}_simulate(const double *x0, const double *u, const double *p, int n_steps, double *x_out) {{\n{alloc}"
            f"  if (!x_out || n_steps < 0) rc = {U}_ARGS;\n"
            f"  else if ((rc = {N}_init(inst, x0, u, p, {_tnum(0.0)})) == {U}_OK)\n"
            f"    rc = {N}_instance_run(inst, uu, 0, p, n_steps, x_out, NULL, NULL, NULL, NULL);\n" + done)


def _example(N: str, U: str) -> str:
    """The C of example_main.c: a program that runs the model from its defaults and prints the trajectory."""
    dbl = f"({_keep('double')})"   # printf's %g takes a double: converted explicitly in a single build
    return (f"/* example_main.c -- {MARKER}; do not edit (regenerate instead).\n"
            f" * Runs model {N} from its default start with the default inputs and parameters and prints the\n"
            f" * trajectory: time, then the states in order.\n"
            f" * Build: cc {_CC_LINE_FLAGS} -o {N}_example example_main.c {N}.c -lm\n"
            f" * Run:   ./{N}_example [n_steps [print_every]]   (defaults 1000 and 50)\n */\n"
            f"#include <stdio.h>\n#include <stdlib.h>\n#include \"{N}.h\"\n\n"
            f"int main(int argc, char **argv) {{\n"
            f"  static {N}_instance inst;  /* static: may be large with long delays */\n"
            f"  double x[{U}_DIM({U}_NX)], u[{U}_DIM({U}_NU * {U}_NUCOL)];\n"
            f"  long n = argc > 1 ? strtol(argv[1], NULL, 10) : 1000L;\n"
            f"  long every = argc > 2 ? strtol(argv[2], NULL, 10) : 50L;\n"
            f"  long k;\n  int i, rc;\n"
            f"  if (n < 0 || every < 1) {{\n"
            f"    fprintf(stderr, \"usage: %s [n_steps [print_every]]\\n\", argv[0]);\n    return 2;\n  }}\n"
            f"  for (i = 0; i < {U}_NU * {U}_NUCOL; ++i) u[i] = {N}_u0[i % {U}_DIM({U}_NU)];\n"
            f"  rc = {N}_init(&inst, {N}_x0, {N}_u0, {N}_p0, {_tnum(0.0)});\n"
            f"  if (rc) {{\n    fprintf(stderr, \"{N}_init: %s\\n\", {N}_strerror(rc));\n    return 1;\n  }}\n"
            f"  printf(\"t\");\n  for (i = 0; i < {U}_NX; ++i) printf(\" %s\", {N}_state_names[i]);\n"
            f"  printf(\"\\n%.17g\", inst.t);\n  for (i = 0; i < {U}_NX; ++i) printf(\" %.17g\", {dbl}inst.x[i]);\n"
            f"  printf(\"\\n\");\n"
            f"  for (k = 1; k <= n; ++k) {{\n"
            f"    rc = {N}_instance_step(&inst, u, {N}_p0, x);\n"
            f"    if (rc) {{\n      fprintf(stderr, \"step %ld: %s\\n\", k, {N}_strerror(rc));\n      return 1;\n    }}\n"
            f"    if (k % every == 0 || k == n) {{\n"
            f"      printf(\"%.17g\", inst.t);\n      for (i = 0; i < {U}_NX; ++i) printf(\" %.17g\", {dbl}x[i]);\n"
            f"      printf(\"\\n\");\n    }}\n  }}\n  return 0;\n}}\n")


def _emit(t: _Target) -> Tuple[str, str, str]:
    """The texts of NAME.c, NAME.h and example_main.c of a target (single precision if it asks)."""
    N, U = t.name, t.name.upper()
    if N == "example_main":
        raise ModelError("a model named 'example_main' would overwrite its own C file with the example "
                         "program example_main.c; pass name='...' to codegen")
    kern = _choose_kernel(t)
    lay = _layout(t, kern)
    header = (_header_summary(t, kern) + _header_delays(t, kern) + _header_notes(t, lay) + _header_data(t)
              + _header_instance(t, kern, lay) + _header_api(N, U, _has_rest(t)))
    source = (_source_data(t, kern, lay) + _source_call(t, kern) + kern.advance + _source_init(t, kern)
              + _source_history(t, kern) + _source_instance_runs(N, U) + _source_one_shot(N, U, lay.heap_inst, _has_rest(t)))
    ex = _example(N, U)
    if t.real == "float":
        source, header, ex = _single(source), _single(header), _single(ex)
    return _unkeep(source), _unkeep(header), _unkeep(ex)


def _single_text(N: str) -> str:
    """The header's paragraph of a single-precision build: what is float, what stays double and why."""
    return (" * SINGLE PRECISION: every value is a C float (IEEE binary32), float literals, <tgmath.h>; the\n"
            f" * times are {N}_time, a C double in every build: t0, inst->t and inst->t0, the step {N.upper()}_H,\n"
            " * the delays, the history's times and breaking points, the times counted from the steps. A float\n"
            " * has 24 bits: at t = 16384 s it resolves 2 ms, and a time kept in float would merge the history's\n"
            " * points and stall the clock for long runs or a late t0. Keeping them relative to t0 in float would\n"
            " * only move the fault to long runs, so they are double; the state arithmetic stays float.\n")


def _stamp(N: str, header: str, source: str) -> Tuple[str, str]:
    """Tie NAME.h and NAME.c of one run together: a mixed pair fails to compile with an #error."""
    U = N.upper()
    sid = hashlib.sha256((header + "\0" + source).encode()).hexdigest()[:8]
    guard = f"#define {U}_H_INCLUDED\n"
    inc = f'#include "{N}.h"\n'
    if guard not in header or inc not in source:
        return header, source
    header = header.replace(guard, guard + f"\n/* identifies this run of codegen: {N}.c checks it */\n"
                                           f"#define {U}_CODEGEN_ID 0x{sid}UL\n", 1)
    source = source.replace(inc, inc + f"#if !defined({U}_CODEGEN_ID) || {U}_CODEGEN_ID != 0x{sid}UL\n"
                                       f"#error \"{N}.h and {N}.c come from different runs of lpre_sym codegen: "
                                       f"regenerate both\"\n#endif\n", 1)
    return header, source

