"""Run every benchmark in this folder: ``python -m benchmarks`` (or ``make bench``).

Each benchmark prints its timings and ratios against a peer measured in the
same run; nothing here is a pass/fail test.
"""
import runpy
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
only = sys.argv[1:]
for path in sorted(here.glob("bench_*.py")):
    if only and not any(o in path.stem for o in only):
        continue
    print(f"\n=== {path.stem} ===", flush=True)
    runpy.run_path(str(path), run_name="__main__")
