"""The generated C of many configurations, this tree against a git revision: byte for byte.

Run: ``.venv/bin/python benchmarks/c_identity.py REV`` (e.g. the commit before a refactoring). The
revision's tree is exported with ``git archive`` into a temporary folder and both trees generate, through
the public :func:`lpre_sym.codegen` and :func:`lpre_sym.fmu` only, the C sources of every fixed-step method
on ten models (exact, Padé, register and dense histories, float and double, a stepper with step_lag and
one with substeps) and the sources of seven FMUs. Prints per configuration only what differs, then the
counts. Not a pass/fail test: a change that means to change the C is expected to show here.
"""

import hashlib
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import warnings
import zipfile
from io import BytesIO
from pathlib import Path

import lpre_sym as ls

ROOT = Path(__file__).resolve().parents[1]


def scalar():
    m = ls.Model("scal")
    x, u, k, tau = m.state("x", 1.0), m.input("u", 0.5), m.parameter("k", 2.0), m.parameter("tau", 0.37)
    d = m.delay(x, tau, name="d1")
    m.ode(x, -k * x - 0.5 * d + u)
    m.output("y", 2 * x + d)
    return m


def dae():
    m = ls.Model("dd")
    x1, x2, z, u = m.state("x1", 1.0), m.state("x2", 0.5), m.algebraic("z", 0.3), m.input("u", 0.2)
    d = m.delay(x1 + z, 0.05, name="lag")
    m.ode(x1, -2 * x1 + z + 0.5 * d + u)
    m.ode(x2, x1 - x2 - 0.3 * d)
    m.alg(z + 0.2 * z ** 3 - x2 - 0.1 * d, name="zeq")
    m.output("y", x2 + z)
    m.limit(x1, -5, 5)
    return m


def ode_lim():
    m = ls.Model("lim")
    x, v, u = m.state("x", 0.0), m.state("v", 0.0), m.input("u", 1.0)
    m.ode(x, v)
    m.ode(v, u - x - 0.2 * v)
    m.limit(x, 0.0, 0.8)
    m.output("y", x)
    return m


def daeode():
    m = ls.Model("dz")
    x, z = m.state("x", 2.0), m.algebraic("z", 1.0)
    m.ode(x, -z)
    m.alg(z ** 2 - x - 1)
    m.output("y", z)
    return m


MODELS = {"scal": scalar, "dd": dae, "lim": ode_lim, "dz": daeode,
          "lpre_engine": lambda: ls.load_model("lpre_engine"),
          "gte_turbofan": lambda: ls.load_model("gte_turbofan"),
          "selA": lambda: ls.load_model("selector", variant="A"),
          "selB": lambda: ls.load_model("selector", variant="B"),
          "selC": lambda: ls.load_model("selector", variant="C"),
          "pressure_fed": lambda: ls.load_model("pressure_fed")}


def codegen_configs():
    """(model key, codegen keywords) of every configuration compared."""
    configs = []
    rk = ["euler", "rk2", "heun", "rk4", "merson", "bs32", "rk2-pc"]
    ms = ["ab2", "ab3", "ab4", "implicit-euler", "trapezoid", "bdf2"]
    for mn in ["scal", "dd", "lpre_engine"]:
        for meth in rk:
            configs.append((mn, dict(method=meth, h=1e-3 if mn != "lpre_engine" else 2e-4, delays="exact")))
        h = 1e-3 if mn != "lpre_engine" else 2e-4
        configs.append((mn, dict(method="rk4", h=h, delays="exact", delay_history="dense")))
        configs.append((mn, dict(method="rk4", h=h, delays="pade:4")))
        for meth in ms:
            configs.append((mn, dict(method=meth, h=1e-3, delays="pade:2")))
    configs.append(("scal", dict(method="rk4", h=1e-2, delays="exact", delay_history="dense",
                                 tau_max={"d1": 0.5})))
    configs.append(("scal", dict(method="rk4", h=1e-2, delays="exact", real="float")))
    configs.append(("scal", dict(method="rk4", h=1e-2, delays="exact", delay_history="dense", real="float")))
    configs.append(("dd", dict(method="rk4", h=1e-3, delays="exact", real="float")))
    for mn in ["lim", "dz", "gte_turbofan", "selA", "selB", "selC", "pressure_fed"]:
        for meth in rk + ms:
            delays = None if mn != "pressure_fed" else ("exact" if meth in rk else "pade:2")
            configs.append((mn, dict(method=meth, h=1e-4 if mn.startswith("sel") else 1e-3, delays=delays)))
        configs.append((mn, dict(method="rk4", h=1e-3, real="float",
                                 delays="pade:2" if mn == "pressure_fed" else None)))
    configs.append(("pressure_fed", dict(method="rk4", h=1e-3, delays="exact", delay_history="dense")))
    return configs


