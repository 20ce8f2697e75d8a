"""FMUs that their importer cannot crash: damaged FMU states, bad steps and calls out of the state machine.

Every FMU is driven through FMPy (``fmpy.fmi2.FMU2Slave`` / ``FMU2Model``) in a CHILD process, so that a
crash of the FMU fails the test (the child's signal is reported) instead of killing pytest. The child
returns, for each call, the FMI status and the messages the FMU logged for it.

References not from our code: the FMI 2.0 standard (v2.0.5, the state-machine tables of 3.2.3 and 4.2.4,
and 4.2.2: ``communicationStepSize`` "must be > 0.0"), and the 64-bit FNV-1a checksum computed here in
Python from its definition (offset basis 0xcbf29ce484222325, prime 0x100000001b3) to forge states whose
checksum matches, so that the range checks behind it are reached. A good state round-trips: the steps after
fmi2SetFMUstate give the values of the steps without it, to the bit.
"""

import ctypes
import json
import os
import re
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import casadi as ca
import pytest

import lpre_sym as ls
from lpre_sym.errors import CodegenWriteError

fmpy = pytest.importorskip("fmpy")
import fmpy.validation  # noqa: E402

from tests.test_fmu import dae_model  # noqa: E402 - an exact delay in a loop with an algebraic variable

ROOT = Path(__file__).resolve().parents[1]
H_ENGINE = 1e-4
H = 1e-3
HEAD = 96            # bytes of the serialized state's head (magic, version, sizes, checksum, GUID)
STEPS = 20           # steps taken before the state is saved


def _ab3_model(name="osc"):
    """A delay-free oscillator with an input, for the multistep method ab3."""
    m = ls.Model(name)
    x = m.state("x", 1.0)
    v = m.state("v", 0.0)
    u = m.input("u", 0.2)
    m.ode(x, v)
    m.ode(v, -4.0 * x - 0.3 * v + u)
    m.output("y", x + 0.5 * v)
    return m


def _blowup_model():
    """dx/dt = sqrt(u) - x: with the input set to -1 a step is NaN, and the FMU goes to its error state."""
    m = ls.Model("blowup")
    x = m.state("x", 0.0)
    u = m.input("u", 1.0)
    m.ode(x, ca.sqrt(u) - x)
    m.output("y", x)
    return m


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmu_faults")
    eng = ls.load_model("lpre_engine")
    return {
        "register": ls.fmu(eng, d / "eng_reg.fmu", kind="cs", h=H_ENGINE, delay_history="register"),
        "dense": ls.fmu(eng, d / "eng_dense.fmu", kind="cs", h=H_ENGINE),   # the default: dense
        "ab3": ls.fmu(_ab3_model(), d / "osc.fmu", kind="cs", method="ab3", h=H),
        "ab3_h2": ls.fmu(_ab3_model(), d / "osc_h2.fmu", kind="cs", method="ab3", h=2 * H),
        "dae": ls.fmu(dae_model(), d / "dae.fmu", kind="cs", h=H),
        "me": ls.fmu(dae_model("dae_me"), d / "dae_me.fmu", kind="me", delays="pade:2"),
        "blowup": ls.fmu(_blowup_model(), d / "blowup.fmu", kind="cs", method="euler", h=H),
    }


# ---------------------------------------------------------------------------------------------------------
# the child process
# ---------------------------------------------------------------------------------------------------------

def _in_child(scenario, *args, timeout=600):
    """Run ``scenario(*args)`` of this module in a fresh Python and return its JSON result; a crash (a
    signal) or an exception in the child fails the test with the child's stderr."""
    code = ("import json, sys\n"
            f"sys.path.insert(0, {str(ROOT)!r})\n"
            f"from tests.test_fmu_faults import {scenario} as run\n"
            "print('@@' + json.dumps(run(*json.loads(sys.argv[1]))))\n")
    r = subprocess.run([sys.executable, "-c", code, json.dumps([str(a) for a in args])], capture_output=True,
                       text=True, timeout=timeout, cwd=str(ROOT))
    if r.returncode < 0:
        import signal
        pytest.fail(f"the FMU crashed its importer ({signal.Signals(-r.returncode).name}): {r.stderr[-3000:]}")
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("@@")][-1][2:])


