"""The API reference page, written from ``sklearn_scenecrf.__all__``.

Every public name gets a stub page through autosummary, grouped into sections
by the submodule that defines it; a name from a submodule no section lists goes
under "Other", so nothing public is ever left out.  Edit the tables below, not
the generated ``docs/modules/generated/api.rst``.
"""

import importlib
import inspect
from pathlib import Path

import sklearn_scenecrf

API_SECTIONS = [
    ("Scenes and point-cloud files",
     "A scan is a :class:`Scene` of numpy arrays; it is read from and written to "
     "``.pcd``, ``.ply``, ``.xyz``/``.pts``/``.txt``, ``.npy``, LAS/LAZ files and S3DIS "
     "rooms (written to all but LAS and S3DIS), or simulated; organised RGB-D frames keep "
     "their pixel grid.",
     ["pointcloud._scene", "pointcloud._io", "pointcloud._formats", "pointcloud._simulate",
      "pointcloud._organised", "pointcloud._gravity"]),
    ("The front end: segments, features, context edges",
     "Transformers from scans to :class:`SceneGraph`: over-segmentation, node features "
     "N1-N9, context edges with features E1-E8, and the authors' binning.",
     ["pointcloud._segmentation", "features", "graphs"]),
    ("The model",
     "The Markov random field of the paper's Eq. 2 and its structural SVM.",
     ["model", "crf._potentials"]),
    ("Inference",
     "The labelling problem of one scene and the backends that maximise it.",
     ["crf._energy", "inference"]),
    ("Metrics",
     "Micro and macro precision and recall as the paper defines them; point accuracy and "
     "IoU.",
     ["metrics", "crf._attributes"]),
    ("Finding objects", "Search a labelled scan for an object, as the paper's robot does.",
     ["search"]),
    ("Pictures", "Ground truth beside prediction, confusion matrices, the HTML viewer.",
     ["plotting"]),
    ("Saving models",
     "Model files that load without running code from the file, record the package "
     "version, classes and feature names, and refuse an incompatible release.",
     ["persistence"]),
    ("Data sets", "Synthetic scene graphs and the readers of the authors' Cornell features.",
     ["datasets"]),
]
# module-level constants in __all__ and the module whose ``#:`` comment documents them
API_DATA = {"INFERENCE_METHODS": "inference._registry", "SCORERS": "metrics._scores"}
# helpers that live in submodules only
API_SUBMODULE_ITEMS = [
    ("sklearn_scenecrf.pointcloud", ["OFFICE_CLASSES", "HOME_CLASSES", "OFFICE_OBJECT_PARTS",
                                   "HOME_OBJECT_PARTS"], []),
    ("sklearn_scenecrf.pointcloud", ["SUPPORTED_EXTENSIONS", "UNLABELLED_COLOR"], ["class_colors"]),
    ("sklearn_scenecrf.pointcloud", [], ["OrganisedFrame", "read_organised", "frame_from_rgbd",
                                         "organised_normals", "segment_organised",
                                         "estimate_up", "align_to_gravity"]),
    ("sklearn_scenecrf.features", ["NODE_FEATURE_NAMES", "EDGE_FEATURE_NAMES"], []),
    ("sklearn_scenecrf.features", ["N_HOG"], ["felzenszwalb_hog"]),
    ("sklearn_scenecrf.crf", [], ["JointFeatureMap", "class_pair_mask"]),
    ("sklearn_scenecrf.metrics", ["UNLABELLED"],
     ["micro_precision", "micro_recall", "macro_precision", "macro_recall", "get_scorer",
      "is_unlabelled", "point_accuracy", "per_class_iou", "mean_iou"]),
    ("sklearn_scenecrf.crf", [], ["single_change_scores"]),
    ("sklearn_scenecrf.crf", ["ATTRIBUTES", "OFFICE_ATTRIBUTES", "HOME_ATTRIBUTES"],
     ["attribute_matrix"]),
    ("sklearn_scenecrf.datasets", ["CORNELL_EDGE_FEATURES", "PAPER_EDGE_FEATURES"], []),
    ("sklearn_scenecrf.datasets", [],
     ["read_svmstruct_scene", "read_fold_file", "read_raw_node_features", "read_label_names",
      "read_label_map", "read_object_map", "default_data_dir", "paper_edge_features"]),
]