FMU_CONFIGS = [("scal", dict(kind="cs", method="rk4", h=1e-3)),
               ("scal", dict(kind="cs", method="rk4", h=1e-3, delay_history="dense")),
               ("scal", dict(kind="me", delays="pade:3")),
               ("dd", dict(kind="cs", method="rk4", h=1e-3)),
               ("dd", dict(kind="me", delays="pade:2")),
               ("lim", dict(kind="cs", method="ab3", h=1e-3)),
               ("lpre_engine", dict(kind="cs", method="rk4", h=2e-4, delay_history="dense"))]


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _generate(out: Path) -> dict:
    """{configuration: {file: sha256} or "ERROR ..."} of this interpreter's lpre_sym, files under ``out``."""
    index = {}
    for i, (mn, kw) in enumerate(codegen_configs()):
        key = f"{i:03d}_{mn}_" + "_".join(f"{k}={v}" for k, v in kw.items()).replace("/", "")
        try:
            files = ls.codegen(MODELS[mn](), out / key, **kw)
            index[key] = {k: _digest(Path(p).read_bytes()) for k, p in files.items()}
        except Exception as exc:  # noqa: BLE001 - an error is a result to compare too
            index[key] = f"ERROR {type(exc).__name__}: {str(exc)[:200]}"
    steppers = {"stepper_steplag": lambda: ls.build_stepper(ls.load_model("selector", variant="B").system(),
                                                             "rk4", 1e-4, step_lag=["p2"]),
                "stepper_substeps": lambda: ls.build_stepper(ls.load_model("gte_turbofan"), "euler", 1e-3,
                                                              substeps={"gov": 4})}
    for key, make in steppers.items():
        try:
            files = ls.codegen(make(), out / key)
            index[key] = {k: _digest(Path(p).read_bytes()) for k, p in files.items()}
        except Exception as exc:  # noqa: BLE001
            index[key] = f"ERROR {type(exc).__name__}: {str(exc)[:200]}"
    for j, (mn, kw) in enumerate(FMU_CONFIGS):
        key = f"fmu{j}_{mn}_" + "_".join(f"{k}={v}" for k, v in kw.items())
        try:
            with zipfile.ZipFile(ls.fmu(MODELS[mn](), str(out / (key + ".fmu")), overwrite=True, **kw)) as z:
                index[key] = {n: _digest(z.read(n)) for n in sorted(z.namelist())
                              if n.startswith("sources/") or n == "modelDescription.xml"}
        except Exception as exc:  # noqa: BLE001
            index[key] = f"ERROR {type(exc).__name__}: {str(exc)[:200]}"
    return index


def _index_of(tree: Path, work: Path) -> dict:
    """The index generated by the lpre_sym of ``tree`` (a subprocess with that tree first on the path)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--generate", str(work)], cwd=work,
                       env=env, capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"generation with {tree} failed:\n{r.stderr}")
    return json.loads((work / "index.json").read_text())


def main(argv):
    if argv[:1] == ["--generate"]:
        out = Path(argv[1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            (out / "index.json").write_text(json.dumps(_generate(out), indent=1, sort_keys=True))
        return 0
    if len(argv) != 1:
        sys.exit("usage: python benchmarks/c_identity.py REV")
    rev = argv[0]
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True)
    if archive.returncode:
        sys.exit(archive.stderr.decode())
    with tempfile.TemporaryDirectory() as tmp:
        old_tree, old_work, new_work = (Path(tmp) / n for n in ("tree", "old", "new"))
        for d in (old_tree, old_work, new_work):
            d.mkdir()
        with tarfile.open(fileobj=BytesIO(archive.stdout)) as tar:
            tar.extractall(old_tree)
        old, new = _index_of(old_tree, old_work), _index_of(ROOT, new_work)
    same = [k for k in new if old.get(k) == new[k]]
    for k in sorted(set(old) | set(new)):
        if old.get(k) != new.get(k):
            was, now = old.get(k), new.get(k)
            print(f"{k}: {'error' if isinstance(was, str) else 'files'} at {rev} -> "
                  f"{'error' if isinstance(now, str) else 'files'} now"
                  + (f" ({now})" if isinstance(now, str) else ""))
    print(f"{len(new)} configurations: {len(same)} byte-identical to {rev}, {len(new) - len(same)} differ")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
