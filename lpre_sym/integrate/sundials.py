"""CasADi's SUNDIALS integrators, CVODES (ODEs) and IDAS (DAEs), on the output grid.

SUNDIALS and CasADi print their own warnings (hundreds of lines when a run
fails): the evaluation warnings are switched off, the rest is captured and
the essential line reported; a failed run keeps the transient up to the
time it reached. Inputs given as steps (:func:`lpre_sym.steps`): one
integrator per piece between their jumps (:func:`_integrator_pieces`).
"""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np

from ..core.kernels import kernels
from ..errors import SimulationError, SpecError
from .base import Transient, _mat

__all__ = []


def _quiet(call):
    """Run ``call()`` with the C-level stderr (SUNDIALS' and CasADi's own printing) captured:
    (its value or None, the exception or None, the captured text)."""
    import contextlib
    import io
    import os
    import sys
    import tempfile
    # CasADi writes through Python's sys.stdout / sys.stderr, SUNDIALS may write to the C stderr
    sys.stderr.flush()
    py_out, py_err = io.StringIO(), io.StringIO()
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        out = exc = None
        try:
            with np.errstate(all="ignore"), contextlib.redirect_stdout(py_out), contextlib.redirect_stderr(py_err):
                out = call()
        except RuntimeError as e:
            exc = e
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        said = tmp.read().decode("utf-8", "replace")
    return out, exc, py_out.getvalue() + py_err.getvalue() + said


_SUNDIALS_T = re.compile(r"\bt\s*=\s*([-+0-9.eE]+)")


def _integrator(s, mname, h, ufun, x0, z0, p, t0, t_end, t_out, rtol, atol, notes, names):
    grid = _output_grid(s, mname, h, t0, t_end, t_out)
    X = ca.MX.sym("x", s.nx)
    Z = ca.MX.sym("z", s.nz)
    P = ca.MX.sym("p", s.np_)
    T = ca.MX.sym("t")
    u = ufun(T) if s.nu else ca.MX(0, 1)
    Ff = ca.Function("f", [s.x, s.z, s.u, s.p], [s.f, s.g])
    f, g = Ff(X, Z, u, P)
    dae = {"x": X, "p": P, "t": T, "ode": f}
    if s.nz:
        dae.update(z=Z, alg=g)
    # SUNDIALS and CasADi print their own warnings (hundreds of lines when a run fails): the
    # evaluation warnings are switched off, the rest is captured and the essential line reported
    opts = {"reltol": float(rtol), "abstol": float(atol), "show_eval_warnings": False}

    def run(upto):
        """Integrate over the output grid points before index ``upto`` of ``grid``."""
        pts = grid[:upto]
        pts = pts[pts > t0 + 1e-14 * max(1.0, abs(t0))]
        if not pts.size:
            return pts, None, None, None, ""
        try:
            I = ca.integrator("I", mname, dae, float(t0), pts.tolist(), opts)
        except RuntimeError as setup_error:
            msg = str(setup_error).strip().splitlines()
            raise SimulationError(f"model {s.name!r}: {mname} could not be set up "
                                  f"({msg[-1] if msg else setup_error}); check the model's equations") from None
        sol, exc, said = _quiet(lambda: I(x0=x0, z0=z0, p=p))
        return pts, I, sol, exc, said

    def result(upto, pts, I, sol):
        gr = grid[:upto]
        Xo = _mat(sol["xf"], s.nx, pts.size) if pts.size else np.zeros((s.nx, 0))
        Zo = _mat(sol["zf"], s.nz, pts.size) if pts.size else np.zeros((s.nz, 0))
        if pts.size < gr.size:
            Xo = np.hstack([x0[:, None], Xo])
            Zo = np.hstack([z0[:, None], Zo])
        st = I.stats() if I is not None else {}
        cost = {"steps": int(st.get("nsteps", 0) or 0), "rhs_evals": int(st.get("nfevals", 0) or 0),
                "rejected": int(st.get("netfails", 0) or 0)}
        Fy = kernels(s).outputs
        U = _mat(ufun.map(gr.size)(gr.reshape(1, -1)), s.nu, gr.size)
        Y = _mat(Fy.map(gr.size)(Xo, Zo, U, p, np.zeros((0, gr.size))), s.ny, gr.size)
        vals = {}
        for names_, arr in ((s.x_names, Xo), (s.z_names, Zo), (s.y_names, Y), (s.u_names, U)):
            for i, n in enumerate(names_):
                vals[n] = arr[i]
        return Transient(gr, vals, names, cost, mname, None, notes, None, s.name)

    pts, I, sol, exc, said = run(grid.size)
    if exc is None:
        res = result(grid.size, pts, I, sol)
        if not all(np.all(np.isfinite(v)) for v in res.values.values()):
            raise SimulationError(f"model {s.name!r}: {mname} returned non-finite values", None)
        return res
    # failed: the time SUNDIALS reached (its last "t = ..." line), and the transient up to there by a
    # second run over the output points before it (a few runs at most, each shorter)
    lines = [ln.strip() for ln in said.splitlines() if ln.strip()]
    found = [m for ln in lines for m in _SUNDIALS_T.findall(ln)]
    why = re.sub(r",\s*,", ",", next((ln for ln in reversed(lines) if "t =" in ln), ""))
    code = re.search(r'returned "([A-Z_]+)"', str(exc))
    code = code.group(1) if code else (str(exc).strip().splitlines() or ["failed"])[-1]
    t_fail = _as_float(found[-1]) if found else None
    upto = int(np.searchsorted(grid, t_fail, side="left")) if t_fail is not None else grid.size // 2
    part = None
    for _ in range(20):
        upto = min(upto, grid.size - 1)
        if upto <= 0:
            break
        pts2, I2, sol2, exc2, said2 = run(upto)
        if exc2 is None:
            cand = result(upto, pts2, I2, sol2)
            if all(np.all(np.isfinite(v)) for v in cand.values.values()):
                part = cand
                break
        upto //= 2
    reached = f"t = {t_fail:.6g}" if t_fail is not None else "an unknown time"
    kept = (f"SimulationError.result holds the transient up to t = {part.t[-1]:.6g}" if part is not None
            else "nothing could be kept")
    raise SimulationError(
        f"model {s.name!r}: {mname} failed at {reached} (between t = {t0:g} and {t_end:g}; {code}"
        f"{': ' + why if why else ''}); {kept}. The solution may grow without bound there or leave the "
        "model's domain: check the model, or try a fixed-step method to see where it goes bad", part)


