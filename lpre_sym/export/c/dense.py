"""Exact delays in C by the method of steps: a dense ring of (t, e, de/dt) read by cubic Hermite interpolation.

The step of :func:`lpre_sym.integrate.dde_step.build_dde_step` (delayed values
at the stage times as inputs, so the graph does not grow with τ/h) around a
ring sized at generation from τ and h and read by the Hermite C of
:mod:`lpre_sym.integrate.dde_native`; each step writes one point and is split
at the breaking points it contains, so the method keeps its order. With
``tau_max`` the delays are read from the parameters at ``NAME_init`` and their
breaking points computed there (:func:`_tau_runtime_c`).
"""

from __future__ import annotations

from ...integrate.dde_native import _COUNT_C
from ...integrate.history import _SNAP
from .casadi_code import _array, _body_scalars, _casadi_code, _tnum, _work_decl
from .common import _Kernel
from .target import _Target

__all__ = []


def _break_work(D) -> int:
    """Doubles of work the C breaking-point table needs: the effective delays, one level's points, the
    next level's sums before they are merged."""
    if not D.tau_max:
        return 0
    ne = len(D.paths)
    return ne + max(D.level_cap) + ne * max([1] + list(D.level_cap[:-1]))


def _tau_runtime_c(t: _Target) -> str:
    """The C of run-time delays: which delays the parameters set, their bounds, and the breaking-point
    table of :func:`lpre_sym.integrate.history.breaking_points` over :func:`lpre_sym.integrate.history.effective_delays` (the same
    sums in the same order, sorted and merged by the same relative 1e-12 rule, so the same table)."""
    N, D = t.name, t.dense
    rt = dict(D.tau_max)
    nd = len(t.delays)
    ne = len(D.paths)
    c = [_array("static const int", f"{N}_tau_runtime", [str(int(k in rt)) for k in range(nd)], "0"),
         _array(f"const {N}_time", f"{N}_tau_max", [_tnum(rt.get(k, t.delays[k][1])) for k in range(nd)],
                _tnum(0.0)),
         _array("static const int", f"{N}_level_cap", [str(v) for v in D.level_cap], "0")]

    def chain(q):
        return f"tau[{q[0]}]" if len(q) == 1 else f"tau[{q[0]}] + ({chain(q[1:])})"
    effs = "".join(f"  eff[{i}] = {chain(q)};\n" for i, q in enumerate(D.paths))
    one, tol = _tnum(1.0), _tnum(1e-12)
    c.append(
        f"\n/* increasing order (insertion: the tables are short) */\n"
        f"static void {N}_bsort({N}_time *v, int n) {{\n  int i, j;\n"
        f"  for (i = 1; i < n; ++i) {{\n    {N}_time a = v[i];\n"
        f"    for (j = i; j > 0 && v[j - 1] > a; --j) v[j] = v[j - 1];\n    v[j] = a;\n  }}\n}}\n\n"
        f"/* drop each value within tol (relative to max(1, |v|)) of the one before it in the sorted list */\n"
        f"static int {N}_bmerge({N}_time *v, int n, {N}_time tol) {{\n  int i, m = 1;\n  {N}_time prev;\n"
        f"  if (n < 2) return n;\n  prev = v[0];\n"
        f"  for (i = 1; i < n; ++i) {{\n    {N}_time sc = fabs(v[i]) > {one} ? fabs(v[i]) : {one};\n"
        f"    if (v[i] - prev > tol * sc) v[m++] = v[i];\n    prev = v[i];\n  }}\n  return m;\n}}\n\n"
        f"/* the breaking points t - t0 = sum k_i tau_i of the effective delays, 1 <= sum k_i <= {D.levels}, "
        f"increasing;\n   the count, or -1 if a level has more points than the table was sized for */\n"
        f"static int {N}_break_table(const {N}_time *tau, {N}_time *out, {N}_time *work) {{\n"
        f"  {N}_time *eff = work, *pts = work + {ne}, *nxt = work + {ne + max(D.level_cap)};\n"
        f"  int ne, np = 1, nn, nf = 0, i, j, lv;\n"
        f"{effs}"
        f"  {N}_bsort(eff, {ne});\n  ne = {N}_bmerge(eff, {ne}, {_tnum(0.0)});\n"
        f"  pts[0] = {_tnum(0.0)};\n"
        f"  for (lv = 0; lv < {D.levels}; ++lv) {{\n    nn = 0;\n"
        f"    for (i = 0; i < np; ++i)\n      for (j = 0; j < ne; ++j) nxt[nn++] = pts[i] + eff[j];\n"
        f"    {N}_bsort(nxt, nn);\n    nn = {N}_bmerge(nxt, nn, {tol});\n"
        f"    if (nn > {N}_level_cap[lv]) return -1;\n"
        f"    for (i = 0; i < nn; ++i) {{ out[nf++] = nxt[i]; pts[i] = nxt[i]; }}\n    np = nn;\n  }}\n"
        f"  {N}_bsort(out, nf);\n  return {N}_bmerge(out, nf, {tol});\n}}\n\n")
    return "".join(c)


