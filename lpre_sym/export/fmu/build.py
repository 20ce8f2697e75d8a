"""FMI 2.0 export: co-simulation FMUs with exact delays, and model-exchange FMUs.

:func:`fmu` writes a Functional Mock-up Unit (FMI 2.0, a zip) of one model:
``modelDescription.xml``, the C sources under ``sources/`` and a binary for
this platform under ``binaries/`` (compiled with the system C compiler).

- **Co-simulation** (``kind="cs"``): the FMU steps the model with the fixed-step
  method and step ``h`` of :func:`lpre_sym.codegen`'s C (its instance API),
  so exact delays are ring buffers, DAEs are solved by its Newton at every stage
  and the physical limits apply. ``fmi2DoStep`` accepts any communication step
  that is a whole number (at least one) of ``h`` (to 1e-6 of a step) and refuses
  any other with ``fmi2Error`` and a logged message, a step that is not finite or
  not positive too (FMI 2.0, 4.2.2: the step "must be > 0.0", so a zero step is
  no event iteration): the FMU never takes a shorter step, so its
  results are those of :func:`lpre_sym.simulate` with the same method and ``h``.
  A linear multistep method (``"ab2"``, ``"ab3"``, ``"ab4"``, ``"implicit-euler"``,
  ``"trapezoid"``, ``"bdf2"``; delay-free models only) keeps its past points and
  derivatives in the instance; its starter takes the first steps after
  ``fmi2ExitInitializationMode`` (and after ``fmi2Reset``) and every restart at a
  stop (:mod:`lpre_sym.integrate.multistep`), step for step as in :func:`lpre_sym.simulate`.
  Inputs are held over each communication step; the outputs are those at the end
  of the last step (no direct feedthrough). ``fmi2GetFMUstate`` /
  ``fmi2SetFMUstate`` and serialization copy the instance (ring buffers and
  multistep history included). A serialized state carries a head (a mark, its
  layout's version and sizes, the FMU's GUID) and a 64-bit FNV-1a checksum of its
  bytes; ``fmi2DeSerializeFMUstate`` and ``fmi2SetFMUstate`` refuse with
  ``fmi2Error`` and a message saying what is wrong, the instance unchanged, a
  state that is damaged, of another FMU, or whose indices are out of range (the
  ring heads within their registers, the dense history's point count, breaking
  point and read positions, the multistep counters, the step count and time, the
  phase), so that no state the importer hands back can crash the FMU. With ``delay_history="dense"`` the exact delays
  are codegen's dense history instead (the method of steps: a ring of
  ``(t, e, de/dt)`` read by cubic Hermite interpolation, steps split at the
  breaking points inside ``fmi2DoStep``'s steps, the method's order kept with
  τ off the step grid), the results those of :func:`lpre_sym.simulate`'s
  default; it needs ``h`` at most the shortest delay, and is the default
  wherever it can run (the rule of
  :func:`lpre_sym.integrate.integrators.choose_delay_history`).
  Approximated delays (``delays=SPEC``): their states start at rest for the
  constant past of the start point (the states, inputs and parameters set in
  initialization mode) by :func:`lpre_sym.core.start.start_at_rest`, in both
  kinds, at ``fmi2ExitInitializationMode``; a start value the importer sets
  for such a state is replaced there.
  With ``tau_max={delay: bound}`` too, the parameters that set those delays
  are tunable before initialization (the ring sized for the bound, the
  breaking points computed at ``fmi2ExitInitializationMode``), not fixed.
- **Model exchange** (``kind="me"``): CasADi's C of the right-hand side; for a
  DAE the algebraic variables are solved inside the FMU by Newton's method
  (warm-started from their last values, then from their start values; at most
  50 iterations each, converged when every step is below 1e-11 (1 + |z|))
  whenever states, inputs or parameters change. CasADi's C gives the residual g
  and the Newton step (dg/dz)⁻¹ g by CasADi's sparse QR, so the sources, the
  instance's memory and the work per step grow with the Jacobian's nonzeros
  (and their fill), not with nz² or nz³. A g that is exactly 0 at the current
  values is kept without a step (dg/dz may be singular there). A failed solve (or a
  NaN/Inf value) is ``fmi2Discard`` with a logged message naming the equation of
  largest residual: the importer may retry with a shorter step, and the instance
  stays usable (``fmi2Error`` only in initialization mode).
  ``fmi2GetDirectionalDerivative`` is provided: the derivatives of any variable
  (state derivatives, outputs, algebraic variables) with respect to states,
  inputs and parameters, from CasADi's forward-mode AD, the algebraic variables
  eliminated by the implicit function theorem (dz = -g_z^-1 (g_x dx + g_u du +
  g_p dp), with the same LU), in initialization, event and continuous-time mode.
  Delays must be approximated (``delays=SPEC`` or ``"auto"``). Limits are
  not applied (as with :func:`lpre_sym.simulate`'s integrators). The importer's
  integrator integrates: a ``method`` given for it is checked and warned about
  (``LpreWarning``), and the FMU names no method.

Calls out of FMI 2.0's state machine (its tables in 3.2.3 and 4.2.4) are
``fmi2Error`` with a message: ``fmi2GetReal`` before initialization mode,
``fmi2GetDerivatives`` and ``fmi2GetContinuousStates`` before it, ``fmi2DoStep``
outside step mode, ``fmi2SetContinuousStates`` outside continuous-time mode, a
NULL FMU state, any step or input after ``fmi2Terminate`` or an error (then
``fmi2Reset`` or ``fmi2SetFMUstate``); ``fmi2SetTime`` needs a finite time. Allowed
beyond the tables, as harmless: ``fmi2GetReal`` of every variable in
initialization mode (computed from the current start values), ``fmi2SetTime`` in
event mode, ``fmi2Terminate`` in any state.

A co-simulation FMU does not provide directional derivatives
(``providesDirectionalDerivative="false"``): its outputs have no direct
feedthrough, so the derivatives FMI 2.0 defines for co-simulation (outputs with
respect to inputs at a communication point) are zero, and those of a step's
result would need the sensitivities of the fixed-step integration, which the
FMU does not generate.

Parameters are settable before ``fmi2ExitInitializationMode`` (variability
``fixed``), except those that set an exact delay in a co-simulation FMU (its
ring buffer is sized at export): setting one to another value is refused.
Every instance owns all its memory, so several run side by side.

An existing file is replaced only if it is an FMU this package wrote
(``generationTool="lpre_sym ..."`` in its ``modelDescription.xml``) or with
``overwrite=True``; the FMU is written to a temporary file and moved into place.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ...analysis.auto import approximate
from ...core.compiler import c_compiler, os_advice, os_reason
from ...core.io import atomic_write
from ...core.validate import check_real
from ...errors import (CodegenWriteError, CompilerError, DelayError, FmuOverwriteError, LpreError, LpreWarning,
                      ModelError, SpecError, warn)
from ...integrate.integrators import choose_delay_history, integrator, integrator_names
from ...integrate.linear_multistep import LinearMultistep
from ...integrate.multistep import _history_layout
from ...model import Model
from ..c.generate import _check_args, codegen
from ...integrate.step_check import check_mode
from ..c.target import _tau_runtime
from .description import GENERATION_TOOL, _config_header, _fmu_description_text, _model_description, \
    _model_structure, _variables
from .numerics import _casadi_file, _me_functions

__all__ = ["fmu"]

_KINDS = ("cs", "me")
_HERE = Path(__file__).resolve().parent / "fmi2"
_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
_TIMEOUT = 300.0  # s, for one compile
# names of the wrapper's own files and C prefix, which a model identifier must not take
_RESERVED = {"lpre_fmu_config", "lprefmu", "fmi2functions", "fmi2functiontypes", "fmi2typesplatform"}


def _platform() -> Tuple[str, str]:
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    if sys.platform.startswith("linux"):
        return "linux" + bits, ".so"
    if sys.platform == "darwin":
        return "darwin" + bits, ".dylib"
    raise CompilerError(f"FMU binaries are built here for Linux and macOS only, not {sys.platform!r}; "
                        "the sources under sources/ can be compiled by the importing tool")


def _is_ours(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as z:
            head = z.read("modelDescription.xml")[:4096].decode("utf-8", "replace")
    except (OSError, KeyError, zipfile.BadZipFile):
        return False
    return re.search(r'generationTool="' + re.escape(GENERATION_TOOL) + r'[ "]', head) is not None


def _check_target(path: Path, overwrite: bool):
    if path.is_dir():
        raise FmuOverwriteError(f"{str(path)!r} is a directory; give the FMU's file name (e.g. model.fmu)")
    if path.exists() and not overwrite and not _is_ours(path):
        raise FmuOverwriteError(
            f"refusing to overwrite {str(path)!r}: it exists and is not an FMU written by lpre_sym; "
            "move it away, choose another file, or pass overwrite=True (--force)")


def _prepare_model(model, kind, delays, f_max):
    """The model to export (delays approximated as asked) and whether exact delays remain."""
    if not isinstance(model, Model):
        raise ModelError(f"fmu expects an lpre_sym Model, got {type(model).__name__}; "
                         "load a model file or a bundled model with ls.load_model first")
    if isinstance(delays, str) and delays.strip().lower() == "exact":
        delays = None
        if kind == "me":
            raise DelayError("delays='exact' is for co-simulation FMUs (kind='cs'); a model-exchange FMU "
                             "needs approximated delays: pass delays=SPEC (e.g. 'pade:4') or 'auto'")
    if delays is not None and not isinstance(delays, (str, dict)):
        raise SpecError(f"delays must be None, 'exact', an approximant spec, 'auto' or a dict by delay name; "
                        f"got {delays!r}")
    if model.delays and delays is not None:
        model = approximate(model, delays, f_max=f_max)
    if kind == "me" and model.delays:
        raise DelayError(
            f"model {model.name!r} has exact delays ({', '.join(repr(d.name) for d in model.delays)}): a "
            "model-exchange FMU needs them approximated; pass delays=SPEC (e.g. delays='pade:4', or 'auto'; "
            "--delays SPEC on the command line), or export a co-simulation FMU (kind='cs'), which keeps them exact")
    return model, bool(model.delays)


def _check_keeps_delays(m, meth):
    """A DelayError if the fixed-step method of a co-simulation FMU cannot keep ``m``'s exact delays."""
    if not integrator(meth).supports("exact_delays"):
        keep = [n for n in integrator_names("exact_delays") if n in integrator_names("codegen")]
        raise DelayError(f"model {m.name!r} has exact delays ({', '.join(repr(d.name) for d in m.delays)}): the "
                         f"method {meth.name!r} does not keep exact delays; pass delays=SPEC (e.g. "
                         "delays='pade:4') to approximate them, or use a method that keeps them exact as ring "
                         f"buffers ({', '.join(keep)})")


