"""The module paths of the flat 0.1 layout, kept working with a FutureWarning.

``import sklearn_scenecrf.classifier`` (or ``from sklearn_scenecrf.qpbo
import icm``) finds the module that holds that code now and warns once with
its new public path.  Model files pickled by the flat layout name these
paths; :func:`~sklearn_scenecrf.load_model` reads them without the warning.
"""

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: old module -> (implementation module now, the public path to import from)
MOVED = {
    "scene": ("pointcloud._scene", "pointcloud"),
    "io": ("pointcloud._io", "pointcloud"),
    "simulate": ("pointcloud._simulate", "pointcloud"),
    "segmentation": ("pointcloud._segmentation", "pointcloud"),
    "graph": ("graphs._graph", "graphs"),
    "hog": ("features._hog", "features"),
    "binning": ("features._binning", "features"),
    "stacking": ("features._stacking", "features"),
    "energy": ("crf._energy", "crf"),
    "potentials": ("crf._potentials", "crf"),
    "attributes": ("crf._attributes", "crf"),
    "mip": ("inference._mip", "inference"),
    "qpbo": ("inference._qpbo", "inference"),
    "message_passing": ("inference._message_passing", "inference"),
    "cutting_plane": ("learning._cutting_plane", "learning"),
    "learners": ("learning._learners", "learning"),
    "oracles": ("learning._oracles", "learning"),
    "classifier": ("model._classifier", "model"),
    "reproduce": ("experiments._table1", "experiments"),
    "datasets.cornell": ("datasets._cornell", "datasets"),
    "datasets.synthetic": ("datasets._synthetic", "datasets"),
}
_PKG = __name__.split(".")[0]


class MovedModuleWarning(FutureWarning):
    """A module of the flat 0.1 layout was imported by its old path."""


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if fullname.startswith(_PKG + ".") and fullname[len(_PKG) + 1:] in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        impl, public = MOVED[spec.name[len(_PKG) + 1:]]
        warnings.warn(f"{spec.name} has moved: import from {_PKG}.{public} (the old path "
                      "will be removed in a future release)", MovedModuleWarning, stacklevel=2)
        return importlib.import_module(f"{_PKG}.{impl}")

    def exec_module(self, module):
        pass  # the module is the one already loaded


def install():
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