def _packed_in(t: _Target) -> int:
    """Doubles of the delay step's packed input: the delayed values at the stage times, the slopes at the
    end from before and after, the inputs at the stage times and their slopes, t and the step."""
    nd, nc = len(t.delays), len(t.dense.c)
    return nd * nc + 2 * nd + t.nu * nc + t.nu + 2


def _packed_out(t: _Target) -> int:
    """Doubles of the delay step's packed output: the new point (e, de/dt left, right), the status, y."""
    return 3 * len(t.delays) + 1 + t.ny


def _dense_tables(t: _Target) -> str:
    """The C of the dense history's constants: the ring's size, the breaking-point bound, the sizes of the
    step's packed input and output, the most parts of a step, the collocation points and the breaking
    points (or, with run-time delays, the tables of :func:`_tau_runtime_c`)."""
    N, U, D = t.name, t.name.upper(), t.dense
    rt = bool(D.tau_max)
    c = [f"#define {U}_RING {D.cap}  /* history points kept (each stored twice: the newest RING are contiguous) */\n"
         f"#define {U}_NBREAK {D.nbreak_max if rt else len(D.breaks)}\n#define {U}_NW {_packed_in(t)}\n"
         f"#define {U}_NO {_packed_out(t)}\n"
         f"#define {U}_MAX_PARTS {D.parts}  /* the most parts a step is split into ("
         f"{'any t0 and tau: the bound of the table' if rt else 't0 = 0'}) */\n",
         _array(f"static const {N}_time", f"{N}_col", [_tnum(v) for v in D.c], _tnum(0.0))]
    if not rt:
        c.append(_array(f"static const {N}_time", f"{N}_breaks", [_tnum(v) for v in D.breaks], _tnum(0.0)))
    else:
        c.append(_tau_runtime_c(t))
    return "".join(c)


