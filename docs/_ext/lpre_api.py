"""Two directives that read the package at build time, so the pages follow the code without editing.

``.. lpre-api::`` documents every public name in ``lpre_sym.__all__``, grouped by module: a name added to
``__all__`` (or to the lazy table behind it) appears in the reference by itself. ``.. lpre-cli-help::`` shows
the live ``--help`` text of the ``lpre-sym`` command or of one of its subcommands.
"""

import inspect
import re
from collections import defaultdict

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

# the sections, in order: a title and the modules whose public names it documents (a module not listed
# here gets a section of its own, under its name, at the end)
SECTIONS = [
    ("Models and model files", ["lpre_sym.model"]),
    ("Delay approximants", ["lpre_sym.delays.approximants"]),
    ("Replacing delays", ["lpre_sym.analysis.auto", "lpre_sym.delays.replace"]),
    ("Operating points", ["lpre_sym.analysis.steady", "lpre_sym.results.operating_point"]),
    ("Linearisation and modes", ["lpre_sym.analysis.linear", "lpre_sym.results.modes"]),
    ("Frequency responses", ["lpre_sym.analysis.response", "lpre_sym.results.response"]),
    ("The exact spectrum", ["lpre_sym.analysis.spectrum"]),
    ("Stability certificates", ["lpre_sym.analysis.certificate"]),
    ("Gain and phase margins", ["lpre_sym.analysis.margins"]),
    ("Branches, charts and sensitivities", ["lpre_sym.analysis.continuation", "lpre_sym.analysis.chart",
                                            "lpre_sym.analysis.sensitivity", "lpre_sym.results.branch",
                                            "lpre_sym.results.chart"]),
    ("Periodic orbits", ["lpre_sym.analysis.periodic", "lpre_sym.results.orbit"]),
    ("Integration methods and step advice", ["lpre_sym.integrate.tableaux", "lpre_sym.integrate.linear_multistep",
                                             "lpre_sym.integrate.registry", "lpre_sym.integrate.regions",
                                             "lpre_sym.integrate.integrators"]),
    ("Steppers", ["lpre_sym.integrate.explicit", "lpre_sym.integrate.multistep"]),
    ("Transients", ["lpre_sym.run.simulate", "lpre_sym.results.transient", "lpre_sym.run.inflation",
                    "lpre_sym.integrate.piecewise"]),
    ("C code", ["lpre_sym.export.c", "lpre_sym.export.jit"]),
    ("FMI export", ["lpre_sym.export.fmu"]),
    ("Sweeps", ["lpre_sym.run.sweep", "lpre_sym.results.sweep"]),
    ("Figures", ["lpre_sym.plots"]),
    ("Errors and warnings", ["lpre_sym.errors"]),
]


def _section_of(module: str) -> str:
    for title, prefixes in SECTIONS:
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return title
    return module


def public_names():
    """``(section title, [modules], [(name, object)])`` for every name of ``lpre_sym.__all__``, in section
    order."""
    import lpre_sym

    groups, modules = defaultdict(list), defaultdict(set)
    for name in sorted(lpre_sym.__all__):
        obj = getattr(lpre_sym, name)
        module = getattr(obj, "__module__", None) if (inspect.isclass(obj) or callable(obj)) else None
        if not module or not module.startswith("lpre_sym"):
            module = lpre_sym._LAZY.get(name) if hasattr(lpre_sym, "_LAZY") else None
            module = f"lpre_sym.{module}" if module else "lpre_sym"
        title = _section_of(module)
        groups[title].append((name, obj))
        modules[title].add(module)
    order = [t for t, _ in SECTIONS if t in groups] + sorted(t for t in groups if t not in dict(SECTIONS))
    return [(t, sorted(modules[t]), groups[t]) for t in order]


def _directive(name, obj):
    target = f"lpre_sym.{name}"
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        return [f".. autoexception:: {target}", "   :show-inheritance:"]
    if inspect.isclass(obj):
        # members inherited from the package's own (private) bases too, e.g. Model's declarations
        return [f".. autoclass:: {target}", "   :members:", "   :inherited-members: object, tuple, list, dict, Exception"]
    if callable(obj):
        return [f".. autofunction:: {target}"]
    return [f".. autodata:: {target}", "   :no-value:"]


class LpreApi(SphinxDirective):
    has_content = False

    def run(self):
        lines = []
        for title, modules, members in public_names():
            where = ", ".join(f"``{m}``" for m in modules)
            lines += [title, "-" * len(title), "", f"Defined in {where}.", ""]
            for name, obj in members:
                lines += _directive(name, obj) + [""]
        container = nodes.section()
        container.document = self.state.document
        from sphinx.util.nodes import nested_parse_with_titles

        nested_parse_with_titles(self.state, StringList(lines, source="lpre-api"), container)
        return container.children


class LpreCliHelp(SphinxDirective):
    """``.. lpre-cli-help:: [COMMAND | *]``: the live ``--help`` text of ``lpre-sym``, of one subcommand, or
    (``*``) of every subcommand, each under its own heading — new subcommands appear by themselves."""

    optional_arguments = 1
    has_content = False

    def _help(self, parser):
        import os

        old = os.environ.get("COLUMNS")
        os.environ["COLUMNS"] = "88"
        try:
            text = parser.format_help().rstrip()
        finally:
            if old is None:
                os.environ.pop("COLUMNS", None)
            else:
                os.environ["COLUMNS"] = old
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return block

    def run(self):
        import argparse

        from lpre_sym.cli import build_parser

        parser = build_parser()
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        commands = dict(subs[0].choices) if subs else {}
        if not self.arguments:
            return [self._help(parser)]
        name = self.arguments[0]
        if name != "*":
            if name not in commands:
                raise self.error(f"lpre-sym has no subcommand {name!r}")
            return [self._help(commands[name])]
        out = []
        for cmd, sub in commands.items():
            section = nodes.section(ids=[f"cli-{cmd}"], names=[f"lpre-sym {cmd}"])
            section += nodes.title(text=f"lpre-sym {cmd}")
            section += self._help(sub)
            out.append(section)
        return out


_BACKTICKS = re.compile(r"(``.*?``|`[^`]*`)")


def _escape_bars(text):
    """``|x|`` means an absolute value in a docstring, never an RST substitution: escape the bars."""
    parts = _BACKTICKS.split(text)
    return "".join(part if i % 2 else re.sub(r"(?<!\\)\|", r"\\|", part) for i, part in enumerate(parts))


def escape_abs_bars(app, what, name, obj, options, lines):
    """autodoc-process-docstring: escape ``|`` in prose, leaving literal and doctest blocks as they are."""
    literal_indent = None      # indentation of the paragraph that opened a literal block (``::``)
    in_doctest = False
    for i, line in enumerate(lines):
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if not stripped:
            in_doctest = False
            continue
        if literal_indent is not None:
            if indent > literal_indent:
                continue
            literal_indent = None
        if stripped.startswith(">>>") or in_doctest:
            in_doctest = True
            continue
        if stripped.endswith("::"):
            literal_indent = indent
        if "|" in line:
            lines[i] = _escape_bars(line)


def setup(app):
    app.connect("autodoc-process-docstring", escape_abs_bars, priority=900)   # after numpydoc's rewrite
    app.add_directive("lpre-api", LpreApi)
    app.add_directive("lpre-cli-help", LpreCliHelp)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
