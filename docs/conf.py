"""Sphinx configuration of the API reference (docs/reference/) and the guides beside it.

Build it from the repository root with
``python -m sphinx -W --keep-going -b html docs docs/_build/html``; the test suite builds it the
same way (tests/test_api_reference.py), so a docstring numpydoc cannot parse fails a test.
"""

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
# the checkout being documented, ahead of any installed copy of the package
sys.path[:0] = [str(DOCS.parent), str(DOCS / "_ext")]

import imusim  # noqa: E402

project = "imu-testbench"
release = version = imusim.__version__

extensions = [
    "sphinx.ext.autodoc",
    "numpydoc",
    "myst_parser",
    "imusim_registry",  # docs/_ext: the estimator and `import imusim` pages, generated
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
templates_path: list[str] = []

# Every public name is documented where it is defined; numpydoc's member tables and autosummary
# stubs would only repeat them.
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
# Docstrings write ``code`` and the prose cross-references (:func:, :class:) themselves.
numpydoc_xref_param_type = False

autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the docstrings state shapes and units; the annotations repeat less
autodoc_default_options = {"exclude-members": "__init__, __new__"}

# A docstring's literal blocks are its math, not Python; the guides' code blocks name their language.
highlight_language = "none"

# the guides' headings as link targets (``conventions.md#frames-and-angles``)
myst_heading_anchors = 3

html_theme = "alabaster"
html_title = "imu-testbench"