def _dense_ring_c(N: str, U: str) -> str:
    """The C of the ring's access: the window of its newest points (NAME_window, NAME_view), the read of
    a delayed value and its slope by cubic Hermite interpolation (NAME_read) and the append of a point
    (NAME_push)."""
    return (
        f"\n/* the ring's newest n points, contiguous: logical point lo + i at T[i] */\n"
        f"typedef struct {{\n  const {N}_time *T;\n  const double *E, *Dl, *Dr;\n  long long n, lo;\n}} {N}_window;\n\n"
        f"static void {N}_view(const {N}_instance *inst, {N}_window *W) {{\n"
        f"  long long base;\n"
        f"  W->n = inst->count < {U}_RING ? inst->count : {U}_RING;\n  W->lo = inst->count - W->n;\n"
        f"  base = W->lo % {U}_RING;\n"
        f"  W->T = inst->ring_t + base;\n  W->E = inst->ring_e + base * {U}_NDELAY;\n"
        f"  W->Dl = inst->ring_dl + base * {U}_NDELAY;\n  W->Dr = inst->ring_dr + base * {U}_NDELAY;\n}}\n\n"
        f"/* e_k and its slope at tq from the ring (lpre_sym.integrate.history.DenseHistory): the constant past\n"
        f"   before t0, else the Hermite cubic of the points around tq (right: the piece after a stored point, else the one before).\n"
        f"   *hint: the point this read found last time (logical); the reads move forward with the steps */\n"
        f"static void {N}_read(const {N}_instance *inst, const {N}_window *W, int k, {N}_time tq, int right,\n"
        f"                     long long *hint, double *v, double *dv) {{\n"
        f"  const {N}_time *T = W->T;\n  long long n = W->n, i = *hint - W->lo;\n"
        f"  if (right ? tq < inst->t0 : tq <= inst->t0) {{ *v = inst->epast[k]; *dv = 0.0; return; }}\n"
        f"  if (n == 1) {{ *v = W->E[k]; *dv = W->Dr[k]; return; }}\n"
        f"  /* the last point at or before tq (right) or before it (left), -1 if none: numpy's searchsorted - 1 */\n"
        f"  if (i >= 0 && i < n && (right ? T[i] <= tq : T[i] < tq)) {{\n"
        f"    while (i + 1 < n && (right ? T[i + 1] <= tq : T[i + 1] < tq)) ++i;\n"
        f"  }} else i = lpre_count(T, n, tq, right) - 1;\n"
        f"  *hint = W->lo + i;\n"
        f"  if (i < 0) i = 0;\n  if (i > n - 2) i = n - 2;\n"
        f"  lpre_herm(T, W->E, W->Dl, W->Dr, {U}_NDELAY, i, k, tq, v, dv);\n}}\n\n"
        f"/* append the point (tn, e, de/dt left, right) at m % RING and m % RING + RING */\n"
        f"static void {N}_push({N}_instance *inst, {N}_time tn, const double *o) {{\n"
        f"  long long j = inst->count % {U}_RING;\n  int k, r;\n"
        f"  for (r = 0; r < 2; ++r, j += {U}_RING) {{\n"
        f"    inst->ring_t[j] = tn;\n"
        f"    for (k = 0; k < {U}_NDELAY; ++k) {{\n"
        f"      inst->ring_e[j * {U}_NDELAY + k] = o[k];\n"
        f"      inst->ring_dl[j * {U}_NDELAY + k] = o[{U}_NDELAY + k];\n"
        f"      inst->ring_dr[j * {U}_NDELAY + k] = o[2 * {U}_NDELAY + k];\n    }}\n  }}\n"
        f"  inst->count += 1;\n}}\n\n")


