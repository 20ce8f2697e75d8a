"""Where a sweep's chunks run: in this process, on a ``concurrent.futures`` pool or on a Dask cluster.

Chunks are independent tasks and a chunk's result does not depend on where
it runs, so a chunk an executor lost with its worker (a killed process, a
broken process pool, a Dask worker that died with the scattered kernel) is
computed again: a broken process pool is replaced by a new one of the same
size (a pool the caller gave cannot be repaired: the new one is ours, and the
notes say so), a Dask cluster gets the kernel with each resubmitted task (the
scattered copy may have died with every worker that held it), and only the
lost chunks are resubmitted, for at most :data:`MAX_RETRY_ROUNDS` rounds.
A chunk whose task raised an ordinary exception is not resubmitted (it would
raise again): it is reported as that failure. What is still lost after the
last round is reported as data, never as a silent failure of its points.
"""

from __future__ import annotations

import os
import sys
from concurrent.futures import CancelledError
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple

from ..errors import ArgumentTypeError
from .sweep_kernel import _run_chunk

__all__ = ["MAX_RETRY_ROUNDS", "WORKER_WAIT"]

#: Rounds of resubmission of the chunks lost with a worker, after the first submission.
MAX_RETRY_ROUNDS = 3

#: Seconds a retry round waits for a Dask cluster to have a worker again (its nannies restart the dead ones).
WORKER_WAIT = 60.0

# how a chunk failed: lost with a worker (resubmitted), running on a worker that died (resubmitted last), lost
# otherwise (a shut-down pool), or its task raised
_RETRY, _SUSPECT, _LOST, _RAISED = "retry", "suspect", "lost", "raised"


@dataclass
class Dispatched:
    """What the executor made of the chunks.

    ``parts[i]`` is chunk i's result (True when it went to the caller's ``sink``), None where it was not
    computed; ``lost``
    maps a chunk the executor lost (after the retries) and ``raised`` a chunk
    whose task raised, to one line saying why; ``notes`` tells the caller
    about the retries, ``rounds`` how many there were.
    """

    parts: List[Optional[dict]]
    lost: Dict[int, str] = field(default_factory=dict)
    raised: Dict[int, str] = field(default_factory=dict)
    notes: List[str] = field(default_factory=list)
    rounds: int = 0


def _is_dask_client(ex) -> bool:
    mod = type(ex).__module__ or ""
    return mod.split(".")[0] == "distributed" and hasattr(ex, "scatter") and hasattr(ex, "gather")


def _progress_bar(progress, total, *, long: bool, desc: str):
    show = bool(progress) if progress is not None else (long and hasattr(sys.stderr, "isatty")
                                                         and sys.stderr.isatty())
    if not show:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is an optional extra
        if progress:
            raise ImportError("progress=True needs tqdm: pip install 'lpre_sym[progress]'") from None
        return None
    return tqdm(total=total, desc=desc, unit="pt", file=sys.stderr, leave=False)


def _lost(exc: BaseException) -> str:
    """One line for an executor's failure: its type and first line."""
    text = (str(exc).strip().splitlines() or [""])[0]
    text = text if len(text) <= 160 else text[:157] + "..."
    return f"{type(exc).__name__}" + (f": {text}" if text else "")


def _pool_kind(exc: BaseException) -> str:
    """A ``concurrent.futures`` task's failure: a dead worker broke the pool, the pool was lost, or it raised."""
    from concurrent.futures import BrokenExecutor
    from concurrent.futures.process import BrokenProcessPool
    if isinstance(exc, BrokenProcessPool):
        return _RETRY
    return _LOST if isinstance(exc, (BrokenExecutor, CancelledError)) else _RAISED


def _dask_kind(exc: BaseException) -> str:
    """A Dask task's failure: its worker died while running it (a suspect), another of the cluster's own
    (lost data, a closed comm, a cancelled task), or the task raised."""
    mod = type(exc).__module__ or ""
    if type(exc).__name__ == "KilledWorker":
        return _SUSPECT
    if mod.split(".")[0] == "distributed" or isinstance(exc, (CancelledError, OSError, TimeoutError)):
        return _RETRY
    return _RAISED


def _keeper(sink: Optional[Callable[[int, dict], None]]) -> Callable[[int, dict], Any]:
    """What a round keeps of chunk i's result r: r itself, or True once ``sink(i, r)`` took it (the caller's
    preallocated arrays), so that no round holds more than one chunk's result at a time."""
    if sink is None:
        return lambda i, r: r

    def keep(i, r):
        sink(i, r)
        return True
    return keep


