"""Sphinx configuration of flfalcon's documentation site.

Build it with ``pip install ".[docs]"`` and
``sphinx-build -W --keep-going -b html docs docs/_build/html``. The build needs no network:
the tutorials (MyST-NB text notebooks) run on this machine, and the concept figures are drawn
by ``docs/concept_figures.py`` at build time.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # concept_figures

import flfalcon  # noqa: E402

project = "flfalcon"
author = "flfalcon developers"
copyright = "flfalcon developers, MIT licence"
release = flfalcon.__version__
version = release

extensions = [
    "myst_nb",  # MyST Markdown pages and executed text notebooks (it loads myst_parser)
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]

# .rst first: autosummary writes its generated pages with the first suffix.
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb"}
templates_path = ["_templates"]
root_doc = "index"
exclude_patterns = [
    "_build",
    "Thumbs.db",
    ".DS_Store",
    # Data and scripts beside the pages: tables the pages include or link, not pages.
    "figures/**",
    "results/**",
    "experiments/**",
    "_generated/**",
]

# -- MyST
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist", "attrs_inline"]
myst_heading_anchors = 3
suppress_warnings = []

# -- MyST-NB: every tutorial runs during the build; unchanged ones come from the cache in the
# build directory (``docs/_build/.jupyter_cache``). A failing cell fails the build.
nb_execution_mode = "cache"
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_in_temp = True  # files a page writes (model.npz, progress.csv) stay out of docs/
nb_execution_show_tb = True
nb_merge_streams = True

# -- autodoc / autosummary / napoleon
autosummary_generate = True
autosummary_imported_members = False
autosummary_ignore_module_all = False  # a module's __all__ is its public API
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_class_signature = "separated"
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False
napoleon_use_ivar = True  # Attributes sections as fields, not a second object description
autodoc_inherit_docstrings = False  # gymnasium.Env's own step/reset texts are not ours

# -- HTML
html_theme = "furo"
html_title = f"flfalcon {release}"
html_static_path = ["_static"]
html_last_updated_fmt = None


def _draw_concept_figures(app) -> None:
    import concept_figures

    concept_figures.draw_all(HERE / "_generated")


_LITERAL = re.compile(r"(``.*?``)")


def _escape_bars(line: str) -> str:
    """``|x|`` (a norm) is a substitution reference in reStructuredText: escape bars outside
    inline literals. Grid-table rows (``+---+``, ``| a | b |``) keep theirs."""
    stripped = line.strip()
    if stripped.startswith("+") or (len(stripped) > 1 and stripped[0] == stripped[-1] == "|"):
        return line
    parts = _LITERAL.split(line)
    return "".join(p if k % 2 else p.replace("|", "\\|") for k, p in enumerate(parts))


def _markdown_sections(lines: list[str]) -> list[str]:
    """The environments' docstrings follow Gymnasium's manual layout, written in Markdown
    (``## Description``, fenced code): read those parts as reStructuredText."""
    out, fence = [], False
    for line in lines:
        stripped = line.strip()
        if stripped.startswith("```"):
            if not fence:
                language = stripped[3:] or "text"
                out += ["", f".. code-block:: {language}", ""]
            else:
                out.append("")
            fence = not fence
            continue
        if fence:
            out.append("   " + line)
            continue
        if stripped.startswith("## "):
            out += ["", f".. rubric:: {stripped[3:]}", ""]
            continue
        if (
            stripped.startswith("- ")
            and out
            and out[-1].strip()
            and not out[-1].lstrip().startswith("- ")
            and not out[-1].startswith(" ")
        ):
            out.append("")
        out.append(_escape_bars(line))
    return out


def _docstring_to_rst(app, what, name, obj, options, lines) -> None:
    lines[:] = _markdown_sections(lines)


_ATTRIBUTE_TEXT: dict[str, list[str]] = {}


def _keep_attribute_text(app, what, name, obj, options, lines) -> None:
    """napoleon reads an attribute docstring's first line as ``type: description``; ours are
    plain descriptions that may hold a colon ("ρ¹, the state vigilance, in [0, 1]: ..."). Keep
    an attribute's text before napoleon runs, and put it back after it."""
    if what == "attribute":
        _ATTRIBUTE_TEXT[name] = list(lines)


def _restore_attribute_text(app, what, name, obj, options, lines) -> None:
    if what == "attribute" and name in _ATTRIBUTE_TEXT:
        lines[:] = _markdown_sections(_ATTRIBUTE_TEXT.pop(name))


def setup(app):
    app.connect("builder-inited", _draw_concept_figures)
    app.connect("autodoc-process-docstring", _keep_attribute_text, priority=100)
    app.connect("autodoc-process-docstring", _docstring_to_rst)
    app.connect("autodoc-process-docstring", _restore_attribute_text, priority=900)