def _dense_part_c(t: _Target, f_step: str) -> str:
    """The C of NAME_part: one step of the delay equation over a part of the step, its delayed values read
    from the ring at the stage times (the delays from the instance with run-time delays), CasADi's step
    body called, the new point pushed."""
    N, U, D = t.name, t.name.upper(), t.dense
    nd, nc, nu = len(t.delays), len(D.c), t.nu
    tau_ref = "inst->tau[k]" if D.tau_max else f"{N}_delay_tau[k]"
    decl, iw, w, _ = _work_decl([t.fn], U)
    return (
        f"/* one step of the delay equation from (inst->x, inst->z) at t over hh to tn = t + hh (a grid point or a\n"
        f"   breaking point, recorded exactly); inputs held; returns the step's status (0, 1 Newton, 2 non-finite) */\n"
        f"static double {N}_part({N}_instance *inst, const double *u, const double *p, {N}_time t, {N}_time hh,\n"
        f"                      {N}_time tn, double *x_next) {{\n"
        f"  double wv[{U}_NW], o[{U}_NO], zn[{U}_DIM({U}_NZ)], v, dv;\n  {N}_time tq;\n  {N}_window W;\n"
        f"  const casadi_real *arg[{max(4, int(t.fn.sz_arg()))}];\n  casadi_real *res[{max(3, int(t.fn.sz_res()))}];\n"
        f"{decl}  int j, k;\n"
        f"  {N}_view(inst, &W);\n"
        f"  for (j = 0; j < {nc}; ++j) {{\n"
        f"    for (k = 0; k < {U}_NDELAY; ++k) {{\n"
        f"      tq = t + {N}_col[j] * hh - {tau_ref};\n"
        f"      {N}_read(inst, &W, k, tq, 1, &inst->hint[k * {nc + 1} + j], &v, &dv);\n"
        f"      wv[j * {U}_NDELAY + k] = v;\n"
        f"      if (j == {nc - 1}) wv[{nd * nc + nd} + k] = dv;\n    }}\n  }}\n"
        f"  for (k = 0; k < {U}_NDELAY; ++k) {{  /* the slope at the end, from before */\n"
        f"    {N}_read(inst, &W, k, t + hh - {tau_ref}, 0, &inst->hint[k * {nc + 1} + {nc}], &v, &dv);\n"
        f"    wv[{nd * nc} + k] = dv;\n  }}\n"
        f"  for (j = 0; j < {nc * nu}; ++j) wv[{nd * nc + 2 * nd} + j] = u[j % {U}_DIM({U}_NU)];\n"
        f"  for (j = 0; j < {U}_NU; ++j) wv[{nd * nc + 2 * nd + nu * nc} + j] = 0.0;  /* held: no slope */\n"
        f"  wv[{U}_NW - 2] = (double)t;  /* (the step does not read its time) */\n"
        f"  wv[{U}_NW - 1] = (double)hh;\n"
        f"  arg[0] = inst->x; arg[1] = inst->z; arg[2] = wv; arg[3] = p;\n"
        f"  res[0] = x_next; res[1] = zn; res[2] = o;\n"
        f"  {f_step}(arg, res, {iw}, {w}, 0);\n"
        f"  memcpy(inst->z, zn, sizeof(double) * {U}_NZ);\n"
        f"  memcpy(inst->y, o + 3 * {U}_NDELAY + 1, sizeof(double) * {U}_NY);\n"
        f"  {N}_push(inst, tn, o);\n"
        f"  return o[3 * {U}_NDELAY];\n}}\n\n")


def _dense_advance_c(t: _Target) -> str:
    """The C of NAME_advance: the step split at the breaking points inside it (those within a snap of its
    ends skipped), one NAME_part per part, the worst status returned."""
    N, U = t.name, t.name.upper()
    brk_ref, nbrk_ref = ("inst->brk", "inst->nbreak") if t.dense.tau_max else (f"{N}_breaks", f"{U}_NBREAK")
    return (
        f"static int {N}_advance({N}_instance *inst, const double *u, const double *p, double *x_next) {{\n"
        f"  {N}_time ta = inst->t, tb = inst->t0 + ({N}_time)(inst->steps + 1) * {U}_H, b;\n"
        f"  double status, worst = 0.0;\n"
        f"  for (;;) {{  /* the breaking points inside (ta, tb): a part of the step ends on each */\n"
        f"    if (inst->next_break >= {nbrk_ref}) break;\n"
        f"    b = inst->t0 + {brk_ref}[inst->next_break];\n"
        f"    if (b > tb) break;\n"
        f"    inst->next_break += 1;\n"
        f"    if (b - ta <= {_tnum(_SNAP)} * {U}_H || tb - b <= {_tnum(_SNAP)} * {U}_H) continue;\n"
        f"    status = {N}_part(inst, u, p, ta, b - ta, b, x_next);\n"
        f"    if (!(status < 2.0)) {{ worst = 2.0; break; }}\n"
        f"    if (status > worst) worst = status;\n"
        f"    memcpy(inst->x, x_next, sizeof(double) * {U}_DIM({U}_NX));\n"
        f"    ta = b;\n  }}\n"
        f"  if (worst < 2.0) {{\n"
        f"    status = {N}_part(inst, u, p, ta, tb - ta, tb, x_next);\n"
        f"    if (!(status < 2.0)) worst = 2.0;\n    else if (status > worst) worst = status;\n  }}\n"
        f"  memcpy(inst->x, x_next, sizeof(double) * {U}_DIM({U}_NX));\n"
        f"  inst->steps += 1;\n  inst->t = tb;\n"
        f"  if (worst >= 2.0) return {U}_NONFINITE;\n"
        f"  return worst != 0.0 ? {U}_NEWTON : {U}_OK;\n}}\n\n")


