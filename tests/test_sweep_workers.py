"""Sweeps that survive their workers, and SweepResult files that fail cleanly.

Workers are killed for real (SIGKILL: no cleanup, as the OOM killer does) by the chunk function itself,
which is the most deterministic way: the test replaces ``lpre_sym.run.executors._run_chunk`` (the
function every executor is handed) by :func:`_killing_chunk`, which reads a small JSON spec from the
file named by ``$LPRE_TEST_SWEEP_KILLS``. A chunk holding the spec's trigger point kills its own
process as long as a kill ticket is left; a kill takes one ticket (a file created with ``O_EXCL``,
atomic across processes), so the test decides which chunk kills and how many times, whatever the
scheduling. A thread killing a worker pid from outside would race the sweep (it may end first, or
the kill may land between chunks). Process pools fork (the workers see the replaced function);
Dask workers unpickle it from this module (``PYTHONPATH`` holds ``tests/``).

The reference is the same sweep run here, with no executor: points, statuses, steady states and
eigenvalues must be bitwise equal. 20,000 points in chunks of 200 (100 chunks): enough that one
death loses dozens of chunks in flight or queued, short enough for a test (the serial sweep takes
a fraction of a second; a Dask worker's restart by its nanny takes seconds, so the Dask tests cost
a few restarts each).
"""

import errno
import json
import os
import re
import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest

import lpre_sym as ls
import lpre_sym.run.executors as executors
from lpre_sym.errors import ExecutorError, OutputExistsError, OutputWriteError, SpecError
from lpre_sym.results.sweep import SweepResult
from tests.shared import mount_tmpfs, unmount, assert_clean as _clean, relax

ROOT = Path(__file__).resolve().parents[1]
KILLS = "LPRE_TEST_SWEEP_KILLS"
KS = np.linspace(1.0, 9.0, 20_000)
CHUNK = 200
TRIGGER = float(KS[10_000])   # the first point of chunk 50
_real_run_chunk = executors._run_chunk