def _open(path, unzip, label, kind="cs"):
    """The FMU at ``path`` instantiated by FMPy: (instance, {name: vr}, log of (status, message))."""
    from fmpy.fmi2 import FMU2Model, FMU2Slave
    from tests.shared import fmpy_callbacks
    md = fmpy.read_model_description(path)
    unz = fmpy.extract(path, unzipdir=os.path.join(unzip, label))
    cls, mid = (FMU2Slave, md.coSimulation) if kind == "cs" else (FMU2Model, md.modelExchange)
    log = []
    s = cls(guid=md.guid, unzipDirectory=unz, modelIdentifier=mid.modelIdentifier, instanceName=label)
    cb = fmpy_callbacks(log)
    s.instantiate(callbacks=cb)
    s._faults_cb = cb   # the ctypes callbacks live as long as the instance
    return s, {v.name: v.valueReference for v in md.modelVariables}, log


def _call(log, fn, *args):
    """(FMI status, [messages logged by the call]) of ``fn(*args)``."""
    from fmpy.fmi1 import FMICallException
    n = len(log)
    try:
        fn(*args)
        status = 0
    except FMICallException as exc:
        status = exc.status
    return [status, [m for _, m in log[n:]]]


def _fnv1a(data: bytes) -> int:
    h = 0xcbf29ce484222325
    for b in data:
        h = ((h ^ b) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return h


def _forge(blob, patches):
    """``blob`` with ``patches`` ((offset in the state, struct format, value), ...) and its checksum fixed."""
    b = bytearray(blob)
    for off, fmt, val in patches:
        struct.pack_into(fmt, b, HEAD + off, val)
    struct.pack_into("<Q", b, 24, _fnv1a(bytes(b[HEAD:])))
    return bytes(b)


def _layout(path, mid, nv):
    """Offsets in an lprefmu_state (the payload of a serialized state) of the fields the tests damage, from
    the generated headers: the wrapper's phase after v[NV], t and t_start; the stepper's tail (its step
    count, t, t0 and the fields before them, counted back from the end, where the held inputs follow)."""
    z = zipfile.ZipFile(path)
    h = z.read(f"sources/{mid}.h").decode()
    cfg = z.read("sources/lpre_fmu_config.h").decode()

    def define(text, name):
        return int(re.search(rf"#define {name} (\d+)", text).group(1))
    U = mid.upper()
    nucol = define(h, f"{U}_NUCOL") * max(define(h, f"{U}_NU"), 1)
    return {"phase": 8 * max(nv, 1) + 16, "ucol": 8 * nucol, "nblk": define(cfg, "LPREFMU_NBLK"),
            "nhist": define(h, f"{U}_NHIST"), "dense": define(cfg, "LPREFMU_DENSE")}


def child_states(path, other, unzip, h):
    """A state saved after STEPS steps, then: the steps from it as reference; the good round trips (through
    serialization, and into a second instance); damaged serialized states (tail, head, GUID, size, another
    FMU's, and forged ones whose checksum matches); a damaged state in memory handed to fmi2SetFMUstate."""
    h = float(h)
    a, vr, log = _open(path, unzip, "a")
    out = {}
    mid = fmpy.read_model_description(path).coSimulation.modelIdentifier
    names = [v.name for v in fmpy.read_model_description(path).modelVariables]
    names_y = names   # every variable: the outputs, states, algebraic variables, inputs and parameters
    a.setupExperiment(startTime=0.0)
    a.enterInitializationMode()
    a.exitInitializationMode()
    a.doStep(0.0, STEPS * h)
    st = a.getFMUstate()
    blob = a.serializeFMUstate(st)
    a.doStep(STEPS * h, 30 * h)
    ref = a.getReal([vr[n] for n in names_y])
    out["head"] = [blob[:8].decode("latin-1"), list(struct.unpack_from("<IIQ", blob, 8)), len(blob)]
    lay = _layout(path, mid, len(names))
    L = len(blob) - HEAD
    tail = L - lay["ucol"]          # the stepper's instance ends here: ..., t, t0, steps
    out["readback"] = [struct.unpack_from("<q", blob, HEAD + tail - 8)[0],
                       struct.unpack_from("<d", blob, HEAD + tail - 24)[0],
                       struct.unpack_from("<i", blob, HEAD + lay["phase"])[0]]

    def again(state):
        a.setFMUstate(state)
        a.doStep(STEPS * h, 30 * h)
        return a.getReal([vr[n] for n in names_y]) == ref
    st2 = a.deSerializeFMUstate(blob)
    out["roundtrip_serialized"] = again(st2)
    out["roundtrip_memory"] = again(st)
    b, _, _ = _open(path, unzip, "b")   # another instance of the same FMU takes a's state pointer
    b.setupExperiment(startTime=0.0)
    b.enterInitializationMode()
    b.exitInitializationMode()
    b.setFMUstate(st)
    b.doStep(STEPS * h, 30 * h)
    out["other_instance"] = b.getReal([vr[n] for n in names_y]) == ref

    def deser(data):
        return _call(log, a.deSerializeFMUstate, data)
    flip = bytes(x ^ 0xFF for x in blob[-16:])
    out["tail"] = deser(blob[:-16] + flip)
    out["magic"] = deser(b"X" + blob[1:])
    out["version"] = deser(blob[:8] + struct.pack("<I", 1) + blob[12:])
    guid_at = 32 + 5
    out["guid"] = deser(blob[:guid_at] + bytes([blob[guid_at] ^ 1]) + blob[guid_at + 1:])
    out["short"] = deser(blob[:-8])
    out["long"] = deser(blob + b"\0" * 8)
    out["one_byte"] = deser(b"\0")
    c, _, _ = _open(other, unzip, "c")   # a state of another FMU
    c.setupExperiment(startTime=0.0)
    c.enterInitializationMode()
    c.exitInitializationMode()
    c.doStep(0.0, 2 * float(fmpy.read_model_description(other).defaultExperiment.stepSize))
    cst = c.getFMUstate()
    out["other_fmu"] = deser(c.serializeFMUstate(cst))
    out["other_fmu_pointer"] = _call(log, a.setFMUstate, cst)
    out["forged_phase"] = deser(_forge(blob, [(lay["phase"], "<i", 99)]))
    out["forged_steps"] = deser(_forge(blob, [(tail - 8, "<q", -1)]))
    out["forged_time"] = deser(_forge(blob, [(tail - 24, "<d", 12345.0)]))
    out["forged_tail"] = deser(_forge(blob, [(L - 64 + i, "<B", 0xFF) for i in range(64)]))
    if lay["nblk"]:   # ring heads: int head[NBLK], padded to 8 bytes, before t
        head0 = tail - 24 - (4 if lay["nblk"] % 2 else 0) - 4 * lay["nblk"]
        out["heads"] = list(struct.unpack_from(f"<{lay['nblk']}i", blob, HEAD + head0))
        out["forged_head"] = deser(_forge(blob, [(head0 + 4 * 4, "<i", 400)]))
        out["forged_head_neg"] = deser(_forge(blob, [(head0, "<i", -3)]))
        # the reported crash: a state with a ring head beyond its register, set, then a step
        a.setFMUstate(st)
        bad = a.getFMUstate()
        ctypes.memmove(bad.value + 8 + head0 + 16, struct.pack("<i", 400), 4)
        out["memory_head"] = _call(log, a.setFMUstate, bad)
        out["step_after"] = _call(log, a.doStep, STEPS * h, 30 * h)
        out["step_after_same"] = a.getReal([vr[n] for n in names_y]) == ref
    if lay["dense"]:  # long long count; int next_break; int head[1]; then t
        out["dense_fields"] = [struct.unpack_from("<q", blob, HEAD + tail - 40)[0],
                               struct.unpack_from("<i", blob, HEAD + tail - 32)[0]]
        out["forged_count"] = deser(_forge(blob, [(tail - 40, "<q", 0)]))
        out["forged_count_big"] = deser(_forge(blob, [(tail - 40, "<q", 10 ** 6)]))
        out["forged_break"] = deser(_forge(blob, [(tail - 32, "<i", -5)]))
    if not lay["nblk"] and not lay["dense"]:   # multistep: hist[NHIST] (count, starter steps, starts last), head[1]
        hist_end = tail - 32
        out["ms_counters"] = list(struct.unpack_from("<3d", blob, HEAD + hist_end - 24))
        out["forged_ms_count"] = deser(_forge(blob, [(hist_end - 24, "<d", 7.0)]))
        out["forged_ms_starts"] = deser(_forge(blob, [(hist_end - 8, "<d", 1e9)]))
    # a damaged state in memory (the tail of a fresh copy), and the instance still works after the refusals
    mem = a.getFMUstate()
    same = ctypes.string_at(mem.value + 8, L) == a.serializeFMUstate(mem)[HEAD:]
    ctypes.memset(mem.value + 8 + L - 64, 0xFF, 64)
    out["memory_layout"] = same
    out["memory_tail"] = _call(log, a.setFMUstate, mem)
    out["after_all"] = again(st2)
    a.freeFMUstate(st)
    return out


def child_cs_calls(path, blowup, unzip, h):
    """fmi2DoStep with bad steps and points, and the calls out of the co-simulation state machine."""
    h = float(h)
    s, vr, log = _open(path, unzip, "calls")
    u = [v.name for v in fmpy.read_model_description(path).modelVariables if v.causality == "input"][0]
    out = {"get_instantiated": _call(log, s.getReal, [0]),
           "step_instantiated": _call(log, s.doStep, 0.0, h)}
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    out["step_initmode"] = _call(log, s.doStep, 0.0, h)
    out["get_initmode"] = _call(log, s.getReal, [0])
    s.exitInitializationMode()
    for label, hc in (("inf", float("inf")), ("nan", float("nan")), ("zero", 0.0), ("negative", -h),
                      ("tiny", 1e-9), ("fraction", 1.5 * h), ("huge", 1e300)):
        out[f"step_{label}"] = _call(log, s.doStep, 0.0, hc)
    out["point_nan"] = _call(log, s.doStep, float("nan"), h)
    out["point_wrong"] = _call(log, s.doStep, 5 * h, h)
    out["time_after_refusals"] = s.getRealStatus(2)   # fmi2LastSuccessfulTime
    out["step_good"] = _call(log, s.doStep, 0.0, 2 * h)
    out["time_after_step"] = s.getRealStatus(2)
    fn = s.fmi2SetFMUstate
    out["set_null"] = _call(log, fn, s.component, None)
    out["get_null"] = _call(log, s.fmi2GetFMUstate, s.component, None)
    out["free_null"] = _call(log, s.fmi2FreeFMUstate, s.component, None)
    size = ctypes.c_size_t()
    out["size_null"] = _call(log, s.fmi2SerializedFMUstateSize, s.component, None, ctypes.byref(size))
    out["serialize_null"] = _call(log, s.fmi2SerializeFMUstate, s.component, None, ctypes.create_string_buffer(8), 8)
    s.terminate()
    out["step_terminated"] = _call(log, s.doStep, 2 * h, h)
    out["set_input_terminated"] = _call(log, s.setReal, [vr[u]], [0.1])
    out["get_terminated"] = _call(log, s.getReal, [0])
    s.reset()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    out["step_after_reset"] = _call(log, s.doStep, 0.0, h)
    # the error state: a step that overflows
    e, evr, elog = _open(blowup, unzip, "blowup")
    e.setupExperiment(startTime=0.0)
    e.enterInitializationMode()
    e.exitInitializationMode()
    e.setReal([evr["u"]], [-1.0])
    out["blowup_step"] = _call(elog, e.doStep, 0.0, 1e-3)
    out["error_step"] = _call(elog, e.doStep, 1e-3, 1e-3)
    out["error_set_input"] = _call(elog, e.setReal, [evr["u"]], [1.0])
    out["error_get"] = _call(elog, e.getReal, [evr["x"]])
    out["error_reset"] = _call(elog, e.reset)
    return out


def child_me_calls(path, unzip):
    """The calls out of the model-exchange state machine, fmi2SetTime with NaN and inf, and an ME state's
    round trip and damage."""
    s, vr, log = _open(path, unzip, "me", kind="me")
    nx = len(fmpy.read_model_description(path).derivatives)
    buf = (ctypes.c_double * nx)()
    out = {"der_instantiated": _call(log, s.getDerivatives, buf, nx),
           "states_instantiated": _call(log, s.getContinuousStates, buf, nx),
           "get_instantiated": _call(log, s.getReal, [0]),
           "settime_instantiated": _call(log, s.setTime, 0.0),
           "nominals_instantiated": _call(log, s.getNominalsOfContinuousStates, buf, nx),
           "ctmode_instantiated": _call(log, s.enterContinuousTimeMode)}
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    out["der_initmode"] = _call(log, s.getDerivatives, buf, nx)   # allowed (FMI 2.0, 3.2.3)
    out["get_initmode"] = _call(log, s.getReal, [0])
    s.exitInitializationMode()
    out["setstates_eventmode"] = _call(log, s.setContinuousStates, buf, nx)
    out["completed_eventmode"] = _call(log, s.completedIntegratorStep)
    s.enterContinuousTimeMode()
    out["settime_nan"] = _call(log, s.setTime, float("nan"))
    out["settime_inf"] = _call(log, s.setTime, float("inf"))
    out["settime_good"] = _call(log, s.setTime, 0.01)
    out["newdiscrete_ctmode"] = _call(log, s.newDiscreteStates)
    out["ctmode_ctmode"] = _call(log, s.enterContinuousTimeMode)
    out["set_null"] = _call(log, s.fmi2SetFMUstate, s.component, None)
    st = s.getFMUstate()
    blob = s.serializeFMUstate(st)
    s.getContinuousStates(buf, nx)
    x0 = list(buf)
    st2 = s.deSerializeFMUstate(blob)
    s.setContinuousStates((ctypes.c_double * nx)(*[v + 0.5 for v in x0]), nx)
    s.setFMUstate(st2)
    s.getContinuousStates(buf, nx)
    out["me_roundtrip"] = list(buf) == x0
    out["me_tail"] = _call(log, s.deSerializeFMUstate, blob[:-8] + bytes(8 * [0x55]))
    out["me_phase"] = _call(log, s.deSerializeFMUstate, _forge(blob, [(8 * len(vr) + 16, "<i", 4242)]))
    s.terminate()
    out["setstates_terminated"] = _call(log, s.setContinuousStates, buf, nx)
    out["eventmode_terminated"] = _call(log, s.enterEventMode)
    out["settime_terminated"] = _call(log, s.setTime, 1.0)
    out["der_terminated"] = _call(log, s.getDerivatives, buf, nx)   # allowed
    return out


# ---------------------------------------------------------------------------------------------------------
# the tests
# ---------------------------------------------------------------------------------------------------------

def _refused(res, *words):
    """An fmi2Error (3) with a logged message containing every word."""
    status, msgs = res
    assert status == 3, res
    assert msgs, f"no message logged for status {status}"
    text = " ".join(msgs)
    for w in words:
        assert w in text, (w, text)


@pytest.mark.parametrize("which, other", [("register", "ab3"), ("dense", "dae"), ("ab3", "ab3_h2"),
                                          ("dae", "register")])
def test_damaged_states_are_refused_and_good_ones_round_trip(fmus, tmp_path, which, other):
    h = H_ENGINE if which in ("register", "dense") else H
    r = _in_child("child_states", fmus[which], fmus[other], tmp_path, h)
    assert r["head"][0] == "lpreFMUs" and r["head"][1][:2] == [2, HEAD] and r["head"][1][2] == r["head"][2] - HEAD
    # the offsets the forgeries use are those of the state: its step count, its time, its phase (step mode)
    assert r["readback"][0] == STEPS and r["readback"][1] == pytest.approx(STEPS * h, rel=1e-12)
    assert r["readback"][2] == 3
    assert r["roundtrip_serialized"] and r["roundtrip_memory"] and r["other_instance"] and r["after_all"]
    _refused(r["tail"], "fmi2DeSerializeFMUstate", "checksum")
    _refused(r["magic"], "not that of an lpre_sym FMU state")
    _refused(r["version"], "another layout")
    _refused(r["guid"], "another FMU")
    for k in ("short", "long", "one_byte"):
        _refused(r[k], "bytes, not the")
    # another model's state: of another size, or (ab3 with another h) of the same size and another GUID
    _refused(r["other_fmu"], "not accepted")
    if which == "ab3":
        _refused(r["other_fmu"], "another FMU")
    _refused(r["other_fmu_pointer"], "fmi2SetFMUstate", "not an FMU state of this FMU")
    _refused(r["forged_phase"], "phase 99")
    _refused(r["forged_steps"], "step count -1")
    _refused(r["forged_time"], "12345")
    _refused(r["forged_tail"], "not accepted")
    assert r["memory_layout"]
    _refused(r["memory_tail"], "fmi2SetFMUstate", "not valid", "unchanged")
    if which == "register":
        assert all(0 <= v for v in r["heads"]) and any(v > 0 for v in r["heads"])
        _refused(r["forged_head"], "delay register 4 is 400")
        _refused(r["forged_head_neg"], "delay register 0 is -3")
        _refused(r["memory_head"], "fmi2SetFMUstate", "delay register 4 is 400")
        assert r["step_after"][0] == 0 and r["step_after_same"]   # the instance was left as it was
    if which == "dense":
        count, nbrk = r["dense_fields"]
        assert STEPS + 1 <= count <= STEPS + 1 + nbrk
        _refused(r["forged_count"], "dense history has 0 points")
        _refused(r["forged_count_big"], "dense history has 1000000 points")
        _refused(r["forged_break"], "next breaking point -5")
    if which == "ab3":
        assert r["ms_counters"] == [3.0, 2.0, 1.0]   # k valid points; the starter took 2 steps, started once
        _refused(r["forged_ms_count"], "7 valid points")
        _refused(r["forged_ms_starts"], "starter counters")


@pytest.mark.parametrize("which", ["register", "dense", "ab3", "dae"])
def test_bad_steps_and_calls_out_of_the_state_machine_cs(fmus, tmp_path, which):
    h = H_ENGINE if which in ("register", "dense") else H
    r = _in_child("child_cs_calls", fmus[which], fmus["blowup"], tmp_path, h)
    _refused(r["get_instantiated"], "fmi2GetReal", "fmi2EnterInitializationMode")
    _refused(r["step_instantiated"], "fmi2DoStep", "not in step mode")
    _refused(r["step_initmode"], "fmi2DoStep", "not in step mode")
    assert r["get_initmode"][0] == 0
    _refused(r["step_inf"], "not finite", "4.2.2")
    _refused(r["step_nan"], "not finite")
    _refused(r["step_zero"], "not positive", "4.2.2")
    _refused(r["step_negative"], "not positive")
    _refused(r["step_tiny"], "shorter than")
    _refused(r["step_fraction"], "not a multiple of")
    _refused(r["step_huge"], "2^53")
    _refused(r["point_nan"], "communication point nan")
    _refused(r["point_wrong"], "communication point")
    assert r["time_after_refusals"] == 0.0 and r["step_good"][0] == 0
    assert r["time_after_step"] == pytest.approx(2 * h, rel=1e-12)
    _refused(r["set_null"], "fmi2SetFMUstate", "NULL")
    _refused(r["get_null"], "fmi2GetFMUstate", "NULL")
    _refused(r["free_null"], "fmi2FreeFMUstate", "NULL")
    _refused(r["size_null"], "fmi2SerializedFMUstateSize", "NULL")
    _refused(r["serialize_null"], "fmi2SerializeFMUstate", "NULL")
    _refused(r["step_terminated"], "terminated", "fmi2Reset")
    _refused(r["set_input_terminated"], "fmi2Terminate")
    assert r["get_terminated"][0] == 0 and r["step_after_reset"][0] == 0
    _refused(r["blowup_step"], "fmi2DoStep")
    _refused(r["error_step"], "error state")
    _refused(r["error_set_input"], "after fmi2Terminate or an error")
    assert r["error_get"][0] == 0 and r["error_reset"][0] == 0   # debugging values; reset leaves the error


def test_bad_calls_out_of_the_state_machine_me(fmus, tmp_path):
    r = _in_child("child_me_calls", fmus["me"], tmp_path)
    _refused(r["der_instantiated"], "fmi2GetDerivatives", "before fmi2EnterInitializationMode", "3.2.3")
    _refused(r["states_instantiated"], "fmi2GetContinuousStates", "from initialization mode on")
    _refused(r["get_instantiated"], "fmi2GetReal")
    _refused(r["settime_instantiated"], "fmi2SetTime")
    _refused(r["ctmode_instantiated"], "fmi2EnterContinuousTimeMode", "in event mode")
    assert r["nominals_instantiated"][0] == 0    # allowed in every state
    assert r["der_initmode"][0] == 0 and r["get_initmode"][0] == 0
    _refused(r["setstates_eventmode"], "fmi2SetContinuousStates", "in continuous-time mode")
    _refused(r["completed_eventmode"], "fmi2CompletedIntegratorStep")
    _refused(r["settime_nan"], "fmi2SetTime", "not finite")
    _refused(r["settime_inf"], "fmi2SetTime", "not finite")
    assert r["settime_good"][0] == 0
    _refused(r["newdiscrete_ctmode"], "fmi2NewDiscreteStates", "in event mode")
    _refused(r["ctmode_ctmode"], "fmi2EnterContinuousTimeMode")
    _refused(r["set_null"], "fmi2SetFMUstate", "NULL")
    assert r["me_roundtrip"]
    _refused(r["me_tail"], "checksum")
    _refused(r["me_phase"], "phase 4242")
    _refused(r["setstates_terminated"], "after fmi2Terminate")
    _refused(r["eventmode_terminated"], "after fmi2Terminate")
    _refused(r["settime_terminated"], "after fmi2Terminate")
    assert r["der_terminated"][0] == 0


def test_every_fmu_still_validates_and_simulates(fmus):
    for key, p in fmus.items():
        assert fmpy.validation.validate_fmu(p) == [], key
    r = fmpy.simulate_fmu(fmus["ab3"], stop_time=0.05, output_interval=H, output=["x"])
    ref = ls.simulate(_ab3_model(), 0.05, method="ab3", h=H)["x"]
    assert list(r["x"]) == pytest.approx(list(ref), rel=1e-9)


def _read_only_case(directory):
    """ls.fmu into a directory without write permission: the house error, naming the path."""
    m = ls.Model("lag")
    x = m.state("x", 0.0)
    m.ode(x, 1.0 - x)
    target = os.path.join(directory, "lag.fmu")
    writable = os.access(directory, os.W_OK)
    try:
        ls.fmu(m, target, h=0.01)
    except CodegenWriteError as exc:
        return {"type": type(exc).__name__, "msg": str(exc), "oserror": isinstance(exc, OSError),
                "writable": writable, "files": os.listdir(directory)}
    return {"type": None, "writable": writable}


def _without_dac_override():
    """In the child, before exec: drop the capabilities by which root writes where permissions forbid
    (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER) from its bounding set, so that it runs as a root
    that respects permissions (Linux prctl PR_CAPBSET_DROP)."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2, 3):
        if libc.prctl(24, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def test_read_only_directory_is_a_house_error(tmp_path):
    # Root writes into a directory without write permission, so as root the case runs in a child whose
    # capabilities to override permissions are dropped (skipped where that cannot be done); os.access
    # tells in the child whether the directory is really not writable (some file systems ignore modes).
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.geteuid() == 0:
            if not sys.platform.startswith("linux"):
                pytest.skip("running as root, and capabilities can be dropped only on Linux here")
            code = (f"import json, sys\nsys.path.insert(0, {str(ROOT)!r})\n"
                    "from tests.test_fmu_faults import _read_only_case\n"
                    f"print('@@' + json.dumps(_read_only_case({str(ro)!r})))\n")
            try:
                r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                                   preexec_fn=_without_dac_override, cwd=str(ROOT))
            except (OSError, subprocess.SubprocessError) as exc:
                pytest.skip(f"running as root, and the capabilities could not be dropped: {exc}")
            assert r.returncode == 0, r.stderr[-3000:]
            res = json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("@@")][-1][2:])
        else:
            res = _read_only_case(str(ro))
        if res["writable"]:
            pytest.skip("this file system ignores the directory's permissions")
        assert res["type"] == "CodegenWriteError" and res["oserror"], res
        assert str(ro / "lag.fmu") in res["msg"] and "not writable" in res["msg"], res["msg"]
        assert "choose another file" in res["msg"] and res["files"] == []
    finally:
        ro.chmod(0o755)