def _compile(cc: List[str], src: Path, files: Sequence[str], out: Path):
    cmd = list(cc) + ["-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-I", str(src)] + \
        [str(src / f) for f in files] + ["-o", str(out), "-lm"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=_TIMEOUT)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CompilerError(f"could not run the C compiler {cc[0]!r}: {exc}") from None
    if r.returncode != 0:
        first = next((ln for ln in r.stderr.splitlines() if "error" in ln), r.stderr.strip()[:300])
        raise CompilerError(f"compiling the FMU failed ({' '.join(cmd[:2])} ...): {first}")


def _checked_options(path, kind, method, h, f_max, newton_iters, name, delay_history, tau_max):
    """``fmu``'s options checked (a SpecError naming the first bad one): the kind normalised, the fixed-step
    method looked up (``"rk4"`` if None), ``h`` as a positive float; returns (kind, method, h)."""
    _check_args("fmu", path, "path", h, newton_iters, name)
    check_real(f_max, "f_max", "fmu", positive=True)
    if not isinstance(kind, str) or kind.strip().lower() not in _KINDS:
        raise SpecError(f"kind must be 'cs' (co-simulation) or 'me' (model exchange); got {kind!r}")
    kind = kind.strip().lower()
    if delay_history not in (None, "register", "dense"):
        raise SpecError(f"delay_history must be None (dense where it can run), 'register' or 'dense'; got "
                        f"{delay_history!r}")
    if tau_max is not None and (kind != "cs" or delay_history == "register"):
        raise SpecError("tau_max (delays set at initialization) needs a co-simulation FMU with the dense history "
                        f"(kind='cs', delay_history='dense'); got kind={kind!r}, delay_history={delay_history!r}")
    if kind == "me" and delay_history == "dense":
        raise SpecError("delay_history='dense' is the exact delays' history of a co-simulation FMU (kind='cs'); "
                        "a model-exchange FMU needs its delays approximated (delays=SPEC) and has no history")
    integ = integrator("rk4" if method is None else method)
    if kind == "cs":
        integ.require("codegen", "fmu(kind='cs')")
    meth = integ.coefficients
    try:
        h = float(h)
    except (TypeError, ValueError):
        raise SpecError(f"h must be a positive number of seconds; got {h!r}") from None
    if not (np.isfinite(h) and h > 0):
        raise SpecError(f"h must be positive and finite; got {h!r}")
    return kind, meth, h