def _dense_init_c(t: _Target, f_start: str, f_tau) -> str:
    """The C at the end of NAME_init: with run-time delays, the delays from p (body ``f_tau``), checked,
    and their breaking-point table; then the constant past and the ring's first point (body ``f_start``)."""
    N, U = t.name, t.name.upper()
    init = ""
    if t.dense.tau_max:
        init = (f"  {{  /* the delays set by the parameters (read here only), checked, and their breaking points */\n"
                f"    double tv[{U}_NDELAY];\n    int k;\n"
                f"    in[0] = p; out[0] = tv;\n"
                f"    {N}_call({f_tau}, in, 1, out, 1);\n"
                f"    inst->bad_delay = -1;\n"
                f"    for (k = 0; k < {U}_NDELAY; ++k) {{\n"
                f"      {N}_time tk = {N}_tau_runtime[k] ? ({N}_time)tv[k] : {N}_delay_tau[k];\n"
                f"      inst->tau[k] = tk;\n"
                f"      if (!(isfinite(tk) && tk > {_tnum(0.0)} && tk <= {N}_tau_max[k] && {U}_H <= tk * {_tnum(1.0 + 1e-12)})) {{\n"
                f"        inst->bad_delay = k;\n        return {U}_DELAY;\n      }}\n    }}\n"
                f"    inst->nbreak = {N}_break_table(inst->tau, inst->brk, inst->bwork);\n"
                f"    if (inst->nbreak < 0) {{ inst->bad_delay = 0; return {U}_DELAY; }}\n  }}\n")
    return init + (
        f"  {{  /* the dense history: the constant past and its first point (t0, e, de/dt from the right) */\n"
        f"    double e0[3 * {U}_NDELAY], pt[3 * {U}_NDELAY];\n    int k;\n"
        f"    in[0] = inst->x; in[1] = inst->z; in[2] = u0; in[3] = p; out[0] = e0;\n"
        f"    {N}_call({f_start}, in, 4, out, 1);\n"
        f"    for (k = 0; k < {U}_NDELAY; ++k) {{\n"
        f"      inst->epast[k] = e0[k];\n      pt[k] = e0[{U}_NDELAY + k];\n"
        f"      pt[{U}_NDELAY + k] = pt[2 * {U}_NDELAY + k] = e0[2 * {U}_NDELAY + k];\n"
        f"      if (!isfinite(e0[k]) || !isfinite(e0[{U}_NDELAY + k])) return {U}_NONFINITE;\n    }}\n"
        f"    {N}_push(inst, t0, pt);\n  }}\n")


