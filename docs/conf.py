"""Sphinx configuration of the relvis-warp documentation site.

Build it from the repository root (the ``docs`` extra):

    sphinx-build -W --keep-going -b html docs docs/_build/html

``-b doctest`` runs the code blocks of the pages that are written as doctests.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
from pathlib import Path

from docutils import nodes
from sphinx.util.docutils import SphinxDirective

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # document the checkout, not an installed copy

import relvis_warp  # noqa: E402

project = "relvis-warp"
author = "relvis-warp developers"
copyright = "2025, relvis-warp developers"  # noqa: A001 (Sphinx's name)
release = version = getattr(relvis_warp, "__version__", "0.1.0")

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.doctest",
    "sphinx.ext.viewcode",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path: list[str] = []

# MyST: heading anchors so that pages can link to sections (``page.md#section``); ``$...$`` stays literal text.
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

# autodoc: the members a module lists in ``__all__`` (autodoc's default when ``__all__`` exists), in that order.
autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
# No mocked imports: every documented module imports without its optional extras (they are imported lazily), and
# a mocked torch would make the modules that probe for it believe it is installed.

# napoleon: Google-style docstrings (``Args:``, ``Returns:``, ``Raises:``).
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True
napoleon_attr_annotations = True

# Cross-references inside docstrings that do not resolve (relative names such as :func:`run`) are plain text,
# not warnings: the site does not run nitpicky.
nitpicky = False

# The doctest builder: pages written as doctests run with these names defined.
doctest_global_setup = """
import numpy as np
import relvis_warp as rv
try:
    import vector
except ImportError:
    vector = None
try:
    from scipy.spatial.transform import Rotation
except ImportError:
    Rotation = None
import cv2
"""

html_theme = "alabaster"
html_title = "relvis-warp"
html_static_path: list[str] = []
html_theme_options = {"description": "Warp kernels for relativistic image processing", "fixed_sidebar": True}


class RelvisHelp(SphinxDirective):
    """``.. relvis-help:: run``: the ``relvis`` command's own ``--help`` text, taken at build time.

    The text is what ``relvis SUBCOMMAND --help`` prints (100 columns), so the page never drifts from the parser.
    """

    required_arguments = 0
    optional_arguments = 1

    def run(self):
        from relvis_warp import cli

        argv = [*self.arguments, "--help"]
        buf = io.StringIO()
        old = os.environ.get("COLUMNS")
        os.environ["COLUMNS"] = "100"
        try:
            with contextlib.redirect_stdout(buf), contextlib.suppress(SystemExit):
                cli.main(argv)
        finally:
            if old is None:
                os.environ.pop("COLUMNS", None)
            else:
                os.environ["COLUMNS"] = old
        text = buf.getvalue().rstrip()
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return [block]


_LITERAL = re.compile(r"(``.+?``|`[^`]+`|:[a-z:]+:`[^`]+`)")


def _escape_bars(line: str) -> str:
    """``|`` outside literals and roles, escaped: the docstrings write ``|beta|`` for a magnitude."""
    parts = _LITERAL.split(line)
    return "".join(part if i % 2 else part.replace("|", "\\|") for i, part in enumerate(parts))


def plain_bars(app, what, name, obj, options, lines):
    """autodoc-process-docstring: the docstrings are plain text that uses ``|x|`` for magnitudes and norms.

    reStructuredText reads ``|x|`` as a substitution reference (an error for every ``|beta|``). The docstrings are
    written for ``help()`` first, so instead of rewriting them the site escapes each ``|`` that is outside inline
    literals, roles, literal blocks (after ``::``) and doctest lines, and the bar is shown as written.
    """
    literal_indent = None  # inside a literal block: the indent of the line that opened it
    doctest = False  # inside a doctest block: from a ``>>>`` line to the next blank line
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None:
            if not stripped or indent > literal_indent:
                continue
            literal_indent = None
        doctest = bool(stripped) and (doctest or stripped.startswith(">>>"))
        if doctest:
            continue
        lines[i] = _escape_bars(line)
        if stripped.endswith("::"):
            literal_indent = indent


def setup(app):
    app.add_directive("relvis-help", RelvisHelp)
    app.connect("autodoc-process-docstring", plain_bars)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