def _model_identifier(mid: str) -> str:
    """``mid`` if it can be the FMU's model identifier (a C identifier the wrapper's files do not use)."""
    if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*\Z", mid):
        raise ModelError(f"the model identifier {mid!r} must be a C identifier (letters, digits, '_'); "
                         "pass name=... to choose one")
    if mid.lower() in _RESERVED:
        raise ModelError(f"the model identifier {mid!r} is used by the FMU's own files; pass name=... to choose "
                         "another")
    return mid


def _warn_unused_by_model_exchange(m, s, method):
    """Warn of what a model-exchange FMU does not use: a ``method``, the model's limits."""
    if method is not None:
        warn(f"method={method!r} is not used by a model-exchange FMU (the importer's integrator "
             "integrates it); export kind='cs' to step with it", LpreWarning)
    if s.limits:
        warn(f"model {m.name!r} has limits on {', '.join(s.x_names[i] for i, _, _ in s.limits)}: a "
             "model-exchange FMU does not apply them (the importer's integrator owns the states)", LpreWarning)


def _delay_parameters(s, exact: bool, tau_max) -> Tuple[set, Dict[int, str]]:
    """The parameters that set an exact delay, fixed at export (the ring buffers are sized by them), and
    those that set a delay at initialization (``tau_max``), each with the delays' names and bounds."""
    fixed_p = set()
    if exact and s.np_:
        fixed_p = set().union(*s.delay_parameters())
    rt_p: Dict[int, str] = {}
    if tau_max is not None:
        if not exact:
            raise SpecError("tau_max needs exact delays (delays='exact' or None); this FMU approximates them")
        rt = _tau_runtime(s, tau_max, np.asarray(s.tau0, float).ravel())
        dep = s.delay_parameters()
        fixed_p = set().union(*[dep[k] for k in range(s.nd) if k not in rt])
        for i in range(s.np_):
            names = [s.d_names[k] for k in sorted(rt) if i in dep[k]]
            if names:
                rt_p[i] = ", ".join(f"{n} (tau_max = {rt[s.d_names.index(n)]!r} s)" for n in names)
    return fixed_p, rt_p


