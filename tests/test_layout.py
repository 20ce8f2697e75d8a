"""The house: layers that import downward only, no cycles, short functions and modules, one home for
errors, public names that are the functions, docstrings that match signatures.

These are meta-tests in the python-control manner (its ``kwargs_test.py`` and docstring checks): they
read the package's own sources with :mod:`ast` and :mod:`inspect`, so a new module, function or
parameter is checked the day it is added.
"""

import ast
import importlib
import inspect
import os
import subprocess
import sys
from pathlib import Path

import pytest

import lpre_sym as ls

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "lpre_sym"

#: The layers, lowest first (the README's map): a module may import only from its own layer or one below.
#: Inside a layer, the modules' imports form no cycle.
LAYERS = ["version", "errors", "core", "model", "delays", "integrate", "plots", "results", "analysis", "export",
          "run", "methods", "elements", "__init__", "cli", "demo", "__main__"]
MAX_STATEMENT_LINES = 100
MAX_MODULE_LINES = 1000


def _modules():
    """(dotted name under lpre_sym, path) of every module of the package."""
    out = []
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        out.append((".".join(parts), p))
    return out


def _layer(mod: str) -> int:
    return LAYERS.index(mod.split(".")[0])


def _package_of(mod: str, path: Path) -> list:
    parts = mod.split(".")
    return parts if path.name == "__init__.py" else parts[:-1]


def _imports(mod: str, path: Path):
    """(target module, line, at module level) of every import of the package in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = {id(n) for n in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package_of(mod, path)
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join(base + ([node.module] if node.module else []))
                if not node.module:   # from . import spectrum
                    for a in node.names:
                        found.append((f"{target}.{a.name}".strip("."), node.lineno, id(node) in top))
                    continue
            elif (node.module or "").split(".")[0] == "lpre_sym":
                target = node.module[len("lpre_sym."):] if node.module != "lpre_sym" else "__init__"
            else:
                continue
            found.append((target.strip(".") or "__init__", node.lineno, id(node) in top))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "lpre_sym":
                    found.append(("__init__", node.lineno, id(node) in top))
                elif a.name.split(".")[0] == "lpre_sym":
                    found.append((a.name[len("lpre_sym."):], node.lineno, id(node) in top))
    return found


def _resolve(target: str, names: set) -> str:
    """The module a dotted import target is (an attribute import resolves to its module)."""
    while target and target not in names:
        target = target.rpartition(".")[0]
    return target or "__init__"


def test_every_module_has_a_layer():
    unplaced = [m for m, _ in _modules() if m.split(".")[0] not in LAYERS]
    assert not unplaced, f"place the new module(s) {unplaced} in LAYERS (and in the README's map)"


def test_no_import_points_upward_not_even_inside_a_function():
    names = {m for m, _ in _modules()} | {"__init__"}
    bad = []
    for mod, path in _modules():
        for target, line, _ in _imports(mod, path):
            tgt = _resolve(target, names)
            if _layer(tgt) > _layer(mod):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {mod} imports {tgt}, a higher layer")
    assert not bad, "\n".join(bad)


def test_the_import_graph_has_no_cycle():
    names = {m for m, _ in _modules()} | {"__init__"}
    graph = {m: set() for m in names}
    for mod, path in _modules():
        for target, _, _ in _imports(mod, path):
            tgt = _resolve(target, names)
            if tgt != mod and not mod.startswith(tgt + ".") and tgt != "__init__":
                graph[mod].add(tgt)
    state, stack, cycles = {}, [], []

    def visit(u):
        state[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == 1:
                cycles.append(stack[stack.index(v):] + [v])
            elif v not in state:
                visit(v)
        stack.pop()
        state[u] = 2
    for u in sorted(graph):
        if u not in state:
            visit(u)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def _statement_lines(path: Path):
    """(qualified name, line, statement lines) of every function: its lines without the docstring (blank lines
    inside count: a function is read as long as it is)."""
    src = path.read_text(encoding="utf-8")
    lines = src.splitlines()
    out = []

    def walk(node, prefix):
        for n in ast.iter_child_nodes(node):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = set()
                b = n.body
                if b and isinstance(b[0], ast.Expr) and isinstance(getattr(b[0], "value", None), ast.Constant) \
                        and isinstance(b[0].value.value, str):
                    doc = set(range(b[0].lineno, b[0].end_lineno + 1))
                count = sum(1 for k in range(n.lineno, n.end_lineno + 1) if k not in doc)
                out.append((prefix + n.name, n.lineno, count))
                walk(n, prefix + n.name + ".")
            elif isinstance(n, ast.ClassDef):
                walk(n, prefix + n.name + ".")
    walk(ast.parse(src), "")
    return out


def test_no_function_is_longer_than_100_statement_lines():
    long = [f"{p.relative_to(ROOT)}:{line} {name}: {n} lines" for _, p in _modules()
            for name, line, n in _statement_lines(p) if n > MAX_STATEMENT_LINES]
    assert not long, "split these functions:\n" + "\n".join(long)


def test_no_module_is_longer_than_1000_lines():
    big = [f"{p.relative_to(ROOT)}: {n} lines" for _, p in _modules()
           if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES]
    assert not big, "split these modules:\n" + "\n".join(big)


def test_every_exception_and_warning_class_lives_in_errors():
    elsewhere = []
    for mod, path in _modules():
        if mod == "errors":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = {ast.unparse(b).split(".")[-1] for b in node.bases}
                if any(b.endswith(("Error", "Warning", "Exception")) for b in bases):
                    elsewhere.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
    assert not elsewhere, "move to lpre_sym/errors.py: " + ", ".join(elsewhere)


# -- public names are the functions ----------------------------------------------------------------

_SHADOW_CHECK = r"""
import importlib, pkgutil, types, inspect
import lpre_sym as ls
for m in pkgutil.walk_packages(ls.__path__, "lpre_sym."):   # every module loaded the ordinary way first
    if not m.name.endswith("__main__"):
        importlib.import_module(m.name)