def _dispatch(kernel, chunks, scale, executor, bar, sink=None) -> Dispatched:
    """Run the chunks here or on ``executor``, resubmitting those lost with a worker.

    With ``sink``, each chunk's result is handed to ``sink(i, result)`` as soon as it arrives and not kept
    (``parts[i]`` is then True): the caller fills its result arrays in place, chunk by chunk.
    """
    keep = _keeper(sink)
    if executor is None:
        out: List[Optional[Any]] = []
        for i, c in enumerate(chunks):
            out.append(keep(i, _run_chunk(kernel, c, scale)))
            if bar is not None:
                bar.update(len(c))
        return Dispatched(out)
    remote = kernel.single_threaded()  # the executor provides the parallelism
    if _is_dask_client(executor):
        return _rounds(chunks, lambda todo, retry: _dask_round(executor, remote, chunks, todo, scale, bar, retry,
                                                               keep), None)
    if not hasattr(executor, "submit"):
        raise ArgumentTypeError(f"executor= must be a concurrent.futures executor or a dask.distributed.Client, "
                                f"got {type(executor).__name__}")
    pools = _Pools(executor)
    try:
        return _rounds(chunks, lambda todo, retry: _pool_round(pools, remote, chunks, todo, scale, bar, keep),
                       pools)
    finally:
        pools.close()


class _Pools:
    """The pool of a round: the caller's, then a new ``ProcessPoolExecutor`` of ours after each break."""

    def __init__(self, given):
        self.given, self.current, self.own = given, given, None
        self.made = 0

    def renew(self) -> None:
        from concurrent.futures import ProcessPoolExecutor
        self.close()
        kw: Dict[str, Any] = {}
        if isinstance(self.given, ProcessPoolExecutor):   # the caller's start method and initializer too
            kw = dict(mp_context=getattr(self.given, "_mp_context", None),
                      initializer=getattr(self.given, "_initializer", None),
                      initargs=getattr(self.given, "_initargs", ()))
        self.own = self.current = ProcessPoolExecutor(max_workers=self.size, **kw)
        self.made += 1

    @property
    def size(self) -> int:
        n = getattr(self.given, "_max_workers", None)
        return int(n) if isinstance(n, int) and n > 0 else (os.cpu_count() or 1)

    def close(self) -> None:
        if self.own is not None:
            self.own.shutdown(wait=True, cancel_futures=True)
            self.own = None


def _rounds(chunks, run_round: Callable, pools: Optional[_Pools]) -> Dispatched:
    """Submit the chunks, then the ones lost with a worker again, at most :data:`MAX_RETRY_ROUNDS` times.

    A retry round runs in two phases: first the chunks lost beside a dying one, then the suspects (the
    chunks that can have killed the worker), so that a chunk that kills every worker it runs on does not
    take the others with it again. A broken pool is replaced before each round.
    """
    out = Dispatched([None] * len(chunks))
    phases = [list(range(len(chunks)))]
    retried: Dict[int, str] = {}
    rounds = 0
    while phases:
        got, failed = run_round(phases, rounds > 0)
        for i, r in got.items():
            out.parts[i] = r
        order = [i for ph in phases for i in ph]
        again = [i for i in order if i in failed and failed[i][0] in (_RETRY, _SUSPECT)]
        for i, (kind, why) in failed.items():
            if kind == _RAISED:
                out.raised[i] = why
            elif kind == _LOST or rounds == MAX_RETRY_ROUNDS:
                out.lost[i] = why
        if not again or rounds == MAX_RETRY_ROUNDS:
            break
        for i in again:
            retried.setdefault(i, failed[i][1])
        rounds += 1
        if pools is not None:
            pools.renew()
        suspects = {i for i in again if failed[i][0] == _SUSPECT}
        phases = [ph for ph in ([i for i in again if i not in suspects], [i for i in again if i in suspects]) if ph]
    out.rounds = rounds
    if retried:
        out.notes.append(_retry_note(retried, rounds, out, pools))
    return out


