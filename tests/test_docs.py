"""The documentation: docstring examples run, numpydoc sections parse, the docs build.

The build runs every gallery example, a few minutes on two cores; set
``SCENECRF_SKIP_DOCS_BUILD=1`` to leave it out of a quick local run.
"""

import doctest
import importlib
import importlib.util
import inspect
import io
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import sklearn_scenecrf

ROOT = Path(__file__).resolve().parents[1]

# the modules whose docstrings these tests hold to the numpydoc conventions
MODULES = [
    "sklearn_scenecrf.pointcloud._scene", "sklearn_scenecrf.pointcloud._io",
    "sklearn_scenecrf.pointcloud._simulate", "sklearn_scenecrf.pointcloud._segmentation",
    "sklearn_scenecrf.features._featurizers", "sklearn_scenecrf.features._hog",
    "sklearn_scenecrf.features._binning", "sklearn_scenecrf.features._stacking",
    "sklearn_scenecrf.graphs._graph", "sklearn_scenecrf.metrics._scores",
    "sklearn_scenecrf.crf._attributes", "sklearn_scenecrf.crf._energy",
    "sklearn_scenecrf.crf._potentials", "sklearn_scenecrf.datasets._cornell",
    "sklearn_scenecrf.datasets._synthetic", "sklearn_scenecrf.model._classifier",
    "sklearn_scenecrf.model._pipeline", "sklearn_scenecrf.inference._registry",
    "sklearn_scenecrf.inference._mip", "sklearn_scenecrf.inference._message_passing",
    "sklearn_scenecrf.inference._qpbo", "sklearn_scenecrf.plotting._plots",
    "sklearn_scenecrf.plotting._viewer", "sklearn_scenecrf.metrics._points",
    "sklearn_scenecrf.model._selection", "sklearn_scenecrf.pointcloud._organised",
    "sklearn_scenecrf.graphs._points", "sklearn_scenecrf.model._points",
    "sklearn_scenecrf.pointcloud._gravity", "sklearn_scenecrf.pointcloud._formats",
    "sklearn_scenecrf.search._objects", "sklearn_scenecrf.persistence._model_files",
]


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    out = io.StringIO()
    for test in finder.find(module, name, globs={}):
        runner.run(test, out=out.write)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, out.getvalue()


def _public_callables():
    """Every class and function of ``__all__`` that one of MODULES defines."""
    for name in sklearn_scenecrf.__all__:
        obj = getattr(sklearn_scenecrf, name)
        if (inspect.isclass(obj) or inspect.isfunction(obj)) and obj.__module__ in MODULES:
            yield name, obj


def test_every_public_callable_is_checked():
    # a public object from a module missing in MODULES would escape the checks
    missed = [name for name in sklearn_scenecrf.__all__
              if (inspect.isclass(obj := getattr(sklearn_scenecrf, name))
                  or inspect.isfunction(obj)) and obj.__module__ not in MODULES]
    assert not missed, f"add their modules to MODULES: {missed}"


@pytest.mark.parametrize("name,obj", list(_public_callables()))
def test_public_docstrings_have_examples(name, obj):
    docscrape = pytest.importorskip("numpydoc.docscrape", reason="numpydoc is not installed")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an unknown or malformed section warns
        doc = docscrape.NumpyDocString(inspect.getdoc(obj) or "")
    assert doc["Summary"], f"{name} has no summary line"
    assert any(">>>" in line for line in doc["Examples"]), f"{name} has no Examples section"


def test_api_reference_lists_all():
    """The API page is written from ``__all__``: nothing public is left out."""
    pytest.importorskip("sphinx", reason="sphinx is not installed: pip install -e '.[docs]'")
    spec = importlib.util.spec_from_file_location(
        "api_page", ROOT / "docs" / "sphinxext" / "api_page.py")
    api_page = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(api_page)
    listed = {line.strip() for line in api_page.api_page_text().splitlines()}
    for name in sklearn_scenecrf.__all__:
        if name == "__version__":
            continue
        obj = getattr(sklearn_scenecrf, name)
        if inspect.isclass(obj) or inspect.isroutine(obj):
            assert name in listed, f"{name} is missing from the API reference"
        else:
            assert any(line.endswith(f".{name}") for line in listed), name


@pytest.mark.slow
def test_docs_build(tmp_path):
    """``python -m sphinx -W --keep-going -b html docs ...`` ends without a warning."""
    for mod in ("sphinx", "numpydoc", "sphinx_gallery"):
        pytest.importorskip(mod, reason=f"{mod} is not installed: pip install -e '.[docs]'")
    if os.environ.get("SCENECRF_SKIP_DOCS_BUILD"):
        pytest.skip("SCENECRF_SKIP_DOCS_BUILD is set")
    # build a copy, so that a build in the work tree is left alone
    skip = shutil.ignore_patterns("_build", "generated", "auto_examples", "__pycache__")
    shutil.copytree(ROOT / "docs", tmp_path / "docs", ignore=skip)
    shutil.copytree(ROOT / "examples", tmp_path / "examples", ignore=skip)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(tmp_path / "docs"), str(tmp_path / "html")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-20000:]
    assert "WARNING" not in log, log[-20000:]
    assert (tmp_path / "html" / "auto_examples" / "plot_quick_start.html").is_file()