bad = [n for n in ls.__all__ if isinstance(getattr(ls, n), types.ModuleType)]
bad += [n for n in dir(ls) if not n.startswith("_") and isinstance(getattr(ls, n), types.ModuleType)
        and n in ls.__all__]
shadow = [n for n in ls.__all__ if hasattr(importlib.import_module("lpre_sym"), n)
          and isinstance(vars(ls).get(n), types.ModuleType)]
print("BAD", sorted(set(bad + shadow)))
print("HELP", inspect.isfunction(ls.simulate) and ls.simulate.__name__ == "simulate")
"""


def test_no_module_shadows_a_public_name_and_help_shows_the_function():
    out = subprocess.run([sys.executable, "-c", _SHADOW_CHECK], cwd=ROOT, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert "BAD []" in out.stdout and "HELP True" in out.stdout, out.stdout
    top = {m for m, _ in _modules() if "." not in m}     # lpre_sym.X: what `import lpre_sym.X` binds on the package
    assert not top & set(ls.__all__), f"a module of the package is named like a public name: {top & set(ls.__all__)}"
    for name in ("simulate", "sweep", "codegen", "fmu", "margins"):
        obj = getattr(ls, name)
        assert inspect.isfunction(obj) and obj.__name__ == name
        assert obj.__doc__ and "Parameters" in obj.__doc__


def _public_callables():
    out = []
    for name in sorted(ls.__all__):
        obj = getattr(ls, name)
        if inspect.isfunction(obj):
            out.append((name, obj))
        elif inspect.isclass(obj) and not issubclass(obj, BaseException) and obj.__module__.startswith("lpre_sym"):
            out.append((name, obj))
    return out


def _documented_parameters(doc: str):
    """The names in a numpydoc ``Parameters`` section (``a, b : type`` lines; ``*args``/``**kw`` too)."""
    lines = inspect.cleandoc(doc or "").splitlines()
    names, inside = set(), False
    for i, line in enumerate(lines):
        if line.strip() == "Parameters" and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            inside = True
            continue
        if inside:
            if i + 1 < len(lines) and lines[i + 1].strip() and set(lines[i + 1].strip()) == {"-"}:
                break     # the next section
            if line and not line.startswith(" ") and not set(line.strip()) <= {"-"}:
                head = line.split(" : ")[0]
                for part in head.split(","):
                    names.add(part.strip().lstrip("*"))
    return names


def _signature_parameters(obj):
    target = obj.__init__ if inspect.isclass(obj) else obj
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return None
    return [p for p in sig.parameters.values() if p.name not in ("self", "cls")]


def test_every_public_parameter_is_in_its_docstring_and_every_documented_one_exists():
    problems = []
    for name, obj in _public_callables():
        params = _signature_parameters(obj)
        if params is None or (inspect.isclass(obj) and obj.__init__ is object.__init__):
            continue
        doc = obj.__doc__ or ""
        documented = _documented_parameters(doc)
        if inspect.isclass(obj) and not documented:
            continue    # a class documented by its Attributes (a dataclass) is built by the package
        wanted = {p.name for p in params}
        missing = sorted(wanted - documented)
        extra = sorted(documented - wanted)
        if missing or extra:
            problems.append(f"{name}: missing {missing}, documented but not in the signature {extra}")
    assert not problems, "\n".join(problems)


def _public_methods():
    """The public methods of the public classes and the functions of the facade modules (lpre_sym.methods,
    lpre_sym.elements), each once."""
    out, seen = [], set()
    for name, obj in _public_callables():
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                fn = member.__func__ if isinstance(member, (staticmethod, classmethod)) else member
                if not attr.startswith("_") and inspect.isfunction(fn) and id(fn) not in seen:
                    seen.add(id(fn))
                    out.append((f"{name}.{attr}", fn))
    for facade in ("lpre_sym.methods", "lpre_sym.elements"):
        mod = importlib.import_module(facade)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.isclass(obj) and not issubclass(obj, BaseException):
                for attr, member in vars(obj).items():
                    if not attr.startswith("_") and inspect.isfunction(member) and id(member) not in seen:
                        seen.add(id(member))
                        out.append((f"{facade}.{name}.{attr}", member))
            elif inspect.isfunction(obj) and id(obj) not in seen and obj not in vars(ls).values():
                seen.add(id(obj))
                out.append((f"{facade}.{name}", obj))
    return out


def test_every_public_method_documents_its_parameters():
    problems = []
    for name, fn in _public_methods():
        params = {p.name for p in _signature_parameters(fn) or ()}
        if not params:
            continue
        documented = _documented_parameters(fn.__doc__ or "")
        missing, extra = sorted(params - documented), sorted(documented - params)
        if missing or extra:
            problems.append(f"{name}: missing {missing}, documented but not in the signature {extra}")
    assert not problems, f"{len(problems)} methods:\n" + "\n".join(problems)


def test_every_public_function_rejects_an_unknown_keyword():
    problems = []
    for name, obj in _public_callables():
        if not inspect.isfunction(obj):
            continue
        params = _signature_parameters(obj)
        if any(p.kind == p.VAR_KEYWORD for p in params):
            continue    # checked with a real call in test_errors (keywords that are data or forwarded)
        try:
            inspect.signature(obj).bind_partial(bogus_option_xyz=1)
        except TypeError:
            continue
        problems.append(name)
    assert not problems, f"accept an unknown keyword: {problems}"


def test_no_mutable_default_arguments():
    bad = []
    for mod, path in _modules():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for d in node.args.defaults + [d for d in node.args.kw_defaults if d is not None]:
                    if isinstance(d, (ast.List, ast.Dict, ast.Set)) or (
                            isinstance(d, ast.Call) and getattr(d.func, "id", "") in ("list", "dict", "set")):
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
    assert not bad, "mutable defaults: " + ", ".join(bad)


def test_mypy_is_clean():
    mypy = pytest.importorskip("mypy.api")
    out, err, code = mypy.run([str(PKG), "--config-file", str(ROOT / "pyproject.toml"), "--no-error-summary",
                               "--cache-dir", str(ROOT / ".mypy_cache")])
    assert code == 0, out + err
