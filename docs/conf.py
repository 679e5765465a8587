"""Sphinx configuration of the documentation site (build: see the README).

Markdown pages through MyST, the furo theme, the API reference from the docstrings (numpydoc
style, rendered by napoleon), and two pages generated at build time so they cannot drift: the
command-line reference from cosim's argparse parser and the FMU reference from the built FMUs'
model descriptions (``_ext/generated_reference.py``).
"""

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

project = "Smart plate co-simulation"
author = "the smartplate-cosim authors"
copyright = "2026, the smartplate-cosim authors"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "generated_reference",
]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_ext"]
root_doc = "index"

# Headings up to level 3 get anchors, so [text](page.md#heading) links are checked.
myst_heading_anchors = 3

napoleon_numpy_docstring = True
napoleon_google_docstring = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
python_use_unqualified_type_names = True

html_theme = "furo"
html_title = "Smart plate co-simulation"
html_static_path = ["_static"]
html_css_files = ["reference.css"]
html_show_sourcelink = False
# Straight quotes: the generated references show the FMUs' and the parser's text as it is.
smartquotes = False