def _take(d: str, n: int) -> bool:
    """Take one of n tickets in directory d (atomically); False when none is left."""
    for t in range(n):
        try:
            os.close(os.open(os.path.join(d, f"ticket{t}"), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            return True
        except FileExistsError:
            continue
    return False


def _killing_chunk(k, Q, scale=None, W0=None):
    """The sweep's chunk function, but a chunk holding the trigger point SIGKILLs its worker while kill
    tickets are left ("kill"), or raises an ordinary exception and counts its attempts ("raise")."""
    path = os.environ.get(KILLS)
    if path and os.path.exists(path):
        with open(path) as f:
            spec = json.load(f)
        if os.getpid() != spec["parent"] and np.any(np.asarray(Q)[:, 0] == spec["trigger"]):
            if spec["mode"] == "raise":
                os.close(tempfile.mkstemp(dir=spec["dir"], prefix="attempt")[0])
                raise ValueError("broken on purpose")
            if _take(spec["dir"], spec["kills"]):
                os.kill(os.getpid(), signal.SIGKILL)
    return _real_run_chunk(k, Q, scale, W0)


class _Kills:
    """The spec file the workers read, and the tickets taken."""

    def __init__(self, root: Path):
        self.spec = root / "spec.json"
        self.dir = root / "tickets"
        self.dir.mkdir(parents=True, exist_ok=True)

    def arm(self, kills=1, mode="kill", trigger=TRIGGER):
        for f in self.dir.iterdir():
            f.unlink()
        self.spec.write_text(json.dumps(dict(parent=os.getpid(), trigger=trigger, kills=kills, mode=mode,
                                             dir=str(self.dir))))

    def disarm(self):
        if self.spec.exists():
            self.spec.unlink()

    @property
    def taken(self) -> int:
        return len(list(self.dir.iterdir()))


@pytest.fixture(scope="module")
def serial():
    return ls.sweep(relax(), {"k": KS}, chunk_size=CHUNK)


@pytest.fixture
def kills(tmp_path, monkeypatch):
    k = _Kills(tmp_path)
    monkeypatch.setenv(KILLS, str(k.spec))
    monkeypatch.setattr(executors, "_run_chunk", _killing_chunk)
    yield k
    k.disarm()


def _same(sw, ref):
    """Bitwise the serial sweep."""
    for key in ("points", "status", "converged", "steady", "eigenvalues", "stable", "verdict", "residual",
                "iterations"):
        np.testing.assert_array_equal(getattr(sw, key), getattr(ref, key), err_msg=key)


def _partial(sw, ref, *codes):
    """Computed points as the serial sweep; the others never computed (``codes``), never read as failed steady
    states, stable or unstable; the trigger's chunk among them."""
    done = sw.status == 0
    assert np.isin(sw.status[~done], codes).all(), np.unique(sw.status)
    assert not done[KS == TRIGGER].any() and done.sum() > 0
    for key in ("steady", "eigenvalues", "status", "residual", "iterations"):
        np.testing.assert_array_equal(getattr(sw, key)[done], getattr(ref, key)[done], err_msg=key)
    assert (sw.verdict[~done] == "failed").all() and not sw.stable[~done].any() and not sw.converged[~done].any()
    assert np.isnan(sw.eigenvalues[~done]).all() and np.isnan(sw.steady[~done]).all()
    assert "never computed" in sw.reason(int(np.flatnonzero(~done)[0]))
    assert f"{int((~done).sum())} never computed" in repr(sw) and "0 failed" in repr(sw)


def _retries(sw) -> str:
    """'k chunk(s) … resubmitted in r retry round(s) …; j of them recomputed' without the executor's message."""
    if not sw.notes:
        return "nothing lost"
    note = sw.notes[0]
    tail = note[note.rindex(" were resubmitted"):]
    return note[:note.index(" lost with")] + re.sub(r" \(the executor given broke[^)]*\)", "", tail)


def _pool(n=2):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    # fork: the workers see the replaced chunk function without importing this module
    return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("fork"))


# -- process pools ------------------------------------------------------------------------------------------

def test_process_pool_worker_killed_once_is_recomputed(kills, serial):
    from concurrent.futures.process import BrokenProcessPool
    kills.arm(kills=1)
    with _pool() as ex:
        sw = ls.sweep(relax(), {"k": KS}, executor=ex, chunk_size=CHUNK)
        with pytest.raises(BrokenProcessPool):   # the kill was real: the pool given is broken for good
            ex.submit(int, 1).result()
    assert kills.taken == 1
    _same(sw, serial)
    print(f"\nprocess pool, 1 SIGKILL: {_retries(sw)}; {sw!r}")
    notes = " ".join(sw.notes)
    assert len(sw.notes) == 1 and "BrokenProcessPool" in notes and "resubmitted in 1 retry round(s)" in notes
    assert "1 new ProcessPoolExecutor(max_workers=2) made by the sweep" in notes, notes
    assert "the executor given broke" in notes and "make a new one" in notes


def test_process_pool_worker_killed_every_time_exhausts_the_retries(kills, serial):
    kills.arm(kills=1000)
    with _pool() as ex:
        with pytest.raises(ExecutorError) as ei:
            ls.sweep(relax(), {"k": KS}, executor=ex, chunk_size=CHUNK)
    # the trigger's chunk ran once in the first submission and once in each retry round, and killed each time
    assert kills.taken == 1 + executors.MAX_RETRY_ROUNDS
    _clean(ei.value, "relax", "BrokenProcessPool", f"after {executors.MAX_RETRY_ROUNDS} retry round(s)",
           "ExecutorError.partial", "on_error='mask'", "status 7")
    _partial(ei.value.partial, serial, 7)
    # the chunks lost beside the dying one are resubmitted before it: it takes at most a pool's load with it
    assert (ei.value.partial.status == 7).sum() <= 5 * CHUNK
    kills.arm(kills=1000)
    with _pool() as ex:
        sw = ls.sweep(relax(), {"k": KS}, executor=ex, chunk_size=CHUNK, on_error="mask")
    _partial(sw, serial, 7)


def test_a_task_that_raises_is_not_resubmitted(kills, serial):
    kills.arm(mode="raise")
    with _pool() as ex:
        sw = ls.sweep(relax(), {"k": KS}, executor=ex, chunk_size=CHUNK, on_error="mask")
        assert kills.taken == 1      # one attempt: an ordinary exception would come again
        _partial(sw, serial, 8)
        assert (sw.status == 8).sum() == CHUNK
        assert "chunk raised an error" in sw.reason(10_000) and "ValueError: broken on purpose" in " ".join(sw.notes)
        assert "retry round" not in " ".join(sw.notes)
        with pytest.raises(ExecutorError) as ei:
            ls.sweep(relax(), {"k": KS}, executor=ex, chunk_size=CHUNK)
    _clean(ei.value, "relax", "the task raised on 1 of 100 chunk(s)", "broken on purpose", "not resubmitted",
           "status 8")


# -- Dask -----------------------------------------------------------------------------------------------------

def _cluster(tmp, allowed_failures):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed "
                                                            "(pip install 'lpre_sym[dask]')")
    import dask
    k = _Kills(tmp)
    env = {KILLS: str(k.spec), "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT)])}
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures}):
        try:
            cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                               dashboard_address=":0", silence_logs=50, env=env)
        except Exception as exc:  # pragma: no cover - depends on the machine
            pytest.skip(f"a dask LocalCluster cannot start here: {exc}")
    return cluster, distributed.Client(cluster), k


