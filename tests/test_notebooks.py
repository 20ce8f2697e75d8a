"""The studies in notebooks/ run top to bottom, show their figures inline, and end with assertions on what they show.

The notebooks never choose a matplotlib backend: Jupyter's inline backend shows their figures. The test sets
it from outside (``MPLBACKEND``, the headless inline backend), runs each notebook with nbclient and counts the
figures it displays.
"""

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("matplotlib_inline")

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
INLINE = "module://matplotlib_inline.backend_inline"

# figures each notebook must display (at least; a notebook not listed here: one)
FIGURES = {
    "01_delay_approximants": 2,
    "02_lpre_stability": 1,
    "03_integration_methods": 2,
    "04_selector_models": 1,
}


def _images(nb):
    return sum("image/png" in out.get("data", {})
               for cell in nb.cells if cell.cell_type == "code" for out in cell.get("outputs", []))


def test_notebooks_are_committed_without_outputs():
    assert NOTEBOOKS, "no notebooks found"
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.get("outputs") and cell.get("execution_count") is None, \
                    f"{path.name}: commit notebooks without outputs"


def test_notebooks_leave_the_backend_to_jupyter():
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            assert "matplotlib.use(" not in cell.source, f"{path.name}: a notebook must not choose the backend"
            assert "MPLBACKEND" not in cell.source, f"{path.name}: a notebook must not choose the backend"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_and_shows_its_figures(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell("import os, lpre_sym\nprint(os.path.dirname(lpre_sym.__file__))"))
    # the kernel inherits the environment: Jupyter's own (headless) inline backend, and this checkout's lpre_sym
    # first on the path (the kernel runs in a scratch directory, where an installed copy would win otherwise)
    env = {"MPLBACKEND": INLINE,
           "PYTHONPATH": os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
    backup = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                         resources={"metadata": {"path": str(tmp_path)}})
        client.execute()
    finally:
        for k, v in backup.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    probe = nb.cells.pop()
    used = "".join(out.get("text", "") for out in probe.get("outputs", []))
    assert str(ROOT / "lpre_sym") in used, f"the kernel ran another lpre_sym: {used}"
    if os.environ.get("LPRE_SYM_KEEP_NOTEBOOKS"):   # to look at the figures: the executed copies go there
        keep = Path(os.environ["LPRE_SYM_KEEP_NOTEBOOKS"])
        keep.mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, keep / path.name)
    n = _images(nb)
    assert n >= FIGURES.get(path.stem, 1), f"{path.name} displayed {n} figures"
