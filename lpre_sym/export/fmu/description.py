"""The FMU's model description and configuration: its variables, their causality, and the dependencies.

``modelDescription.xml`` lists inputs, outputs, states, algebraic variables
and parameters by their model names with units and descriptions; the
dependencies (FMI 2.0 ``ModelStructure``) come from the Jacobian sparsity,
structural and conservative. ``lpre_fmu_config.h`` gives the C wrapper
(``fmi2/fmu_wrapper.c``) the sizes, value references and start values.
"""

from __future__ import annotations

from typing import Dict, List, Set
from xml.sax.saxutils import escape, quoteattr

import casadi as ca
import numpy as np

from ...integrate.linear_multistep import LinearMultistep
from ...version import __version__
from ..c.casadi_code import _cnum, _cstr

__all__ = ["GENERATION_TOOL"]

#: ``generationTool`` of every FMU written here: only such files are replaced without ``overwrite=True``.
GENERATION_TOOL = "lpre_sym"


def _z_dependencies(g, z, known) -> List[set]:
    """For each algebraic variable, the entries of ``known`` it may depend on through 0 = g(z, known).

    Structural and conservative: the variables and equations connected in the incidence graph of
    dg/dz are solved together, so each depends on every known any of those equations uses.
    """
    nz = int(z.numel())
    if nz == 0:
        return []
    Gz = ca.jacobian_sparsity(g, z)
    Gk = ca.jacobian_sparsity(g, known)
    parent = list(range(2 * nz))  # 0..nz-1 equations, nz.. variables

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for j, i in zip(Gz.row(), Gz.get_col()):
        parent[find(j)] = find(nz + i)
    deps: Dict[int, set] = {}
    for j, k in zip(Gk.row(), Gk.get_col()):
        deps.setdefault(find(j), set()).add(k)
    return [deps.get(find(nz + i), set()) for i in range(nz)]


def _dependencies(expr, z, known, zdeps) -> List[List[int]]:
    """Per row of ``expr``, the sorted indices of ``known`` it depends on (directly or through z)."""
    n = int(expr.numel())
    out: List[Set[int]] = [set() for _ in range(n)]
    if n == 0:
        return []
    if int(known.numel()):
        S = ca.jacobian_sparsity(expr, known)
        for r, k in zip(S.row(), S.get_col()):
            out[r].add(k)
    if zdeps:
        S = ca.jacobian_sparsity(expr, z)
        for r, i in zip(S.row(), S.get_col()):
            out[r] |= zdeps[i]
    return [sorted(s) for s in out]


def _model_structure(s, kind, rows) -> Dict[str, list]:
    """The FMI 2.0 ModelStructure: per tag (Outputs, Derivatives, InitialUnknowns) the unknowns' indices
    (1-based positions in ModelVariables = value reference + 1) and those of the knowns they depend on,
    the initial unknowns' under a constant past (the delays undelayed)."""
    vr_of = {(grp, i): vr for vr, (_, grp, i, _, _) in enumerate(rows)}
    _, g_u, y_u = s.undelayed()
    k_run = ca.vertcat(s.x, s.u)
    k_init = ca.vertcat(s.x, s.u, s.p)
    idx_run = [vr_of[("x", i)] + 1 for i in range(s.nx)] + [vr_of[("u", i)] + 1 for i in range(s.nu)]
    idx_init = idx_run + [vr_of[("p", i)] + 1 for i in range(s.np_)]
    zd_init = _z_dependencies(g_u, s.z, k_init)
    y_init = _dependencies(y_u, s.z, k_init, zd_init)
    deps: Dict[str, list] = {}
    if kind == "cs":
        # outputs are sampled at the communication points: no direct feedthrough
        deps["Outputs"] = [(vr_of[("y", i)] + 1, []) for i in range(s.ny)]
        deps["InitialUnknowns"] = [(vr_of[("y", i)] + 1, [idx_init[k] for k in y_init[i]]) for i in range(s.ny)]
        return deps
    zd_run = _z_dependencies(s.g, s.z, k_run)
    y_run = _dependencies(s.y, s.z, k_run, zd_run)
    f_run = _dependencies(s.f, s.z, k_run, zd_run)
    f_init = _dependencies(s.f, s.z, k_init, zd_init)
    deps["Outputs"] = [(vr_of[("y", i)] + 1, [idx_run[k] for k in y_run[i]]) for i in range(s.ny)]
    deps["Derivatives"] = [(vr_of[("dx", i)] + 1, [idx_run[k] for k in f_run[i]]) for i in range(s.nx)]
    deps["InitialUnknowns"] = sorted(
        [(vr_of[("y", i)] + 1, [idx_init[k] for k in y_init[i]]) for i in range(s.ny)]
        + [(vr_of[("dx", i)] + 1, [idx_init[k] for k in f_init[i]]) for i in range(s.nx)])
    return deps