@pytest.fixture(scope="module")
def strict_dask(tmp_path_factory):
    """Two worker processes; a task whose worker dies fails at once (KilledWorker), for the sweep to retry."""
    cluster, client, k = _cluster(tmp_path_factory.mktemp("dask0"), 0)
    try:
        yield client, k
    finally:
        k.disarm()
        client.close()
        cluster.close()


def _pids(client):
    return set(client.run(os.getpid).values())


def test_dask_worker_killed_once_is_recomputed(strict_dask, serial, monkeypatch):
    client, k = strict_dask
    monkeypatch.setattr(executors, "_run_chunk", _killing_chunk)
    client.wait_for_workers(2, timeout=60)
    before = _pids(client)
    k.arm(kills=1)
    sw = ls.sweep(relax(), {"k": KS}, executor=client, chunk_size=CHUNK)
    assert k.taken == 1
    client.wait_for_workers(2, timeout=60)
    assert len(before - _pids(client)) == 1   # one worker process died and was replaced
    _same(sw, serial)
    print(f"\ndask, 1 SIGKILL: {_retries(sw)}; {sw!r}")
    notes = " ".join(sw.notes)
    assert "KilledWorker" in notes and "resubmitted in 1 retry round(s)" in notes, notes
    assert "the kernel passed with each task" in notes


def test_dask_worker_killed_every_time_exhausts_the_retries(strict_dask, serial, monkeypatch):
    client, k = strict_dask
    monkeypatch.setattr(executors, "_run_chunk", _killing_chunk)
    monkeypatch.setattr(executors, "MAX_RETRY_ROUNDS", 1)   # each round costs a worker's restart
    client.wait_for_workers(2, timeout=60)
    k.arm(kills=1000)
    with pytest.raises(ExecutorError) as ei:
        ls.sweep(relax(), {"k": KS}, executor=client, chunk_size=CHUNK)
    _clean(ei.value, "relax", "KilledWorker", "after 1 retry round(s)", "ExecutorError.partial")
    _partial(ei.value.partial, serial, 7)


def test_dask_retry_gives_up_when_no_worker_comes_back(strict_dask, serial, monkeypatch):
    client, k = strict_dask
    monkeypatch.setattr(executors, "_run_chunk", _killing_chunk)
    client.wait_for_workers(2, timeout=60)

    def none_came(self, n_workers, timeout=None):
        raise TimeoutError(f"Only 0/{n_workers} workers arrived after {timeout}")

    monkeypatch.setattr(type(client), "wait_for_workers", none_came)   # as a cluster whose workers are gone
    k.arm(kills=1)
    with pytest.raises(ExecutorError) as ei:
        ls.sweep(relax(), {"k": KS}, executor=client, chunk_size=CHUNK)
    monkeypatch.undo()
    _clean(ei.value, "relax", "Only 0/1 workers arrived after 60", "ExecutorError.partial")
    _partial(ei.value.partial, serial, 7)


def test_dask_both_workers_killed_with_the_scattered_kernel(tmp_path, serial, monkeypatch):
    """Dask's default retries (allowed-failures 3): the trigger kills one worker, then the other, and the
    kernel scattered to both dies with them; every task waiting for it is cancelled and resubmitted."""
    cluster, client, k = _cluster(tmp_path, 3)
    try:
        monkeypatch.setattr(executors, "_run_chunk", _killing_chunk)
        client.wait_for_workers(2, timeout=60)
        k.arm(kills=2)
        sw = ls.sweep(relax(), {"k": KS}, executor=client, chunk_size=CHUNK)
        assert k.taken == 2
    finally:
        k.disarm()
        client.close()
        cluster.close()
    _same(sw, serial)
    assert "executor failed" not in " ".join(sw.notes)
    print(f"\ndask, both workers SIGKILLed: {_retries(sw)}; {sw!r}")


