"""Pieces shared by several test modules and benchmarks (``from tests.shared import ...``; the
repository root is on ``sys.path`` through its ``conftest.py``, and the benchmarks insert it).

* :func:`dde_method_of_steps` — the exact solution of a scalar delay equation, in sympy: a
  reference independent of lpre_sym;
* :func:`ring_model` — a DAE whose algebraic variables are one coupled nonlinear block;
* :func:`cascade_model` / :func:`cascade_rhs` — the 40-state stiff cascade of oscillators and
  lags (``bench_simulate``), as an lpre_sym model and as a numpy right-hand side;
* :func:`fmpy_callbacks` / :func:`fmpy_slave` — FMPy callbacks whose logger appends (status,
  message) to a list, and a co-simulation FMU instantiated with them;
* :func:`mount_tmpfs` / :func:`fill_file_system` / :class:`Tmpfs` — a small tmpfs for one test
  (skipped where mounting is not allowed), filled to its last byte on request.
"""

import errno
import os
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp

import lpre_sym as ls


def assert_clean(exc: BaseException, *culprits: str) -> None:
    """Our exception family, no raw library error chained to it, and the message names every culprit."""
    assert isinstance(exc, ls.LpreError), f"{type(exc).__name__}: {exc}"
    assert exc.__cause__ is None and (exc.__context__ is None or exc.__suppress_context__), \
        f"a library error is chained to {exc!r}"
    for c in culprits:
        assert c in str(exc), (c, str(exc))


def relax():
    """x' = k (1 - x): steady state x = 1, eigenvalue -k exactly."""
    m = ls.Model("relax")
    k = m.parameter("k", 1.0)
    x = m.state("x", 0.5)
    m.ode(x, k * (1.0 - x))
    return m


def winding_count(f, re_lo, re_hi, w, n=40000):
    """Roots of the analytic ``f`` in the rectangle re_lo ≤ Re λ ≤ re_hi, |Im λ| ≤ w, by the phase of f sampled
    on its boundary (every step must turn the phase by less than π/4, else the sampling is refined): a
    reference for counts that shares nothing with the package's contour code."""
    for _ in range(6):
        t = np.linspace(0, 1, n, endpoint=False)
        edges = [re_lo + (re_hi - re_lo) * t - 1j * w, re_hi + 1j * (-w + 2 * w * t),
                 re_hi - (re_hi - re_lo) * t + 1j * w, re_lo + 1j * (w - 2 * w * t)]
        z = np.concatenate(edges + [edges[0][:1]])
        ph = np.diff(np.unwrap(np.angle(f(z))))
        if np.max(np.abs(ph)) < np.pi / 4:
            return int(round(np.sum(ph) / (2 * np.pi)))
        n *= 4
    raise AssertionError("the boundary sampling did not resolve the phase")


def dde_method_of_steps(a, b, tau, t_end):
    """x(t_end) of x' = a x + b x(t − τ), x = 1 for t ≤ 0: the method of steps in exact arithmetic
    (sympy numbers a, b, τ, t_end), rounded to a float at the end."""
    t, s = sp.symbols("t s", real=True)
    prev, x_at, k = sp.Integer(1), sp.Integer(1), 0
    while True:
        lo = k * tau
        xk = sp.exp(a * (t - lo)) * x_at + sp.integrate(sp.expand(sp.exp(a * (t - s)) * b * prev.subs(t, s - tau)),
                                                          (s, lo, t))
        if (k + 1) * tau >= t_end:
            return float(sp.N(xk.subs(t, t_end), 30))
        x_at, prev, k = xk.subs(t, (k + 1) * tau), xk, k + 1