def _cs_model_sources(m, src: Path, meth, h, exact, mid, newton_iters, delay_history, tau_max,
                      check="auto") -> List[str]:
    """The numerics of a co-simulation FMU: codegen's C of the model written into ``src`` (without its
    example program, which has a main() of its own); returns the names of its .c files."""
    written = codegen(m, src, method=meth, h=h, delays="exact" if exact else None, name=mid,
                      newton_iters=newton_iters, overwrite=True,
                      delay_history=delay_history if exact else "register", tau_max=tau_max, check=check)
    example = written.pop("example", None)
    if example:
        Path(example).unlink(missing_ok=True)
    return sorted(Path(v).name for v in written.values() if str(v).endswith(".c"))


def _state_checks(src: Path, mid: str, meth, s, dense: bool) -> Dict[str, object]:
    """What the wrapper range-checks in a co-simulation FMU state besides its own fields, read from
    codegen's C in ``src`` (its tables are static there): the lengths of the ring buffers' registers,
    the dense history's breaking-point bound, the places of a multistep method's counters in the history."""
    c_text, h_text = (src / f"{mid}.c").read_text(), (src / f"{mid}.h").read_text()

    def define(text, key):
        found = re.search(rf"^#define {mid.upper()}_{key} (\d+)\b", text, re.M)
        return int(found.group(1)) if found else None

    nhist, nblk = define(h_text, "NHIST"), define(c_text, "NBLK")
    found = re.search(rf"static const int {mid}_blk_len\[\] = \{{([0-9, ]*)\}};", c_text)
    blk = [int(v) for v in found.group(1).split(",")] if found and nblk else []
    nbreak = define(c_text, "NBREAK") if dense else 0
    ms, ms_ok = None, True
    if isinstance(meth, LinearMultistep):
        sl, _, n = _history_layout(int(meth.steps), s.nx, s.nz)
        ms = (int(meth.steps), sl["count"].start, sl["starter_steps"].start, sl["starts"].start)
        ms_ok = n == nhist
    if nhist is None or nblk is None or len(blk) != nblk or sum(blk) > nhist or nbreak is None or not ms_ok:
        raise CompilerError(f"the C that codegen wrote for {mid!r} does not have the history layout the FMU's "
                            "checks of its states read (a bug of lpre_sym: please report it, with the model)")
    return {"blk_len": blk, "dense": dense, "nbreak": nbreak, "ms": ms}