def _retry_note(retried: Dict[int, str], rounds: int, out: Dispatched, pools: Optional[_Pools]) -> str:
    """'k chunk(s) lost with a worker (why) were resubmitted in r retry round(s) …; j of them recomputed'."""
    recovered = sum(1 for i in retried if out.parts[i] is not None)
    still = sum(1 for i in retried if i in out.lost)
    text = (f"{len(retried)} chunk(s) lost with a worker ({retried[min(retried)]}) were resubmitted in {rounds} "
            "retry round(s)")
    if pools is None:
        text += ", the kernel passed with each task"
    else:   # the first break is the given executor's: a broken pool refuses every new task
        text += (f" on {pools.made} new ProcessPoolExecutor(max_workers={pools.size}) made by the sweep and shut "
                 "down after it (the executor given broke and cannot be used again: make a new one for further "
                 "work)")
    text += f"; {recovered} of them recomputed"
    if still:
        text += f", {still} still lost after the last round (MAX_RETRY_ROUNDS = {MAX_RETRY_ROUNDS})"
    return text


_Failures = Dict[int, Tuple[str, str]]


def _pool_round(pools: _Pools, remote, chunks, phases, scale, bar, keep) -> Tuple[Dict[int, Any], _Failures]:
    """One round on a ``concurrent.futures`` executor, phase after phase: ({chunk: what ``keep`` kept of its
    result}, {chunk: (kind, why)}). A future is dropped once read, so that it does not hold its result."""
    from concurrent.futures import as_completed
    got: Dict[int, Any] = {}
    failed: _Failures = {}
    for todo in phases:
        futs = {}
        for n, i in enumerate(todo):
            try:
                futs[pools.current.submit(_run_chunk, remote, chunks[i], scale)] = i
            except RuntimeError as exc:  # a broken or shut-down pool refuses new tasks
                kind = _RETRY if _pool_kind(exc) == _RETRY else _LOST
                failed.update({j: (kind, _lost(exc)) for j in todo[n:]})
                break
        submitted = list(futs.values())
        for f in as_completed(list(futs)):
            i = futs.pop(f)
            try:
                r = f.result()
            except (KeyboardInterrupt, SystemExit):
                raise
            except BaseException as exc:  # the executor's own, or the task's: kept as data
                failed[i] = (_pool_kind(exc), _lost(exc))
                continue
            finally:
                del f
            got[i] = keep(i, r)
            del r
            if bar is not None:
                bar.update(len(chunks[i]))
        # a pool hands out its tasks in order: only the first ones lost (running, or queued for a worker; a few
        # more, whose results were unread when it broke) can have killed a worker
        broken = [i for i in submitted if i in failed and failed[i][0] == _RETRY]
        failed.update({i: (_SUSPECT, failed[i][1]) for i in broken[:2 * pools.size + 1]})
    return got, failed


def _dask_round(client, remote, chunks, phases, scale, bar, retry, keep) -> Tuple[Dict[int, Any], _Failures]:
    """One round on a Dask cluster, phase after phase. The first round scatters the kernel to every worker
    (once); a retry round passes it with each task, since the workers that held it may all have died and a
    scattered copy cannot be made again: each resubmitted task then runs wherever a worker is."""
    from distributed import as_completed as dask_completed
    got: Dict[int, Any] = {}
    failed: _Failures = {}
    for todo in phases:
        try:
            if retry:   # tasks on a cluster without workers would wait for ever
                client.wait_for_workers(1, timeout=WORKER_WAIT)
            kf = remote if retry else client.scatter(remote, broadcast=True, hash=False)
            futs = [client.submit(_run_chunk, kf, chunks[i], scale, pure=False) for i in todo]
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # no worker to take the tasks
            failed.update({i: (_LOST, _lost(exc)) for i in todo})
            continue
        where = {f.key: i for f, i in zip(futs, todo)}
        try:
            # each result is fetched as soon as it is ready: a worker that dies later takes nothing with it
            for f in dask_completed(futs):
                i = where[f.key]
                try:
                    r = f.result()
                except (KeyboardInterrupt, SystemExit):
                    raise
                except BaseException as exc:  # the cluster's own, whatever its library: kept as data
                    failed[i] = (_dask_kind(exc), _lost(exc))
                    continue
                got[i] = keep(i, r)
                del r
                try:   # read: the workers need not hold it any longer (their memory: a chunk at a time too)
                    f.release()
                except Exception:  # noqa: BLE001 - a cluster that cannot release it keeps it until the round ends
                    pass
                if bar is not None:
                    bar.update(len(chunks[i]))
        except BaseException:
            client.cancel(futs)
            raise
    return got, failed
