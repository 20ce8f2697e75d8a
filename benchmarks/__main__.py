"""Run the benchmarks in this folder: ``python -m benchmarks [NAME ...]`` (or ``make bench``: all of them).

Each benchmark prints its timings and ratios against a peer measured in the
same run; nothing here is a pass/fail test. A NAME is a benchmark's file name
without ``bench_`` (``python -m benchmarks --list`` lists them): ``python -m
benchmarks spectrum sweep`` runs ``bench_spectrum.py`` and then
``bench_sweep.py``, each in a process of its own that sees none of the other
names (its own options go after ``--``: ``python -m benchmarks sweep --
--loop-points 50``). ``--dry-run`` prints the commands without running them.
The exit status is 0 when every benchmark ran to its end, 1 otherwise (the
others still run).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def available() -> Dict[str, Path]:
    """{name: path} of every benchmark here (``bench_NAME.py``), in name order."""
    return {p.stem[len("bench_"):]: p for p in sorted(HERE.glob("bench_*.py"))}


def select(names: Sequence[str], benches: Dict[str, Path]) -> List[str]:
    """The benchmarks named (all when none), in the order given, each once; ``bench_NAME`` is NAME too.

    Raises SystemExit (status 2) naming the unknown names and the known ones.
    """
    if not names:
        return list(benches)
    out: List[str] = []
    unknown = []
    for n in names:
        key = n[len("bench_"):] if n.startswith("bench_") else n
        key = key[:-3] if key.endswith(".py") else key
        if key not in benches:
            unknown.append(n)
        elif key not in out:
            out.append(key)
    if unknown:
        sys.stderr.write(f"python -m benchmarks: unknown benchmark(s) {', '.join(map(repr, unknown))}; "
                         f"choose among: {', '.join(benches)}\n")
        raise SystemExit(2)
    return out


def command(path: Path, extra: Sequence[str] = ()) -> List[str]:
    """The command that runs one benchmark: this Python on its file, with only its own options."""
    return [sys.executable, str(path), *extra]


def run_one(name: str, cmd: List[str]) -> int:
    """Run one benchmark (from the repository's root, which it imports from); its exit status."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return subprocess.call(cmd, cwd=str(ROOT), env=env)


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: List[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    benches = available()
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", metavar="NAME", help=f"benchmarks to run (default all: {', '.join(benches)})")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    ap.add_argument("--dry-run", action="store_true", help="print the commands without running them")
    args = ap.parse_args(argv)
    if args.list:
        for n, p in benches.items():
            doc = _first_line(p)
            print(f"{n:<16} {doc}")
        return 0
    chosen = select(args.names, benches)
    failed = []
    t_all = time.perf_counter()
    for n in chosen:
        cmd = command(benches[n], extra)
        if args.dry_run:
            print(" ".join(cmd))
            continue
        print(f"\n=== bench_{n} ===", flush=True)
        t0 = time.perf_counter()
        rc = run_one(n, cmd)
        print(f"=== bench_{n}: {'done' if rc == 0 else f'FAILED (exit status {rc})'} in "
              f"{time.perf_counter() - t0:.0f} s ===", flush=True)
        if rc:
            failed.append(n)
    if not args.dry_run and len(chosen) > 1:
        print(f"\n{len(chosen)} benchmark(s) in {time.perf_counter() - t_all:.0f} s"
              + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


def _first_line(path: Path) -> str:
    """The first line of a benchmark's docstring (read, not imported)."""
    import ast
    try:
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    except (OSError, SyntaxError):
        return ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


if __name__ == "__main__":
    sys.exit(main())
