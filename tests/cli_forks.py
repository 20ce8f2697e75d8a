"""Run many ``python -m lpre_sym`` commands from one interpreter that has imported the package once.

Each command runs in a child forked from this process (its own process: its own exit code, stdout, stderr,
working directory and warnings registry), as ``python -m lpre_sym ARGS`` would run it, without paying the
imports again (most of a short command's second). Reads ``[[key, argv, cwd], ...]`` as JSON on stdin,
runs two at a time and prints ``[[key, exit code, stdout, stderr], ...]`` as JSON.
"""

import json
import os
import runpy
import sys
import tempfile
import traceback

import lpre_sym.cli  # noqa: F401  (the imports every child shares)


def _child(argv, cwd, out_path, err_path):
    """In the forked child: the command as ``python -m lpre_sym`` runs it; never returns."""
    code = 1
    try:
        os.chdir(cwd)
        for fd, path in ((1, out_path), (2, err_path)):
            os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), fd)
        sys.path[0] = cwd
        sys.argv = [os.path.join(os.path.dirname(lpre_sym.__file__), "__main__.py"), *argv]
        try:
            runpy.run_module("lpre_sym", run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if isinstance(exc.code, str):
                print(exc.code, file=sys.stderr)
        except BaseException:  # noqa: BLE001 - what the interpreter would print
            traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def main():
    jobs = json.load(sys.stdin)
    tmp = tempfile.mkdtemp(prefix="cli_forks_")
    running, results, pending = {}, [], list(enumerate(jobs))
    while pending or running:
        while pending and len(running) < 2:
            i, (key, argv, cwd) = pending.pop(0)
            paths = (os.path.join(tmp, f"{i}.out"), os.path.join(tmp, f"{i}.err"))
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                _child(argv, cwd, *paths)
            running[pid] = (key, paths)
        pid, status = os.wait()
        key, paths = running.pop(pid)
        texts = []
        for path in paths:
            with open(path, encoding="utf-8", errors="replace") as f:
                texts.append(f.read())
            os.remove(path)
        results.append([key, os.waitstatus_to_exitcode(status), *texts])
    os.rmdir(tmp)
    json.dump(results, sys.stdout)


if __name__ == "__main__":
    main()