# -- SweepResult.load: every broken file is a SpecError naming it ------------------------------------------------

@pytest.fixture(scope="module")
def small():
    return ls.sweep(relax(), {"k": [1.0, 2.0, 3.0]})


def _load_fails(path, *culprits):
    with pytest.raises(SpecError) as ei:
        SweepResult.load(path)
    _clean(ei.value, repr(str(path)), *culprits)
    return ei.value


def test_load_missing_empty_directory(tmp_path):
    _load_fails(tmp_path / "nope.npz", "does not exist")
    _load_fails(tmp_path / "nope.json", "does not exist")
    (tmp_path / "empty.npz").write_bytes(b"")
    _load_fails(tmp_path / "empty.npz", "empty (0 bytes)")
    (tmp_path / "empty.json").write_text("")
    _load_fails(tmp_path / "empty.json", "empty (0 bytes)")
    (tmp_path / "dir.npz").mkdir()
    _load_fails(tmp_path / "dir.npz", "is a directory")
    with pytest.raises(ls.ArgumentTypeError, match="`path`"):
        SweepResult.load(3)


def test_load_truncated_or_damaged_npz(tmp_path, small):
    data = Path(small.save(tmp_path / "map.npz")).read_bytes()
    for n in (4, 30, len(data) // 3, len(data) // 2, len(data) - 10, len(data) - 1):
        p = tmp_path / f"cut{n}.npz"
        p.write_bytes(data[:n])
        _load_fails(p, "truncated or damaged")
    bad = bytearray(data)
    bad[len(bad) // 2: len(bad) // 2 + 64] = b"\xff" * 64   # inside an array: the zip's CRC no longer matches
    (tmp_path / "crc.npz").write_bytes(bytes(bad))
    _load_fails(tmp_path / "crc.npz", "truncated or damaged")


def test_load_files_of_another_format(tmp_path, small):
    js = Path(small.save(tmp_path / "map.json")).read_bytes()
    for name, content, what in [
        ("json_inside.npz", js, "JSON text"),
        ("image.npz", b"\x89PNG\r\n\x1a\n" + b"\0" * 100, "a PNG image"),
        ("text.npz", b"k,stable\n1,True\n", "holds text"),
        ("npz_inside.json", Path(small.save(tmp_path / "map.npz")).read_bytes(), "zip archive"),
        ("latin1.json", "{\"names\": \"\xe9\"}".encode("latin-1"), "not a .json file"),
        ("garbage.json", b"{\"names\": [1, 2,, 3]}", "not valid JSON"),
        ("list.json", b"[1, 2, 3]", "JSON list"),
        ("deep.json", b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        ("deep_field.json", b"{\"names\": " + b"[" * 100_000 + b"]" * 100_000 + b"}", "nested too deeply"),
        ("other.json", b"{\"a\": 1}", "lacks names"),
    ]:
        (tmp_path / name).write_bytes(content)
        _load_fails(tmp_path / name, what)
    np.save(tmp_path / "one.npy", np.arange(3.0))
    os.replace(tmp_path / "one.npy", tmp_path / "one.npz")
    _load_fails(tmp_path / "one.npz", "a single .npy array")
    np.savez(tmp_path / "pickled.npz", names=np.array([{"a": 1}], dtype=object))
    _load_fails(tmp_path / "pickled.npz", "pickled Python objects")


def _resaved(tmp_path, small, suffix, **change):
    """``small`` saved, then some fields replaced (None: removed)."""
    d = small.as_dict()
    if suffix == "json":
        d = json.loads(Path(small.save(tmp_path / "base.json", overwrite=True)).read_text())
    for k, v in change.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    p = tmp_path / f"changed.{suffix}"
    if suffix == "npz":
        np.savez(p, **d)
    else:
        p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize("suffix", ["npz", "json"])
@pytest.mark.parametrize("change, culprits", [
    (dict(points=[1.0, 2.0, 3.0]), ["'points'", "shape (3,)", "expected (3, 1)"]),
    (dict(points=[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]), ["'points'", "shape (3, 2)"]),
    (dict(steady=[[1.0], [1.0]]), ["'steady'", "shape (2, 1)", "expected (3, 1)"]),
    (dict(residual=[0.0, 0.0, 0.0, 0.0]), ["'residual'", "shape (4,)"]),
    (dict(status=[0, 0, 42]), ["'status'", "[42]"]),
    (dict(status=[0, 0, 2]), ["'converged' disagrees"]),
    (dict(f_max=[50.0, 60.0]), ["'f_max'", "shape (2,)"]),
    (dict(points=[["a"], ["b"], ["c"]]), ["'points'", "not an array of float64"]),
    (dict(names=[1]), ["'names'", "not a list of names"]),
    (dict(approx="{not json"), ["'approx'", "not valid JSON"]),
    (dict(units="[1, 2]"), ["'units'", "a dict of units"]),
    (dict(steady_names=None), ["lacks steady_names"]),
    (dict(**{"axis:k": [1.0, 2.0]}), ["'axis:k'", "grid of 2 points, not 3"]),
])
def test_load_fields_of_the_wrong_kind_or_shape(tmp_path, small, suffix, change, culprits):
    if suffix == "npz":
        change = {k: (None if v is None else np.asarray(v)) for k, v in change.items()}
    _load_fails(_resaved(tmp_path, small, suffix, **change), *culprits)


def test_load_still_round_trips(tmp_path, small):
    for suffix in ("npz", "json"):
        back = SweepResult.load(small.save(tmp_path / f"ok.{suffix}"))
        for key in ("points", "eigenvalues", "status", "steady", "stable", "verdict", "margin"):
            np.testing.assert_array_equal(getattr(back, key), getattr(small, key), err_msg=key)


# -- SweepResult.save: the user's path, why, and nothing half-written ------------------------------------------------

def _save_fails(sw, path, *culprits, **kw):
    with pytest.raises(OutputWriteError) as ei:
        sw.save(path, **kw)
    _clean(ei.value, repr(str(path)), *culprits)
    assert isinstance(ei.value, OSError) and ".tmp" not in str(ei.value)
    return ei.value


def _leftovers(d: Path):
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


def test_save_into_a_missing_directory(tmp_path, small):
    for suffix in ("npz", "csv", "json"):
        e = _save_fails(small, tmp_path / "no" / f"map.{suffix}", "does not exist")
        assert e.errno == errno.ENOENT
    assert not (tmp_path / "no").exists()
    f = tmp_path / "a_file"
    f.write_text("x")
    _save_fails(small, f / "map.npz")


def test_save_into_a_read_only_directory(tmp_path, small):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        if os.access(d, os.W_OK):
            pytest.skip("running as root: permissions do not stop writes (the read-only tmpfs case covers it)")
        _save_fails(small, d / "map.npz", "not writable")
        assert list(d.iterdir()) == []
    finally:
        d.chmod(0o755)


class _FullDisk:
    """A file that takes half of what it is given, then reports a full disk (ENOSPC)."""

    def __init__(self, f):
        self._f = f

    def write(self, data):
        self._f.write(data[:max(1, len(data) // 2)])
        self._f.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()


@pytest.mark.parametrize("suffix", ["npz", "csv", "json"])
def test_save_on_a_full_disk_leaves_nothing_half_written(tmp_path, small, monkeypatch, suffix):
    real = os.fdopen
    new, old = tmp_path / f"new.{suffix}", tmp_path / f"old.{suffix}"
    old.write_bytes(b"the previous content")
    with monkeypatch.context() as mp:
        mp.setattr(os, "fdopen", lambda fd, *a, **k: _FullDisk(real(fd, *a, **k)))
        e = _save_fails(small, new, "full")
        assert e.errno == errno.ENOSPC
        _save_fails(small, old, "full", overwrite=True)
    assert not new.exists() and old.read_bytes() == b"the previous content"
    assert _leftovers(tmp_path) == []
    with pytest.raises(OutputExistsError):   # not a write failure: the file is there
        small.save(old)


def test_save_on_a_real_full_or_read_only_file_system(tmp_path, small):
    big = ls.sweep(relax(), {"k": KS[:3000]})
    full, ro = tmp_path / "full", tmp_path / "ro"
    mount_tmpfs(full, "size=16k,mode=0777")
    try:
        mount_tmpfs(ro, "size=64k,mode=0777,ro")
        try:
            e = _save_fails(big, full / "map.json", "full")
            assert e.errno == errno.ENOSPC and list(full.iterdir()) == []
            _save_fails(small, ro / "map.npz", "read-only")
        finally:
            unmount(ro)
    finally:
        unmount(full)