def _dense_fields(t: _Target):
    """The C of the instance's members of the dense history (the ring, the constant past, the read hints,
    the count, the next breaking point; with run-time delays the delays and their breaking points), and
    their bytes."""
    N, U, D = t.name, t.name.upper(), t.dense
    nd, nc, cap = len(t.delays), len(D.c), D.cap
    fields = (f"  {N}_time ring_t[{2 * cap}];  /* the dense history (a ring, each point twice): times */\n"
              f"  double ring_e[{2 * cap * nd}];  /* the delayed expressions there */\n"
              f"  double ring_dl[{2 * cap * nd}];  /* their slopes from the left */\n"
              f"  double ring_dr[{2 * cap * nd}];  /* and from the right */\n"
              f"  double epast[{nd}];  /* the constant past */\n"
              f"  long long hint[{nd * (nc + 1)}];  /* where each (delay, stage) read found its point last */\n"
              f"  long long count;  /* points written since {N}_init */\n"
              f"  int next_break;  /* the next breaking point */\n")
    fields_bytes = 8 * (2 * cap * (1 + 3 * nd) + nd + nd * (nc + 1) + 2)
    if D.tau_max:
        nwork = _break_work(D)
        fields += (f"  {N}_time tau[{nd}];  /* the delays, s, from the parameters at {N}_init */\n"
                   f"  {N}_time brk[{D.nbreak_max}];  /* their breaking points t - t0, increasing */\n"
                   f"  {N}_time bwork[{nwork}];  /* work of the breaking-point table */\n"
                   f"  int nbreak;  /* breaking points in brk */\n"
                   f"  int bad_delay;  /* after {U}_DELAY from {N}_init: the delay out of range (else -1) */\n")
        fields_bytes += 8 * (nd + D.nbreak_max + nwork + 2)
    return fields, fields_bytes


def _dense_header_text(t: _Target) -> str:
    """The header's paragraph on the exact delays of the dense history: the ring, the breaking points and
    the split steps, the order kept, each delay and the points it reads back, the run-time delays, and
    the constant past of NAME_step and NAME_simulate."""
    N, U, D = t.name, t.name.upper(), t.dense
    rt, cap = bool(D.tau_max), D.cap
    order_word = {1: "first", 2: "second", 3: "third", 4: "fourth"}.get(D.order, f"order-{D.order}")
    text = (f" * Exact delays: a dense history, the method of steps of lpre_sym.integrate.history (what\n"
            f" * lpre_sym.simulate runs by default, delay_history='dense'): a ring of {cap} points (t, e, de/dt from the left and from the right)\n"
            f" * of the delayed expressions, sized at generation for the longest delay (tau/h points, the breaking\n"
            f" * points within it and two more), read by cubic Hermite interpolation at every stage time t + c h - tau.\n"
            f" * Each step writes one point. Breaking points t0 + sum k_i tau_i (1 <= sum k_i <= {D.levels}, the\n"
            + (f" * at most {U}_NBREAK of inst->brk, computed by {N}_init): a step that contains one is split there\n"
               f" * inside {N}_instance_step\n" if rt else
               f" * {len(D.breaks)} of {N}_breaks): a step that contains one is split there inside {N}_instance_step\n") +
            f" * (two or more parts, each a {t.method} step), as lpre_sym.simulate splits it, so with a constant past\n"
            f" * {t.method} keeps its {order_word} order with tau off the step grid (measured by step halving in the\n"
            f" * tests; the shift registers of delay_history='register' give second order there).\n"
            + ("" if rt else f" * A step costs at most {D.parts} evaluation(s) of the step (its parts, for t0 = 0).\n") +
            " * Inputs are held over each step (their slope is taken as zero). Delays and the points each reads back:\n")
    rtd = dict(D.tau_max)
    for k, (dn, tau, L_) in enumerate(t.delays):
        text += (f" *   {dn}: tau = {tau!r} s = {tau / t.h:.6g} h -> {L_} points"
                 + (f" (set by the parameters: tau <= tau_max = {rtd[k]!r} s)\n" if k in rtd else "\n"))
    if rt:
        text += (f" * Run-time delays ({U}_TAU_RUNTIME): {N}_init evaluates each delay marked above from its p\n"
                 f" * (read there only: a later p does not move a delay) and refuses, with {U}_DELAY and the\n"
                 f" * delay's index in inst->bad_delay, a tau that is not finite, shorter than h or longer than\n"
                 f" * {N}_tau_max; then it computes the breaking points from those tau ({N}_break_table, the\n"
                 f" * rule of lpre_sym.integrate.history.breaking_points over the effective delays). Table bound {U}_NBREAK:\n"
                 f" * every sum of 1..{D.levels} of the {len(D.paths)} effective delays distinct; the ring's {cap}\n"
                 f" * points hold the longest tau_max, those breaking points and two more. {N}_delay_tau are the\n"
                 f" * defaults; a step costs at most {U}_MAX_PARTS = {D.parts} evaluations (the table's bound).\n")
    return text + (
        f" * {N}_step and {N}_simulate keep nothing between calls, so they assume a CONSTANT PAST:\n"
        f" * {N}_simulate starts from a past held at x0 (algebraic variables solved there) with the held\n"
        f" * input; {N}_step takes one step from x as if x and u had been constant for longer than every\n"
        f" * delay, so chained {N}_step calls do NOT delay anything. For true delays use the instance API\n"
        f" * ({N}_init / {N}_instance_step / {N}_instance_run), which keeps the history (copy the instance to\n"
        f" * save it; {N}_set_history / {N}_get_history move {U}_NHIST = 0 doubles).\n *\n")


