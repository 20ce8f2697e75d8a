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

# the order and titles of the sections; modules not listed here follow under their own names
SECTIONS = [
    ("lpre_sym.model", "Models and model files"),
    ("lpre_sym.approximants", "Delay approximants"),
    ("lpre_sym.transform", "Replacing delays"),
    ("lpre_sym.steady", "Operating points"),
    ("lpre_sym.linear", "Linearisation, modes, frequency response"),
    ("lpre_sym.spectrum", "The exact spectrum"),
    ("lpre_sym.stability", "Stability certificates"),
    ("lpre_sym.margins", "Gain and phase margins"),
    ("lpre_sym.methods", "Integration methods and step advice"),
    ("lpre_sym.multistep", "Linear multistep methods"),
    ("lpre_sym.stepper", "Steppers"),
    ("lpre_sym.simulate", "Transients"),
    ("lpre_sym.codegen", "C code"),
    ("lpre_sym.fmu", "FMI export"),
    ("lpre_sym.sweep", "Sweeps"),
    ("lpre_sym.plots", "Figures"),
    ("lpre_sym.elements", "The element library"),
    ("lpre_sym.errors", "Errors and warnings"),
]


def public_names():
    """``(module, [(name, object)])`` for every name of ``lpre_sym.__all__``, in section order."""
    import lpre_sym

    groups = defaultdict(list)
    for name in sorted(lpre_sym.__all__):
        obj = getattr(lpre_sym, name)
        module = getattr(obj, "__module__", None) if (inspect.isclass(obj) or callable(obj)) else None
        if not module or not module.startswith("lpre_sym"):
            module = lpre_sym._LAZY.get(name) if hasattr(lpre_sym, "_LAZY") else None
            module = f"lpre_sym.{module}" if module else "lpre_sym"
        groups[module].append((name, obj))
    order = [m for m, _ in SECTIONS if m in groups] + sorted(m for m in groups if m not in dict(SECTIONS))
    return [(m, groups[m]) for m in order]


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
        titles = dict(SECTIONS)
        lines = []
        for module, members in public_names():
            title = titles.get(module, module)
            lines += [title, "-" * len(title), "", f"From ``{module}``.", ""]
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
