"""Sphinx configuration of the lpre_sym documentation (``make docs``)."""

import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, ROOT)                                   # this checkout's lpre_sym, not an installed one
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")

import lpre_sym  # noqa: E402

project = "lpre_sym"
author = "the lpre_sym developers"
copyright = "the lpre_sym developers"
version = release = lpre_sym.__version__

extensions = [
    "sphinx.ext.autodoc",
    "numpydoc",
    "lpre_api",
]

root_doc = "index"
highlight_language = "none"          # plain :: blocks are shell lines or C prototypes; Python is marked
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path = []
html_static_path = []
html_theme = "alabaster"
html_title = f"lpre_sym {release}"
html_theme_options = {"page_width": "1160px", "sidebar_width": "230px"}

autodoc_member_order = "bysource"
autodoc_typehints = "none"            # the numpydoc sections carry the types
numpydoc_show_class_members = False   # members are documented by autodoc's :members: instead
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
