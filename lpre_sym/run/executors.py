"""Where a sweep's chunks run: in this process, on a ``concurrent.futures`` pool or on a Dask cluster.

Chunks are independent tasks and a chunk's result does not depend on where
it runs. A lost chunk (a dead worker, a cancelled task) is reported as data,
never as a silent failure of its points.
"""

from __future__ import annotations

import sys

from ..errors import ArgumentTypeError
from .sweep_kernel import _run_chunk

__all__ = []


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


def _collect(futs, result):
    """Each future's value, or None and the failure (a dead worker, a lost or cancelled task)."""
    out, errors = [], {}
    for i, f in enumerate(futs):
        try:
            out.append(result(f))
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # the executor's own, whatever its library: kept as data
            out.append(None)
            errors[i] = _lost(exc)
    return out, errors


def _dispatch(kernel, chunks, scale, executor, bar):
    """The chunks' results, None for a chunk the executor lost, and {chunk index: why}."""
    if executor is None:
        out = []
        for c in chunks:
            out.append(_run_chunk(kernel, c, scale))
            if bar is not None:
                bar.update(len(c))
        return out, {}
    remote = kernel.single_threaded()  # the executor provides the parallelism
    if _is_dask_client(executor):
        from distributed import as_completed as dask_completed
        try:
            kf = executor.scatter(remote, broadcast=True)
            futs = [executor.submit(_run_chunk, kf, c, scale, pure=False) for c in chunks]
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # no worker to take the tasks
            return [None] * len(chunks), {i: _lost(exc) for i in range(len(chunks))}
        # each result is fetched as soon as it is ready: a worker that dies later takes nothing with it
        where = {f.key: i for i, f in enumerate(futs)}
        out, errors = [None] * len(futs), {}
        for f in dask_completed(futs):
            i = where[f.key]
            got, err = _collect([f], lambda g: g.result())
            out[i] = got[0]
            if err:
                errors[i] = err[0]
            if bar is not None:
                bar.update(len(chunks[i]))
        return out, errors
    if not hasattr(executor, "submit"):
        raise ArgumentTypeError(f"executor= must be a concurrent.futures executor or a dask.distributed.Client, "
                        f"got {type(executor).__name__}")
    from concurrent.futures import as_completed
    futs, refused = [], {}
    for i, c in enumerate(chunks):
        try:
            futs.append(executor.submit(_run_chunk, remote, c, scale))
        except RuntimeError as exc:  # a broken or shut-down pool refuses new tasks
            refused = {j: _lost(exc) for j in range(i, len(chunks))}
            break
    if bar is not None:
        sizes = {id(f): len(c) for f, c in zip(futs, chunks)}
        for f in as_completed(futs):
            bar.update(sizes[id(f)])
    out, errors = _collect(futs, lambda f: f.result())
    errors.update(refused)
    return out + [None] * len(refused), errors