def _write_wrapper_sources(src: Path, mid: str, funs) -> Dict[str, int]:
    """CasADi's C of ``funs`` (MID_fx.c), the FMI headers and their license, and the wrapper (fmu_MID.c)
    written into ``src``; returns the sizes of the CasADi calls' arrays."""
    fx_text, sizes = _casadi_file(funs, f"{mid}_fx.c")
    (src / f"{mid}_fx.c").write_text(fx_text)
    for hname in _HEADERS:
        shutil.copyfile(_HERE / hname, src / hname)
    shutil.copyfile(_HERE / "LICENSE.txt", src / "LICENSE_fmi2.txt")
    wrapper = (_HERE / "fmu_wrapper.c").read_text().replace("@M@", mid).replace("@U@", mid.upper())
    (src / f"fmu_{mid}.c").write_text(wrapper)
    return sizes


def _guid(src: Path, config) -> str:
    """The FMU's GUID: a hash of every file in ``src`` (by name) and of ``config``."""
    hsh = hashlib.sha256()
    for f in sorted(p.name for p in src.iterdir()):
        hsh.update(f.encode() + b"\0" + (src / f).read_bytes())
    hsh.update(repr(config).encode())
    return "{" + str(uuid.UUID(bytes=hsh.digest()[:16])) + "}"


def _write_error(exc: OSError, path: Path, what: str) -> CodegenWriteError:
    """The house error of a failed write of the FMU ``path`` (``what`` failed), naming it and what to do."""
    err = CodegenWriteError(f"cannot write the FMU {str(path)!r}: {what} ({os_reason(exc)}); "
                            f"{os_advice(exc, 'choose another file (path=...) or make its directory writable')}; "
                            "nothing was written")
    err.errno = exc.errno
    return err