def _as_float(text):
    try:
        return float(text)
    except ValueError:
        return None



def _integrator_pieces(s, mname, h, ufun, ustage, jumps, x0, z0, p, t0, t_end, t_out, rtol, atol, notes, names):
    """:func:`_integrator` piece by piece between the jump times of step inputs (:func:`lpre_sym.steps`).

    Each piece is a ``casadi.integrator`` of its own with the step inputs at
    their value there (``ustage(t, tm)`` at the piece's midpoint: a constant,
    also where SUNDIALS looks past the piece's end), restarted at the jump
    from the point reached, the algebraic variables solved with the new
    inputs. A point of the output at a jump time has the values right of it.
    """
    from ..core.kernels import consistent_z

    grid = _output_grid(s, mname, h, t0, t_end, t_out)
    tol = 1e-13 * max(1.0, abs(t0), abs(t_end))
    inner = [float(J) for J in jumps if t0 + tol < J < t_end - tol]
    bounds = [t0] + inner + [t_end]
    T = ca.MX.sym("t")
    pieces, x, z = [], np.asarray(x0, float), np.asarray(z0, float)
    cost = {"steps": 0, "rhs_evals": 0, "rejected": 0}
    for a, b in zip(bounds[:-1], bounds[1:]):
        uf = ca.Function("u_piece", [T], [ustage(T, a + 0.5 * (b - a))])
        if a > t0:   # restarted at the jump: the algebraic variables with the new inputs
            z = consistent_z(s, x, z, np.array(ufun(a)).ravel(), p) if s.nz else z
        pts = np.concatenate([[a], grid[(grid > a + tol) & (grid < b - tol)], [b]])
        try:
            tr = _integrator(s, mname, h, uf, x, z, p, a, b, pts, rtol, atol, notes, names)
        except SimulationError as exc:
            part = _joined(pieces + ([(exc.result, True)] if exc.result is not None else []), grid, tol, names,
                           mname, notes, s, cost)
            raise SimulationError(str(exc), part) from None
        pieces.append((tr, b >= t_end))
        for key in cost:
            cost[key] += int(tr.cost.get(key, 0))
        x = np.array([tr.values[n][-1] for n in s.x_names])
        z = np.array([tr.values[n][-1] for n in s.z_names])
    out = _joined(pieces, grid, tol, names, mname, notes, s, cost)
    if jumps.size and abs(float(jumps[-1]) - t_end) <= tol and out.t.size and abs(out.t[-1] - t_end) <= tol:
        _right_of_jump(s, out, ufun, p, t_end)   # (a jump at the end: the last point right of it)
    notes.append(f"step inputs: {jumps.size} jump(s) integrated exactly ({len(bounds) - 1} {mname} piece(s), "
                 "restarted at each jump)")
    return out


#: The most output times of one CVODES / IDAS run (each is a stop of the integrator and a column of
#: the result); below it the memory they take is checked against what is available.
MAX_OUTPUT_POINTS = 10**8