def ring_model(n=30, name=None, c=0.1):
    """A DAE whose n algebraic variables are one coupled nonlinear block (a ring: each equation
    couples z_i with both neighbours), driven by the states; x2 feels the block through z_{n-1}."""
    m = ls.Model(name or f"ring{n}")
    x1 = m.state("x1", 1.0)
    x2 = m.state("x2", 0.0)
    u = m.input("u", 0.5)
    c = m.parameter("c", c)
    z = [m.algebraic(f"z{i}", 0.0) for i in range(n)]
    for i in range(n):
        m.alg(z[i] ** 3 + 3 * z[i] - 0.5 * z[i - 1] - 0.5 * z[(i + 1) % n] - x1 * (1 + 0.01 * i) - c * x2,
              name=f"ring{i}")
    m.ode(x1, -x1 + u - 0.2 * z[n // 2])
    m.ode(x2, x1 - x2 - c * z[-1] ** 2)
    m.output("y", z[0] + z[n // 2])
    return m


N_OSC, N_ACT = 10, 20             # 10 oscillators (20 states) + 20 actuator lags = 40 states
W = 2 * np.pi * np.linspace(1.0, 20.0, N_OSC)
ZETA = np.linspace(0.05, 0.3, N_OSC)
TA = np.geomspace(4.5e-5, 1e-2, N_ACT)     # actuator time constants (s)


def cascade_model(name="chain40", dae=False):
    """Lag j follows oscillator j//2 − 1 through tanh (the first two follow u = 1); oscillator i is
    driven by the mean of lags 2i, 2i+1 (with ``dae``, through an algebraic variable z_i)."""
    m = ls.Model(name)
    u = m.input("u", 1.0)
    xs = [m.state(f"x{i}", 0.0) for i in range(N_OSC)]
    vs = [m.state(f"v{i}", 0.0) for i in range(N_OSC)]
    acts = [m.state(f"a{j}", 0.0) for j in range(N_ACT)]
    for j in range(N_ACT):
        src = u if j < 2 else ca.tanh(3 * xs[j // 2 - 1])
        m.ode(acts[j], (src - acts[j]) / TA[j])
    for i in range(N_OSC):
        drive = 0.5 * (acts[2 * i] + acts[2 * i + 1])
        if dae:
            z = m.algebraic(f"z{i}", 0.0)
            m.alg(z - drive, name=f"drive{i}")
            drive = z
        m.ode(xs[i], vs[i])
        m.ode(vs[i], -2 * ZETA[i] * W[i] * vs[i] - W[i] ** 2 * (xs[i] + 0.5 * xs[i] ** 3 - drive))
    return m


def cascade_rhs(t, y):
    """The cascade's right-hand side in numpy (states x, v, a), for SciPy's integrators."""
    x, v, a = y[:N_OSC], y[N_OSC:2 * N_OSC], y[2 * N_OSC:]
    src = np.empty(N_ACT)
    src[:2] = 1.0
    src[2:] = np.tanh(3 * x[np.arange(2, N_ACT) // 2 - 1])
    drive = 0.5 * (a[0::2] + a[1::2])
    return np.concatenate([v, -2 * ZETA * W * v - W ** 2 * (x + 0.5 * x ** 3 - drive), (src - a) / TA])


def fmpy_callbacks(log):
    """FMPy's fmi2CallbackFunctions, the logger appending (status, message) to ``log``."""
    import fmpy
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)

    def logger(env, name, status, category, message):
        log.append((status, message.decode()))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    return cb


def fmpy_slave(path, tmp_path, label, log=None):
    """A co-simulation FMU instantiated by FMPy (unzipped under tmp_path/label): (slave, {name: vr})."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(path)
    unz = fmpy.extract(path, unzipdir=str(tmp_path / label))
    s = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=label)
    cb = fmpy_callbacks(log if log is not None else [])
    s.instantiate(callbacks=cb)
    s._lpre_callbacks = cb   # the ctypes callbacks live as long as the instance
    return s, {v.name: v.valueReference for v in md.modelVariables}


def mount_tmpfs(path: Path, opts: str) -> Path:
    """Mount a tmpfs with mount options ``opts`` (e.g. ``"size=64k,mode=0700"``) at ``path`` (made if
    needed); the test is skipped where mounting is not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({(r.stderr or r.stdout).strip()[:200]})")
    return path


def unmount(path: Path) -> None:
    """Lazily unmount what :func:`mount_tmpfs` mounted at ``path``."""
    subprocess.run(["umount", "-l", str(path)], capture_output=True)


def fill_file_system(path: Path) -> None:
    """Fill the file system holding the directory ``path`` to its last byte (a file ``filler`` in it)."""
    fd = os.open(path / "filler", os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        for chunk in (65536, 4096, 1):
            while True:
                try:
                    os.write(fd, b"\0" * chunk)
                except OSError as exc:
                    assert exc.errno == errno.ENOSPC
                    break
    finally:
        os.close(fd)


class Tmpfs:
    """A small tmpfs mounted for one test (skipped where mounting is not allowed)."""

    def __init__(self, path: Path, size: str, mode: str = "0700"):
        self.path = mount_tmpfs(path, f"size={size},mode={mode}")

    def remount(self, opts: str):
        r = subprocess.run(["mount", "-o", f"remount,{opts}", str(self.path)], capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot remount the tmpfs {opts} ({r.stderr.strip()[:200]})")

    def fill(self):
        """Fill the file system to its last byte."""
        fill_file_system(self.path)

    def close(self):
        unmount(self.path)
