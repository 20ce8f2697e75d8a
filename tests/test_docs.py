"""The documentation site: its examples run, it builds with warnings as errors, and it documents every public name.

``make docs`` builds the same pages into docs/_build/html.
"""

import doctest
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import lpre_sym as ls

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.rst"))
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def test_every_page_is_in_the_table_of_contents():
    index = (DOCS / "index.rst").read_text()
    listed = set(re.findall(r"^\s{3}(\w+)\s*$", index, flags=re.M))
    assert {p.stem for p in PAGES} - {"index"} == listed


@pytest.mark.parametrize("page", PAGES, ids=[p.stem for p in PAGES])
def test_page_examples(page, tmp_path):
    # every number on a page is printed by one of its examples; each page runs in a fresh interpreter, as a
    # reader's session would (this process has imported half the package in other ways already)
    code = ("import doctest, sys; failed, _ = doctest.testfile(sys.argv[1], module_relative=False, "
            f"optionflags={FLAGS}, encoding='utf-8'); sys.exit(1 if failed else 0)")
    env = dict(os.environ, MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    r = subprocess.run([sys.executable, "-c", code, str(page)], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, f"{page.name}: examples failed\n{r.stdout[-6000:]}{r.stderr[-2000:]}"


def test_pages_with_numbers_have_examples():
    for page in PAGES:
        if page.stem in ("index", "api", "cli", "papers"):
            continue
        assert ">>> " in page.read_text(), f"{page.name} has no runnable example"


@pytest.fixture(scope="module")
def html(tmp_path_factory):
    pytest.importorskip("sphinx")
    pytest.importorskip("numpydoc")
    out = tmp_path_factory.mktemp("html")
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
                        "-d", str(out / ".doctrees"), str(DOCS), str(out)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert not r.stderr.strip(), r.stderr
    return out


def test_sphinx_build_has_no_warnings_and_documents_every_public_name(html):
    api = (html / "api.html").read_text()
    missing = [n for n in ls.__all__ if f'id="lpre_sym.{n}"' not in api]
    assert not missing, f"not in the API reference: {missing}"
    for page in PAGES:
        assert (html / f"{page.stem}.html").is_file()
    papers = (html / "papers.html").read_text()
    for words in ("Accounting for delays in LPRE low-frequency stability analysis by the matrix spectrum",
                  "Institute of Technical Mechanics", "Dnipro", "2017",
                  "A. V. Nei", "Features of modelling gas-turbine-engine controllers on digital", "CIAM",
                  "Moscow", "2022"):
        assert words in papers.replace("\n", " "), words


def test_cli_page_shows_the_live_help(html):
    from lpre_sym.cli import build_parser

    page = (html / "cli.html").read_text()
    for action in build_parser()._actions:
        for name in getattr(action, "choices", None) or ():
            assert f"usage: lpre-sym {name}" in page, name


def test_nothing_refers_outside_the_repository():
    pattern = re.compile(r"\.\./" + "shared" + r"|" + "shared/" + "spec" + r"|\bspec/(API|DIGEST|DESIGN)\.md")
    roots = [ROOT / "lpre_sym", ROOT / "models", ROOT / "docs", ROOT / "notebooks", ROOT / "tests",
             ROOT / "benchmarks"]
    files = [ROOT / "README.md", ROOT / "pyproject.toml", ROOT / "Makefile"]
    for r in roots:
        files += [f for f in r.rglob("*") if f.is_file() and f.suffix in (".py", ".rst", ".md", ".ipynb", ".txt")
                  and "_build" not in f.parts]
    bad = [f"{f.relative_to(ROOT)}:{i}" for f in files
           for i, line in enumerate(f.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
           if pattern.search(line)]
    assert not bad, f"references to files outside the repository: {bad}"


def _documented_commands():
    text = (DOCS / "cli.rst").read_text()
    return [line.strip() for line in text.splitlines() if line.startswith("    lpre-sym ")]


def test_documented_commands_run(tmp_path):
    from concurrent.futures import ThreadPoolExecutor
    import shlex

    commands = _documented_commands()
    assert len(commands) >= 8
    env = dict(os.environ, MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))

    def run(i, cmd):
        cwd = tmp_path / f"run{i}"
        cwd.mkdir()
        argv = [sys.executable, "-m", "lpre_sym"] + shlex.split(cmd)[1:]
        return cmd, subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=300, env=env)

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda a: run(*a), enumerate(commands)))
    failed = [f"{cmd}: exit {r.returncode}: {r.stderr.strip()[-300:]}" for cmd, r in results if r.returncode != 0]
    assert not failed, failed


def test_docs_notebooks_and_readme_teach_the_current_vocabulary():
    """``delays=`` takes an approximant spec everywhere; the deprecated ``approx=`` keyword and ``--approx``
    option are kept for old scripts, never taught."""
    texts = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.rst")), *sorted((ROOT / "notebooks").glob("*.ipynb"))]
    found = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in texts
             for m in re.finditer(r"\bapprox=|--approx\b", p.read_text(encoding="utf-8"))]
    assert not found, found