def _fmu_description_text(m, s, kind, meth, h, exact, delay_history, rt_p) -> str:
    """The FMU's description (modelDescription.xml and LPREFMU_DESCRIPTION): its kind, the method and step,
    the exact delays and how they are kept, the delays set at initialization, the approximated delays."""
    if kind == "cs":
        desc = (f"{m.name}: lpre_sym co-simulation FMU, fixed-step {meth.name}, h = {h!r} s"
                + (f" (linear {int(meth.steps)}-step; starter {meth.starter} at the start and at each "
                   "restart at a stop, as in lpre_sym.simulate)"
                   if isinstance(meth, LinearMultistep) and int(meth.steps) > 1 else "")
                + (f", exact delays {', '.join(s.d_names)} "
                   + ("by the method of steps (a dense Hermite history)" if delay_history == "dense"
                      else "as ring buffers") if exact else "")
                + (", set at initialization from the parameters: " + ", ".join(sorted(set(rt_p.values())))
                   if rt_p else ""))
    else:
        desc = f"{m.name}: lpre_sym model-exchange FMU (the importer integrates)"
    approx = m.meta.get("approximation")
    if approx:
        desc += "; delays approximated: " + ", ".join(f"{k} = {v}" for k, v in approx.items())
    return desc


def _variables(model, s, kind):
    """(name, group, index, unit, doc) in value-reference order: x, z, u, p, y (and der(x) for ME)."""
    def meta(n):
        try:
            info = model.info(n)
        except KeyError:
            return None, None
        return info.get("unit"), info.get("doc")

    rows = []
    for grp, names in (("x", s.x_names), ("z", s.z_names), ("u", s.u_names), ("p", s.p_names), ("y", s.y_names)):
        for i, n in enumerate(names):
            rows.append((n, grp, i) + meta(n))
    if kind == "me":
        for i, n in enumerate(s.x_names):
            unit, _ = meta(n)
            rows.append((f"der({n})", "dx", i, f"{unit}/s" if unit else None, f"time derivative of {n}"))
    return rows


def _model_description(model, s, kind, rows, *, guid, method, h, mid, description, deps, fixed_p, sources,
                       rt_p=None):
    units = sorted({r[3] for r in rows if r[3]})
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    out.append(f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(s.name)} guid="{guid}" '
               f'description={quoteattr(description)} '
               f'generationTool="{GENERATION_TOOL} {__version__}" '
               f'variableNamingConvention="flat" numberOfEventIndicators="0">')
    src = "".join(f'      <File name="{escape(f)}"/>\n' for f in sources)
    if kind == "cs":
        out.append(f'  <CoSimulation modelIdentifier="{mid}" canHandleVariableCommunicationStepSize="true" '
                   'canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
                   'providesDirectionalDerivative="false">')
    else:
        out.append(f'  <ModelExchange modelIdentifier="{mid}" completedIntegratorStepNotNeeded="true" '
                   'canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
                   'providesDirectionalDerivative="true">')
    out.append("    <SourceFiles>\n" + src + "    </SourceFiles>")
    out.append("  </CoSimulation>" if kind == "cs" else "  </ModelExchange>")
    if units:
        out.append("  <UnitDefinitions>")
        out.extend(f"    <Unit name={quoteattr(u)}/>" for u in units)
        out.append("  </UnitDefinitions>")
    out.append('  <LogCategories>\n    <Category name="logEvents"/>\n    <Category name="logStatusWarning"/>\n'
               '    <Category name="logStatusDiscard"/>\n    <Category name="logStatusError"/>\n  </LogCategories>')
    out.append(f'  <DefaultExperiment startTime="0.0" stepSize="{_cnum(h)}"/>')
    out.append("  <ModelVariables>")
    start = {"x": s.x0, "u": s.u0, "p": s.p0}
    for vr, (n, grp, i, unit, doc) in enumerate(rows):
        if grp == "x":
            attrs, st = 'causality="local" variability="continuous" initial="exact"', start["x"][i]
        elif grp == "z":
            attrs, st = 'causality="local" variability="continuous" initial="calculated"', None
        elif grp == "u":
            attrs, st = 'causality="input" variability="continuous"', start["u"][i]
        elif grp == "p":
            attrs, st = 'causality="parameter" variability="fixed" initial="exact"', start["p"][i]
            if i in fixed_p:
                doc = ((doc + "; ") if doc else "") + "sets an exact delay: fixed at export"
            elif rt_p and i in rt_p:
                doc = ((doc + "; ") if doc else "") + f"sets the delay {rt_p[i]}: read at initialization"
        elif grp == "y":
            attrs, st = 'causality="output" variability="continuous" initial="calculated"', None
        else:
            attrs, st = 'causality="local" variability="continuous" initial="calculated"', None
        d = f" description={quoteattr(doc)}" if doc else ""
        real = []
        if grp == "dx":
            real.append(f'derivative="{i + 1}"')
        if unit:
            real.append(f"unit={quoteattr(unit)}")
        if st is not None:
            real.append(f'start="{_cnum(st)}"')
        out.append(f'    <!-- {vr + 1} --><ScalarVariable name={quoteattr(n)} valueReference="{vr}" {attrs}{d}>'
                   f'<Real {" ".join(real)}/></ScalarVariable>'.replace("<Real />", "<Real/>"))
    out.append("  </ModelVariables>")
    out.append("  <ModelStructure>")
    for tag in ("Outputs", "Derivatives", "InitialUnknowns"):
        items = deps.get(tag, [])
        if not items:
            continue
        out.append(f"    <{tag}>")
        for idx, dep in items:
            out.append(f'      <Unknown index="{idx}" dependencies="{" ".join(map(str, dep))}"/>')
        out.append(f"    </{tag}>")
    out.append("  </ModelStructure>")
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


