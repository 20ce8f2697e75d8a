"""``python -m benchmarks NAME [NAME ...]``: every benchmark by name, each seeing only its own options.

The dispatcher is tested without running a benchmark: ``--list``, ``--dry-run`` and a recorded run
(``run_one`` replaced) show what would run with which command line.
"""

import subprocess
import sys
from pathlib import Path

import pytest

import benchmarks.__main__ as bench_cli

ROOT = Path(__file__).resolve().parents[1]


def test_every_bench_file_is_a_name():
    names = bench_cli.available()
    files = sorted(p.stem[len("bench_"):] for p in (ROOT / "benchmarks").glob("bench_*.py"))
    assert list(names) == files
    assert {"spectrum", "sweep", "dde", "codegen", "overhead"} <= set(names)


def test_several_names_run_each_alone(monkeypatch):
    ran = []
    monkeypatch.setattr(bench_cli, "run_one", lambda name, cmd: ran.append((name, cmd)) or 0)
    assert bench_cli.main(["spectrum", "sweep", "bench_spectrum", "--", "--loop-points", "5"]) == 0
    assert [n for n, _ in ran] == ["spectrum", "sweep"]   # in the order given, each once
    for name, cmd in ran:
        assert cmd[0] == sys.executable and Path(cmd[1]).name == f"bench_{name}.py"
        assert cmd[2:] == ["--loop-points", "5"]         # only the options after --, never the other names


def test_no_name_runs_all_and_a_failure_does_not_stop_the_others(monkeypatch):
    ran = []
    monkeypatch.setattr(bench_cli, "run_one", lambda name, cmd: ran.append(name) or (3 if name == "core" else 0))
    assert bench_cli.main([]) == 1
    assert ran == list(bench_cli.available())


def test_unknown_name_is_refused_with_the_known_ones(capsys):
    with pytest.raises(SystemExit) as exc:
        bench_cli.main(["spectrum", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "'nope'" in err and "spectrum" in err and "sweep" in err


def test_list_and_dry_run_from_the_command_line():
    def run(*a):
        return subprocess.run([sys.executable, "-m", "benchmarks", *a], cwd=ROOT, capture_output=True, text=True,
                              timeout=60)
    r = run("--list")
    assert r.returncode == 0
    assert [line.split()[0] for line in r.stdout.splitlines()] == list(bench_cli.available())
    r = run("--dry-run", "spectrum", "sweep")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 2
    assert lines[0].endswith("bench_spectrum.py") and lines[1].endswith("bench_sweep.py")


def test_a_bench_run_by_the_dispatcher_sees_only_its_options(tmp_path):
    """A real (tiny) run through run_one's subprocess: a benchmark file that prints its argv."""
    probe = tmp_path / "bench_zz_probe.py"
    probe.write_text("import sys\nprint('ARGV', sys.argv[1:])\n")
    code = ("import sys, pathlib, benchmarks.__main__ as b; "
            f"b.available = lambda: {{'zz_probe': pathlib.Path({str(probe)!r})}}; "
            "sys.exit(b.main(['zz_probe', '--', '--x', '1']))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "ARGV ['--x', '1']" in out.stdout
