"""Sphinx configuration of the sklearn-scenecrf documentation.

Build (from the repository root, no network needed)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The API reference is written at configuration time from
``sklearn_scenecrf.__all__`` (``docs/sphinxext/api_page.py`` writes
``docs/modules/generated/api.rst``), so that a name added to the package is
documented without editing a list by hand.
"""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# the package from this checkout, also when it is not installed
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "sphinxext"))
# worker processes of the gallery examples import the package too
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])

import sklearn_scenecrf  # noqa: E402

project = "sklearn-scenecrf"
author = "sklearn-scenecrf developers"
copyright = "sklearn-scenecrf developers"  # noqa: A001
version = release = sklearn_scenecrf.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",  # MathJax is loaded by the reader's browser, not at build time
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "sphinxext"]
root_doc = "index"
default_role = "literal"

autosummary_generate = True
autodoc_typehints = "none"
autodoc_member_order = "groupwise"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
# no intersphinx: the build must not need the network


def _skip_member(app, what, name, obj, skip, options):
    # scikit-learn adds set_*_request methods for metadata routing; their
    # docstrings point at scikit-learn's own user guide
    if name.startswith("set_") and name.endswith("_request"):
        return True
    return None


# -- the API reference, generated from __all__ ---------------------------------
from api_page import write_api_page  # noqa: E402  (docs/sphinxext)

write_api_page(DOCS / "modules" / "generated" / "api.rst")

# -- sphinx-gallery ------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": "/plot_",
    "within_subsection_order": "gallery_order.ExampleOrder",
    "backreferences_dir": "modules/generated/backreferences",
    "doc_module": ("sklearn_scenecrf",),
    "reference_url": {"sklearn_scenecrf": None},
    "remove_config_comments": True,
    "show_memory": False,
    "min_reported_time": 5,
    "abort_on_example_error": False,
    "only_warn_on_example_error": False,
    "matplotlib_animations": False,
}

# -- HTML ------------------------------------------------------------------------
try:
    import pydata_sphinx_theme  # noqa: F401

    html_theme = "pydata_sphinx_theme"
    html_theme_options = {
        "navigation_with_keys": False,
        "show_toc_level": 2,
        "secondary_sidebar_items": ["page-toc"],
        "footer_start": ["copyright"],
        "footer_end": [],
    }
except ImportError:  # pragma: no cover - the theme is in the docs extra
    html_theme = "alabaster"
html_title = f"sklearn-scenecrf {release}"
html_static_path = []
html_show_sourcelink = False


def setup(app):
    app.connect("autodoc-skip-member", _skip_member)