#: Time resolution of the output grid, relative to the largest |t|: an ``h`` below it gives output times
#: that round together (and that the integrator's grid drops next to ``t0``).
_TIME_RESOLUTION = 1e-12


def _output_grid(s, mname, h, t0, t_end, t_out):
    """The output times of :func:`_integrator`: ``t_out``, or every ``h`` from ``t0`` (the last at ``t_end``),
    checked first (:func:`_check_grid`)."""
    _check_grid(s, mname, h, t0, t_end, t_out)
    if t_out is not None:
        return np.asarray(t_out, float)
    n = int(math.ceil((t_end - t0) / h - 1e-9))
    grid = t0 + h * np.arange(n + 1)
    grid[-1] = min(grid[-1], t_end) if n else t_end
    return grid


def _check_grid(s, mname, h, t0, t_end, t_out):
    """Refuse, before any work, an output grid whose times round together (``h`` below the time's
    resolution) or that has too many points: at most :data:`MAX_OUTPUT_POINTS`, and no more than
    the available memory holds (:func:`lpre_sym.core.validate.memory_budget`)."""
    from ..core import validate

    if t_out is None:
        fix = (f"give a larger `h`, or t_out= with the times you need (with method {mname!r}, h only spaces the "
               "output times; the integrator chooses its own steps by rtol and atol)")
        scale = max(1.0, abs(t0), abs(t_end))
        if not h >= _TIME_RESOLUTION * scale:
            raise SpecError(f"simulate: h = {h:g} s is below the time's resolution near t = {scale:g} s "
                            f"({_TIME_RESOLUTION * scale:g} s): the output times t0 + k h are not resolved; {fix}")
        n = math.ceil((t_end - t0) / h - 1e-9) + 1
        what = f"t_end - t0 = {t_end - t0:g} s at h = {h:g} s is {n:.3g} output times"
    else:
        n = int(np.size(t_out))
        what = f"t_out has {n:.3g} output times"
        fix = "give fewer output times in t_out"
    if n > MAX_OUTPUT_POINTS:
        raise SpecError(f"simulate: {what}, more than the {MAX_OUTPUT_POINTS:.0e} a {mname} run takes; {fix}")
    per_point = 8.0 * (3 * (s.nx + s.nz) + 2 * (s.ny + s.nu) + 2) + 40   # results, CasADi's copies, the grid
    if n * per_point <= 2.0 ** 20:   # (no probe of the memory for a small output)
        return
    budget = validate.memory_budget()
    if n * per_point > budget:
        raise SpecError(f"simulate: {what}, which take {validate.size_text(n * per_point)} with model "
                        f"{s.name!r}'s {s.nx + s.nz + s.ny + s.nu} values each, more than the "
                        f"{validate.size_text(budget)} available; {fix}")


def _joined(pieces, grid, tol, names, mname, notes, s, cost):
    """The pieces' transients as one on ``grid``: a piece's first point where it is an output time (at a jump:
    the values right of it), its inner points, and the last piece's end."""
    ts, vals = [], {n: [] for n in _names_of(s)}
    for tr, last in pieces:
        t = np.asarray(tr.t, float)
        on = np.abs(grid[np.clip(np.searchsorted(grid, t), 0, grid.size - 1)] - t) <= tol
        on |= np.abs(grid[np.clip(np.searchsorted(grid, t) - 1, 0, grid.size - 1)] - t) <= tol
        keep = on.copy()
        if t.size > 1 and not last:
            keep[-1] = False   # (the next piece's first point, right of the jump)
        ts.append(t[keep])
        for n in vals:
            vals[n].append(np.asarray(tr.values[n], float)[keep])
    t = np.concatenate(ts) if ts else np.zeros(0)
    return Transient(t, {n: np.concatenate(v) if v else np.zeros(0) for n, v in vals.items()}, names, dict(cost),
                     mname, None, notes, None, s.name)


def _names_of(s):
    """Every name of a transient of ``s``: states, algebraic variables, outputs, inputs."""
    return list(s.x_names) + list(s.z_names) + list(s.y_names) + list(s.u_names)


def _right_of_jump(s, tr, ufun, p, t):
    """The last point of ``tr`` (at ``t``, a jump time) given the values right of the jump."""
    from ..core.kernels import consistent_z

    x = np.array([tr.values[n][-1] for n in s.x_names])
    z = np.array([tr.values[n][-1] for n in s.z_names])
    u = np.array(ufun(t)).ravel()
    z = consistent_z(s, x, z, u, p) if s.nz else z
    y = np.array(kernels(s).outputs(x, z, u, p, np.zeros(0))).ravel() if s.ny else np.zeros(0)
    for names_, arr in ((s.z_names, z), (s.y_names, y), (s.u_names, u)):
        for i, n in enumerate(names_):
            tr.values[n][-1] = arr[i]