def _state_check_lines(checks) -> List[str]:
    """The config's account of the stepper's history, for the wrapper's checks of an FMU state: the
    lengths of the ring buffers' registers, the dense ring's breaking-point table, the places of a
    multistep method's counters (``checks`` from the FMU's build; None: no stepper)."""
    checks = checks or {}
    blk = list(checks.get("blk_len", []))
    ms = checks.get("ms") or (0, 0, 0, 0)
    return [f"#define LPREFMU_NBLK {len(blk)}", f"#define LPREFMU_RING_TOTAL {sum(blk)}",
            "static const int lprefmu_blk_len[] = {" + (", ".join(map(str, blk)) or "1") + "};",
            f"#define LPREFMU_DENSE {int(bool(checks.get('dense')))}",
            f"#define LPREFMU_NBREAK {checks.get('nbreak', 0)}",
            f"#define LPREFMU_MS_K {ms[0]}", f"#define LPREFMU_MS_COUNT {ms[1]}", f"#define LPREFMU_MS_STARTER {ms[2]}",
            f"#define LPREFMU_MS_STARTS {ms[3]}"]


def _config_header(s, kind, rows, *, guid, h, method, description, fixed_p, sizes, checks=None):
    nv = len(rows)
    start = []
    for n, grp, i, _, _ in rows:
        start.append({"x": s.x0, "z": s.z0, "u": s.u0, "p": s.p0}.get(grp, np.zeros(max(s.nx, s.ny)))[i])
    pf = [int(i in fixed_p) for i in range(s.np_)]
    lines = [
        "/* lpre_fmu_config.h -- generated by lpre_sym fmu; do not edit. */",
        f"#define LPREFMU_CS {int(kind == 'cs')}",
        f"#define LPREFMU_NX {s.nx}", f"#define LPREFMU_NZ {s.nz}", f"#define LPREFMU_NU {s.nu}", f"#define LPREFMU_NP {s.np_}",
        f"#define LPREFMU_NY {s.ny}",
        *([f"#define LPREFMU_NREST {len(s.rest_index)}"] if s.rest_index else []),
        "#define LPREFMU_OX 0", "#define LPREFMU_OZ (LPREFMU_OX + LPREFMU_NX)", "#define LPREFMU_OU (LPREFMU_OZ + LPREFMU_NZ)",
        "#define LPREFMU_OP (LPREFMU_OU + LPREFMU_NU)", "#define LPREFMU_OY (LPREFMU_OP + LPREFMU_NP)", "#define LPREFMU_ODX (LPREFMU_OY + LPREFMU_NY)",
        f"#define LPREFMU_NV {nv}",
        f"#define LPREFMU_GUID \"{guid}\"",
        f"#define LPREFMU_H {_cnum(h)}",
        f"#define LPREFMU_METHOD {_cstr(method)}",
        f"#define LPREFMU_DESCRIPTION {_cstr(description)}",
        "#define LPREFMU_ZITER 50",
        "#define LPREFMU_ZTOL 1e-11",
        f"#define LPREFMU_SZ_ARG {max(sizes['arg'], 4)}", f"#define LPREFMU_SZ_RES {max(sizes['res'], 2)}",
        f"#define LPREFMU_SZ_IW {max(sizes['iw'], 1)}", f"#define LPREFMU_SZ_W {max(sizes['w'], 1)}",
        "static const double lprefmu_start[] = {" + (", ".join(_cnum(v) for v in start) or "0.0") + "};",
        "static const char *const lprefmu_names[] = {" + ", ".join([_cstr(r[0]) for r in rows] + ["0"]) + "};",
        "static const char *const lprefmu_g_names[] = {" + ", ".join([_cstr(n) for n in s.g_names] + ["0"]) + "};",
        "static const int lprefmu_p_fixed[] = {" + (", ".join(map(str, pf)) or "0") + "};",
        *_state_check_lines(checks),
    ]
    return "\n".join(lines) + "\n"

