"""The wheel is a complete package: built, installed outside the repository, it runs the demo on its bundled models."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

import lpre_sym as ls
from lpre_sym.errors import ModelFileError

ROOT = Path(__file__).resolve().parent.parent
# every models/*.py of the repository, which must include the three models of the papers
BUNDLED = sorted(p.stem for p in (ROOT / "models").glob("*.py") if not p.name.startswith("_"))
assert {"gte_turbofan", "lpre_engine", "selector"} <= set(BUNDLED)


def _setuptools_builds_offline():
    """True when this environment can build the wheel without fetching a build backend."""
    if importlib.util.find_spec("setuptools") is None:
        return False
    import setuptools
    major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
    if (major, minor) < (77, 0):      # pyproject's build requirement (the licence as an SPDX expression)
        return False
    return True


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """Build the wheel from a clean copy of the sources (no build/ or egg-info left in the repository)."""
    work = tmp_path_factory.mktemp("wheel")
    src = work / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("lpre_sym", "models"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-w", str(work / "dist"), "-q"]
    if _setuptools_builds_offline():
        cmd.insert(cmd.index("-w"), "--no-build-isolation")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=work)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "would be ignored" not in r.stdout + r.stderr, r.stdout + r.stderr   # every folder is declared
    wheels = sorted((work / "dist").glob("lpre_sym-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_wheel_contents(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        meta_name = next(n for n in names if n.endswith(".dist-info/METADATA"))
        meta = Parser().parsestr(z.read(meta_name).decode())
    assert "lpre_sym/py.typed" in names
    for m in BUNDLED:
        assert f"lpre_sym/models/{m}.py" in names
    assert "lpre_sym/models/__init__.py" in names
    sources = {p.relative_to(ROOT).as_posix() for p in (ROOT / "lpre_sym").rglob("*")
               if p.is_file() and "__pycache__" not in p.parts and p.suffix in (".py", ".h", ".c", ".txt", ".typed")}
    assert not sources - names, f"not in the wheel: {sorted(sources - names)}"
    assert not any(n.startswith("models/") for n in names), "models/ must live inside the package"
    licenses = [n for n in names if ".dist-info/" in n and n.rsplit("/", 1)[-1] == "LICENSE"]
    assert licenses, "LICENSE is not in the wheel"
    with zipfile.ZipFile(wheel) as z:
        assert "BSD 3-Clause" in z.read(licenses[0]).decode()
        assert "the lpre_sym developers" in z.read(licenses[0]).decode()
    assert meta["Name"].replace("-", "_") == "lpre_sym"
    assert meta["Version"] == ls.__version__
    assert "lpre_sym developers" in (meta.get("Author") or "") + (meta.get("Author-email") or "")
    assert meta["Keywords"]
    classifiers = meta.get_all("Classifier")
    # the licence as an SPDX expression (PEP 639), not a classifier
    assert meta.get("License-Expression") == "BSD-3-Clause"
    assert "Typing :: Typed" in classifiers
    extras = meta.get_all("Provides-Extra")
    assert {"docs", "notebooks", "test"} <= set(extras)


def test_installed_wheel_runs_the_demo_outside_the_repository(wheel, tmp_path):
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(target), str(wheel),
                        "-q", "--no-compile"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # a models/ directory in the current directory must not be taken for the bundled models
    (elsewhere / "models").mkdir()
    (elsewhere / "models" / "lpre_engine.py").write_text("raise SystemExit('ran ./models/lpre_engine.py')\n")
    env = dict(os.environ, PYTHONPATH=str(target), LPRE_SYM_CACHE=str(tmp_path / "cache"))
    probe = ("import json, lpre_sym as ls, lpre_sym.model.loading as lm; m = ls.load_model('lpre_engine'); "
             "print(json.dumps({'file': ls.__file__, 'bundled': ls.bundled_models(), "
             "'dirs': [str(d) for d in lm._models_dirs()], 'delays': [d.tau for d in m.delays]}))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, cwd=elsewhere,
                       env=env)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert Path(info["file"]).resolve().is_relative_to(target.resolve()), info["file"]
    assert info["bundled"] == BUNDLED
    assert [Path(d).resolve() for d in info["dirs"]] == [(target / "lpre_sym" / "models").resolve()]
    assert sorted(info["delays"]) == sorted([0.0049, 0.011, 0.032, 0.0019, 0.0023])   # paper 1's five delays

    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "lpre_sym.demo", "--out", str(out)], capture_output=True, text=True,
                       timeout=600, cwd=elsewhere, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("delta_f.png", "freqresp.png", "report.json"):
        assert (out / name).stat().st_size > 0, name
    report = json.loads((out / "report.json").read_text())
    assert report


def test_bare_names_are_bundled_models_only(tmp_path, monkeypatch):
    # a file of that name in the current directory, or in ./models/, is never run for a bare name
    (tmp_path / "models").mkdir()
    for f in (tmp_path / "models" / "mine.py", tmp_path / "mine.py"):
        f.write_text("raise RuntimeError('this file must not run')\n"
                     "def build():\n    pass\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ModelFileError, match=r"no bundled model named 'mine'.*'\./mine\.py'"):
        ls.load_model("mine")
    # ... while a path (with a separator, a .py suffix, or a Path object) is a file
    for spec in ("./mine.py", "mine.py", Path("mine.py"), "models/mine.py"):
        with pytest.raises(ModelFileError, match="failed while loading: RuntimeError: this file must not run"):
            ls.load_model(spec)
    assert ls.bundled_models() == BUNDLED