def _section_of(name, obj):
    mod = API_DATA.get(name) or getattr(obj, "__module__", "") or ""
    parts = mod.split(".")
    if parts[0] != "sklearn_scenecrf" or len(parts) < 2:
        return len(API_SECTIONS)
    for sub in (".".join(parts[1:3]), parts[1]):  # a module of a subpackage, or the subpackage
        for k, (_, _, modules) in enumerate(API_SECTIONS):
            if sub in modules:
                return k
    return len(API_SECTIONS)


def _autosummary(names, prefix=""):
    lines = ["", ".. autosummary::", "   :toctree: .", "   :nosignatures:", ""]
    lines += [f"   {prefix}{n}" for n in names]
    return lines + [""]


# what to say of a constant whose module gives it no ``#:`` comment (autodoc
# would show the docstring of its type instead)
DATA_FALLBACK_DOC = {
    "INFERENCE_METHODS": "Names of the inference backends (``inference=`` and "
                         "``train_inference=``); see :ref:`inference`.",
}


def _autodata(names, module):
    from sphinx.pycode import ModuleAnalyzer

    mod = importlib.import_module(module)
    documented = {name for (_, name) in ModuleAnalyzer.for_module(module).find_attr_docs()}
    # a subpackage re-exports its constants: their ``#:`` comments are in its modules
    docs = {}
    if hasattr(mod, "__path__"):
        for f in sorted(Path(mod.__path__[0]).glob("_*.py")):
            found = ModuleAnalyzer.for_module(f"{module}.{f.stem}").find_attr_docs()
            for (_, name), text in found.items():
                docs.setdefault(name, [line for line in text if line.strip()])
    lines = []
    for n in names:
        value = repr(getattr(mod, n))
        if n not in documented and n in docs:
            lines += ["", f".. py:data:: {module}.{n}"]
            if " at 0x" not in value:
                lines += [f"   :value: {value}"]
            lines += [""] + [f"   {line}" for line in docs[n]]
        elif n in documented:
            lines += ["", f".. autodata:: {module}.{n}"]
            if " at 0x" in value:  # function reprs change every run
                lines += ["   :no-value:"]
        else:
            lines += ["", f".. py:data:: {module}.{n}"]
            if " at 0x" not in value:
                lines += [f"   :value: {value}"]
            lines += ["", "   " + DATA_FALLBACK_DOC.get(n, "")]
    return lines + [""]


def api_page_text():
    """The reST of the API page: every name of ``__all__`` by section, then helpers."""
    names = [n for n in sklearn_scenecrf.__all__ if n != "__version__"]
    sections = [([], []) for _ in range(len(API_SECTIONS) + 1)]
    for n in names:
        obj = getattr(sklearn_scenecrf, n)
        callables, data = sections[_section_of(n, obj)]
        (callables if inspect.isclass(obj) or inspect.isroutine(obj) else data).append(n)
    out = [".. This page is written by docs/sphinxext/api_page.py from "
           "sklearn_scenecrf.__all__; edit api_page.py, not this file.", "", ".. _api:", "",
           "API reference",
           "=============", "", "Everything listed in this first part is importable from "
           "``sklearn_scenecrf`` itself.", "", ".. currentmodule:: sklearn_scenecrf", ""]
    titles = [s[:2] for s in API_SECTIONS] + [("Other", "")]
    for (title, intro), (callables, data) in zip(titles, sections):
        if not callables and not data:
            continue
        out += [title, "-" * len(title), "", intro, ""]
        if callables:
            out += _autosummary(callables)
        for n in data:
            home = API_DATA.get(n)
            module = f"sklearn_scenecrf.{home}" if home else "sklearn_scenecrf"
            out += [f"``sklearn_scenecrf.{n}`` is :data:`{module}.{n}`:"]
            out += _autodata([n], module)
    out += ["Helpers in submodules", "---------------------", "",
            "Constants and functions that are imported from their submodule.", ""]
    for module, data, funcs in API_SUBMODULE_ITEMS:
        if not data and not funcs:
            continue
        out += [f"``{module}``", "~" * (len(module) + 4), ""]
        if funcs:
            out += [f".. currentmodule:: {module}", ""] + _autosummary(funcs)
        out += _autodata(data, module)
    return "\n".join(out) + "\n"


def write_api_page(path):
    """Write :func:`api_page_text` to ``path`` (a pathlib.Path) if it changed."""
    text = api_page_text()
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:  # keep the mtime for incremental builds
        path.write_text(text)