def _work_dir(path: Path) -> Path:
    """The build's temporary directory beside ``path`` (in its directory, made first), so that the FMU is
    moved into place at the end; a directory that cannot be written is a CodegenWriteError naming ``path``."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=".lpre_fmu_", dir=str(path.parent)))
    except OSError as exc:
        raise _write_error(exc, path, f"its directory {str(path.parent)!r} cannot be written to") from None


def _write_zip(path: Path, overwrite: bool, md: str, binary: Path, binary_name: str, src: Path):
    """The FMU's zip (the model description, the binary as ``binary_name``, the files of ``src`` under
    sources/) written beside ``path`` and moved into place."""
    def write(tmp):
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.write(binary, binary_name)
            for f in sorted(p.name for p in src.iterdir()):
                z.write(src / f, f"sources/{f}")
        _check_target(path, overwrite)  # again: the file may have appeared meanwhile

    try:
        atomic_write(path, write, to_path=True)
    except LpreError:
        raise
    except OSError as exc:
        raise _write_error(exc, path, "the file cannot be written") from None


def fmu(model, path, *, kind: str = "cs", method: Optional[str] = None, h: float = 1e-3, delays=None,
        f_max: float = 50.0, name: Optional[str] = None, newton_iters: int = 4,
        overwrite: bool = False, delay_history: Optional[str] = None, tau_max=None, check="auto") -> str:
    """Write an FMI 2.0 FMU of a model (co-simulation or model exchange).

    Parameters
    ----------
    model : Model
        The model; its variable names, units and docs label the FMU's variables.
    path : str or path
        The ``.fmu`` file to write.
    kind : {"cs", "me"}, keyword-only
        ``"cs"``: co-simulation, stepping with ``method`` and ``h`` (exact delays
        as ring buffers). ``"me"``: model exchange (the importer integrates; a
        DAE's algebraic variables by a numeric Newton inside the FMU;
        ``fmi2GetDirectionalDerivative`` provided).
    method : str, keyword-only
        The fixed-step method of a co-simulation FMU (default ``"rk4"``): a
        Runge–Kutta method (``"euler"``, ``"rk2"``, ``"heun"``, ``"rk4"``,
        ``"merson"``, ...) or a linear multistep method (``"ab2"``, ``"ab3"``,
        ``"ab4"``, ``"implicit-euler"``, ``"trapezoid"``, ``"bdf2"``; these need a
        delay-free model or ``delays=SPEC``, and their starter takes the first
        steps and every restart at a stop). Not used by ``"me"`` (the importer's
        integrator integrates): giving one there warns.
    h : float, keyword-only
        The fixed step of a co-simulation FMU (``fmi2DoStep`` takes whole
        multiples of it); the default output interval of either kind.
    delays : None, "exact", str or dict, keyword-only
        None: keep the model's delays exact (co-simulation only). An approximant
        spec (``"pade:4"``), ``"auto"`` (chosen for the band ``f_max``) or a dict
        by delay name: approximate them first. Required for ``"me"`` when the
        model has delays.
    f_max : float, keyword-only
        The band of ``delays="auto"``, Hz.
    name : str, keyword-only
        The model identifier (C prefix and binary name; default the model's name).
    newton_iters : int, keyword-only
        Fixed Newton iterations per stage of a co-simulation FMU (DAEs).
    overwrite : bool, keyword-only
        Replace an existing file that lpre_sym did not write.
    delay_history : {None, "dense", "register"}, keyword-only
        The exact delays' history in a co-simulation FMU, as for
        :func:`lpre_sym.codegen` and :func:`lpre_sym.simulate`: None
        (default) the dense one where it can run, else the shift registers
        (said in the FMU's description); ``"dense"`` the method of steps (the
        order of ``method`` kept with τ off the step grid; h at most the
        shortest delay); ``"register"`` ring buffers of the shift registers.
        A model-exchange FMU has no delay history (its delays are approximated).
    tau_max : dict, keyword-only
        ``{delay name: bound, s}`` with ``delay_history="dense"``: these delays
        are set at initialization from the parameters (as for
        :func:`lpre_sym.codegen`), so the parameters that set them are
        tunable before ``fmi2ExitInitializationMode`` (FMI 2.0 variability
        "fixed") instead of fixed at export; a τ that is not finite, shorter
        than ``h`` or longer than its bound fails the initialization
        (fmi2Error, the message naming the delay).
    check : True, False or "auto", keyword-only
        The step check of a co-simulation FMU's C (:func:`lpre_sym.codegen`'s ``check``).

    Returns
    -------
    str
        The path written.

    Warns
    -----
    LpreWarning
        ``kind="me"`` with a ``method`` (not used), or with limits (not applied).

    Raises
    ------
    SpecError
        An unknown ``kind``, a bad ``h`` or method.
    DelayError
        A model-exchange FMU of a model with exact delays and no ``delays=`` spec,
        or a multistep method for a model with exact delays.
    FmuOverwriteError
        ``path`` exists and is not an FMU written by lpre_sym.
    CodegenWriteError
        ``path``'s directory cannot be written (no permission, a read-only or
        full disk); checked before the model is prepared, nothing is written.
    CompilerError
        No C compiler, or the sources failed to compile.

    Examples
    --------
    >>> import lpre_sym as ls, tempfile, os, zipfile
    >>> from lpre_sym import fmu
    >>> m = ls.Model("lag"); x = m.state("x", 0.0); u = m.input("u", 1.0); m.ode(x, u - x)
    >>> y = m.output("y", 2 * x)
    >>> out = fmu(m, os.path.join(tempfile.mkdtemp(), "lag.fmu"), kind="cs", h=0.01)
    >>> sorted(n for n in zipfile.ZipFile(out).namelist() if not n.startswith("sources/"))
    ['binaries/linux64/lag.so', 'modelDescription.xml']
    >>> me = fmu(m, os.path.join(tempfile.mkdtemp(), "lag_me.fmu"), kind="me")
    >>> 'providesDirectionalDerivative="true"' in zipfile.ZipFile(me).read("modelDescription.xml").decode()
    True
    """
    kind, meth, h = _checked_options(path, kind, method, h, f_max, newton_iters, name, delay_history, tau_max)
    check = check_mode(check, "fmu")
    path = Path(os.fspath(path))
    _check_target(path, overwrite)
    work = _work_dir(path)   # before any numerics: an unwritable directory fails at once
    try:
        m, exact = _prepare_model(model, kind, delays, f_max)
        if kind == "cs" and exact:
            _check_keeps_delays(m, meth)
        mid = _model_identifier(name or m.name)
        s = m.system()
        history_note = None
        if kind == "cs" and exact and delay_history is None:
            delay_history, history_note = choose_delay_history(s, integrator(meth), h, "dense" if tau_max else None,
                                                               what="fmu")
        plat, ext = _platform()
        cc = c_compiler()
        if kind == "me":
            _warn_unused_by_model_exchange(m, s, method)
        rows = _variables(m, s, kind)
        deps = _model_structure(s, kind, rows)
        fixed_p, rt_p = _delay_parameters(s, exact, tau_max)
        src = work / "sources"
        src.mkdir()
        checks = None
        if kind == "cs":
            model_c = _cs_model_sources(m, src, meth, h, exact, mid, newton_iters, delay_history, tau_max, check)
            checks = _state_checks(src, mid, meth, s, exact and delay_history == "dense")
            y_u = s.undelayed()[2]   # the outputs at initialization, under a constant past
            funs = [ca.Function(f"{mid}_fx_yinit", [s.x, s.z, s.u, s.p], [y_u], ["x", "z", "u", "p"], ["y"])]
        else:
            model_c, funs = [], _me_functions(s, mid)
        desc = _fmu_description_text(m, s, kind, meth, h, exact, delay_history, rt_p)
        desc += f" ({history_note})" if history_note else ""
        sizes = _write_wrapper_sources(src, mid, funs)
        c_files = model_c + [f"{mid}_fx.c", f"fmu_{mid}.c"]
        mname = meth.name if kind == "cs" else "none (model exchange)"
        guid = _guid(src, (kind, mname, h, sorted(fixed_p), sorted(rt_p.items())))
        (src / "lpre_fmu_config.h").write_text(_config_header(s, kind, rows, guid=guid, h=h, method=mname,
                                                                description=desc, fixed_p=fixed_p, sizes=sizes,
                                                                checks=checks))
        md = _model_description(m, s, kind, rows, guid=guid, method=mname, h=h, mid=mid, description=desc,
                                deps=deps, fixed_p=fixed_p, sources=c_files, rt_p=rt_p)
        binary = work / f"{mid}{ext}"
        _compile(cc, src, c_files, binary)
        _write_zip(path, overwrite, md, binary, f"binaries/{plat}/{mid}{ext}", src)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return str(path)


def fmu_cli(model, out, *, kind="cs", approx=None, method=None, h=1e-3, force=False,
            delay_history=None, tau_max=None) -> str:
    """What ``lpre-sym fmu MODEL --out FILE [--kind cs|me] [--approx SPEC] [--method M] [--h H] [--force]
    [--delay-history register|dense]`` does.

    ``approx`` None keeps exact delays in a co-simulation FMU; a model-exchange FMU of a model with
    delays needs ``--approx`` (``auto`` chooses for 50 Hz). ``method`` None: ``rk4`` for a
    co-simulation FMU; a model-exchange FMU uses none (giving one warns).
    """
    return fmu(model, out, kind=kind, method=method, h=h, delays=approx, overwrite=force,
               delay_history=delay_history, tau_max=tau_max)