def _hermite_c(N: str) -> str:
    """The cubic Hermite read of :data:`lpre_sym.integrate.dde_native._HERMITE_C` (the same operations in the
    same order, so a double build's values are its values) with the times in NAME_time, double in every
    build: the position s in the interval is computed in double and then taken in the values' type."""
    return (
        f"\nstatic void lpre_herm(const {N}_time *T, const double *E, const double *Dl, const double *Dr, int nd,\n"
        f"                      long long i, int k, {N}_time tq, double *v, double *dv) {{\n"
        f"  {N}_time ta = T[i], hh = T[i + 1] - ta;\n"
        f"  double s = (double)((tq - ta) / hh), hv = (double)hh, s2 = s * s, s3 = s2 * s;\n"
        f"  double y0 = E[i * nd + k], y1 = E[(i + 1) * nd + k], d0 = Dr[i * nd + k] * hv, d1 = Dl[(i + 1) * nd + k] * hv;\n"
        f"  *v = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * d0 + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * d1;\n"
        f"  *dv = ((6 * s2 - 6 * s) * (y0 - y1) + (3 * s2 - 4 * s + 1) * d0 + (3 * s2 - 2 * s) * d1) / hv;\n"
        f"}}\n")


def _dense_kernel(t: _Target) -> _Kernel:
    """The step of the method of steps around CasADi's code of the delay step: each stage time's delayed
    values from the ring by cubic Hermite interpolation (the C of :mod:`lpre_sym.integrate.history`), one ring point per
    step, a step split at the breaking points it contains."""
    N, U, D = t.name, t.name.upper(), t.dense
    rt = bool(D.tau_max)
    funs = [t.fn, D.start] + ([t.zsolve] if t.zsolve is not None else []) + ([D.taufun] if rt else [])
    code, names = _casadi_code(funs, f"{N}_cs_")
    f_step, f_start = names[0], names[1]
    f_tau = names[-1] if rt else None
    roles = {"zsolve": names[2]} if t.zsolve is not None else {}
    code = code + _hermite_c(N) + _COUNT_C.replace("double", f"{N}_time")   # (lpre_count reads times only)
    advance = _dense_tables(t) + _dense_ring_c(N, U) + _dense_part_c(t, f_step) + _dense_advance_c(t)
    fields, fields_bytes = _dense_fields(t)
    wbytes = _work_decl([t.fn], U)[3]
    frame = (8 * (_packed_in(t) + _packed_out(t) + max(t.nz, 1) + 18) + wbytes + 512
             + 8 * _body_scalars(code, f_step) + 256)
    return _Kernel(code=code, advance=advance, bodies=roles, ring=None, hist_next=False, frame=frame,
                   storage="a dense ring of (t, e, de/dt)", kind=f"the {t.method} delay step of the method of steps "
                   "(CasADi's code) reading a Hermite history", fields=fields, fields_bytes=fields_bytes,
                   init=_dense_init_c(t, f_start, f_tau),
                   init_funs=((f_start, D.start),) + (((f_tau, D.taufun),) if rt else ()),
                   delay_text=_dense_header_text(t))
