"""Model files: a fitted estimator saved with what is needed to trust it later.

:func:`save_model` writes a joblib file holding a record: the versions of
sklearn-scenecrf, scikit-learn, numpy and Python that wrote it, the time, the
classes, the feature names and any extra entries, and the estimator itself,
pickled on its own inside the record.  :func:`load_model` reads the record
first and checks the versions *before* it unpickles the estimator, so a model
from an incompatible release fails with a :class:`ModelVersionError` that
names both versions, not with whatever the unpickling of changed classes
would raise.

The compatibility rule: a model loads into the sklearn-scenecrf release with
the same major and minor version as the one that wrote it (0.1.0 reads
0.1.x); any other release refuses it, as it refuses a record format newer
than its own (:data:`FORMAT_VERSION`).  A different scikit-learn or numpy
release only warns.  A :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier`
also carries its package version in its pickled state, so the same rule
holds for a plain ``joblib.dump``/``pickle`` of it or of a pipeline
containing it.

A damaged file (truncated, corrupted bytes, not a model file at all) raises
a ValueError saying so.  Unpickling runs code from the file: load only model
files you trust.
"""

import datetime
import hashlib
import io
import pickle
import platform
import re
import warnings
from pathlib import Path

import numpy as np

from .. import _version
from ..utils._moved import MovedModuleWarning

__all__ = ["save_model", "load_model", "check_model_version", "ModelVersionError",
           "MODEL_FORMAT", "FORMAT_VERSION"]

#: The ``format`` entry of every model file.
MODEL_FORMAT = "sklearn-scenecrf model"
#: The layout of the record this release writes (and the newest it reads).
#: 1: the estimator inline under ``"pipeline"`` (``scenecrf train`` of 0.1.0);
#: 2: the estimator pickled separately, read after the version check.
FORMAT_VERSION = 2

# entries of the record that save_model writes itself
_RESERVED = ("format", "format_version", "version", "sklearn_version", "numpy_version",
             "python_version", "created", "estimator_class", "classes", "n_features_in",
             "feature_names", "edge_feature_names", "estimator", "estimator_pickle",
             "estimator_sha256", "pipeline")


class ModelVersionError(ValueError):
    """A model was written by a sklearn-scenecrf release this one cannot read.

    Raised by :func:`load_model` and by unpickling a
    :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` (``joblib.load``,
    ``pickle.load``); the message names both releases.  See
    :func:`check_model_version` for the rule.

    Examples
    --------
    >>> from sklearn_scenecrf import ModelVersionError, check_model_version
    >>> try:
    ...     check_model_version("0.0.9", current="0.1.0")
    ... except ModelVersionError as exc:
    ...     print(exc)  # doctest: +ELLIPSIS
    the model was written by sklearn-scenecrf 0.0.9; this is sklearn-scenecrf 0.1.0, ...
    """


def _current_version():
    # read at call time, so that a test can stand in another release
    return _version.__version__


def _release(version):
    """``(major, minor)`` of a version string, or None if it has none."""
    m = re.match(r"^\s*v?(\d+)\.(\d+)", str(version))
    return (int(m.group(1)), int(m.group(2))) if m else None


def check_model_version(version, *, current=None, what="the model"):
    """Refuse a model written by an incompatible sklearn-scenecrf release.

    The rule: a model is read by the releases with the same major and minor
    version as the one that wrote it (``0.1.0`` reads ``0.1.x``).

    Parameters
    ----------
    version : str
        The release that wrote the model.
    current : str, default=None
        The release reading it; default this one.
    what : str, default="the model"
        How the message names the model (a file name, say).

    Raises
    ------
    ModelVersionError
        If the major or minor versions differ, or ``version`` is not a
        version.

    Examples
    --------
    >>> from sklearn_scenecrf import check_model_version
    >>> check_model_version("0.1.3", current="0.1.0")  # same 0.1 release line: fine
    """
    current = _current_version() if current is None else current
    saved, here = _release(version), _release(current)
    if saved is not None and saved == here:
        return
    if saved is None:
        hint = "which is not a release version: the record is damaged or not ours"
        raise ModelVersionError(
            f"{what} was written by sklearn-scenecrf {version!r}, {hint}; this is "
            f"sklearn-scenecrf {current}")
    raise ModelVersionError(
        f"{what} was written by sklearn-scenecrf {version}; this is sklearn-scenecrf "
        f"{current}, which reads models of {here[0]}.{here[1]}.x only: load it with "
        f"sklearn-scenecrf {saved[0]}.{saved[1]}.x, or train it again")


def _py(v):
    """numpy scalars as Python ones (a record readable without this package)."""
    return v.item() if isinstance(v, np.generic) else v


def _final_step(estimator):
    steps = getattr(estimator, "steps", None)
    return steps[-1][1] if steps else estimator


def _feature_names(estimator):
    """Node and edge feature names from the front end of a pipeline, if any."""
    node = edge = None
    for _, step in getattr(estimator, "steps", None) or []:
        if node is None and type(step).__name__ == "NodeFeaturizer" \
                and hasattr(step, "get_feature_names_out"):
            try:
                node = [str(n) for n in step.get_feature_names_out()]
            except Exception:  # noqa: BLE001 - an unfitted or odd step: no names
                node = None
        names = getattr(step, "edge_feature_names_", None)
        if edge is None and isinstance(names, dict):
            edge = {str(t): [str(n) for n in v] for t, v in names.items()}
    return node, edge


def save_model(path, estimator, **info):
    """Write a fitted estimator and what it was trained with to a joblib file.

    Parameters
    ----------
    path : str or Path
        The file to write (conventionally ``.joblib``); its directory must
        exist.
    estimator : estimator
        Fitted: a :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` or a
        pipeline ending in one (any fitted estimator with ``classes_`` at
        its end works).
    **info
        Extra entries for the record (JSON-like values: a description, the
        training settings, ...), returned by :func:`load_model` as they are.

    Returns
    -------
    path : Path

    Raises
    ------
    sklearn.exceptions.NotFittedError
        If the estimator (its last step) is not fitted.
    ValueError
        If an ``info`` key is one the record uses itself.

    Notes
    -----
    The record (a dict) holds ``format`` (:data:`MODEL_FORMAT`),
    ``format_version`` (:data:`FORMAT_VERSION`), ``version`` (of
    sklearn-scenecrf), ``sklearn_version``, ``numpy_version``,
    ``python_version``, ``created`` (UTC, ISO 8601), ``estimator_class``,
    ``classes`` (as Python values), ``n_features_in``, ``feature_names``
    (the node features of the pipeline's
    :class:`~sklearn_scenecrf.NodeFeaturizer`, else None),
    ``edge_feature_names`` (by edge-feature type, from its
    :class:`~sklearn_scenecrf.EdgeGraphBuilder`, else None), the ``info``
    entries, and the estimator, pickled separately with its SHA-256.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from sklearn_scenecrf import (ParsimoniousMRFClassifier, load_model,
    ...                               make_scene_graphs, save_model)
    >>> graphs = make_scene_graphs(n_scenes=4, random_state=0)
    >>> clf = ParsimoniousMRFClassifier(C=10.0, potentials="node_only").fit(graphs)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "model.joblib"
    >>> _ = save_model(path, clf, note="four synthetic scenes")
    >>> record = load_model(path)
    >>> record["note"], record["classes"] == clf.classes_.tolist()
    ('four synthetic scenes', True)
    >>> all(np.array_equal(a, b) for a, b in
    ...     zip(record["estimator"].predict(graphs), clf.predict(graphs)))
    True
    """
    import joblib
    import sklearn
    from sklearn.utils.validation import check_is_fitted

    clash = sorted(set(info) & set(_RESERVED))
    if clash:
        raise ValueError(f"save_model: {clash} are entries of the record itself; "
                         "give the extra information other names")
    final = _final_step(estimator)
    check_is_fitted(final)
    classes = getattr(final, "classes_", None)
    node, edge = _feature_names(estimator)
    blob = pickle.dumps(estimator, protocol=pickle.HIGHEST_PROTOCOL)
    record = {
        "format": MODEL_FORMAT, "format_version": FORMAT_VERSION,
        "version": _current_version(), "sklearn_version": sklearn.__version__,
        "numpy_version": np.__version__, "python_version": platform.python_version(),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "estimator_class": f"{type(estimator).__module__}.{type(estimator).__qualname__}",
        "classes": None if classes is None else [_py(c) for c in classes],
        "n_features_in": _py(getattr(final, "n_features_in_", None)),
        "feature_names": node, "edge_feature_names": edge,
    }
    record.update(info)
    record["estimator_sha256"] = hashlib.sha256(blob).hexdigest()
    record["estimator_pickle"] = blob
    path = Path(path)
    joblib.dump(record, path, compress=3)
    return path


def _damaged(path, why):
    return ValueError(f"{path} is not a sklearn-scenecrf model file, or it is damaged "
                      f"({why}); write one with save_model or `scenecrf train`")


def _check_sklearn(record, path):
    """Warn (once, in our words) when scikit-learn or numpy differ from the writer's."""
    import sklearn

    notes = []
    for name, saved, here in (("scikit-learn", record.get("sklearn_version"), sklearn.__version__),
                              ("numpy", record.get("numpy_version"), np.__version__)):
        if saved is not None and _release(saved) != _release(here):
            notes.append(f"{name} {saved} (this is {here})")
    if notes:
        warnings.warn(f"{path} was written with {' and '.join(notes)}; it loads, but "
                      "its predictions may differ: check them, or train it again",
                      UserWarning, stacklevel=3)


def load_model(path):
    """Read a model file written by :func:`save_model`.

    The record is read and its versions checked before the estimator is
    unpickled.  Unpickling runs code from the file: load only model files
    you trust.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    record : dict
        The entries :func:`save_model` wrote (see its Notes) with the
        estimator under ``"estimator"``.

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    ModelVersionError
        If the file was written by an incompatible sklearn-scenecrf release
        (another major.minor version, see :func:`check_model_version`) or in
        a newer record format; the message names both releases.
    ValueError
        If the file is not a model file, or is truncated or corrupted.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from sklearn_scenecrf import load_model
    >>> bad = pathlib.Path(tempfile.mkdtemp()) / "bad.joblib"
    >>> _ = bad.write_bytes(b"not a model")
    >>> try:
    ...     load_model(bad)
    ... except ValueError as exc:
    ...     print("not a sklearn-scenecrf model file" in str(exc))
    True
    """
    import joblib

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such model file: {path}")
    if not path.is_file():
        raise ValueError(f"{path} is not a file")
    try:
        with warnings.catch_warnings():
            # a format-1 file holds the estimator inline: scikit-learn's own
            # version warnings are replaced by ours below
            warnings.simplefilter("ignore")
            record = joblib.load(path)
    except ModelVersionError as exc:  # a format-1 file's classifier refused itself
        raise ModelVersionError(f"{path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - foreign or broken bytes raise many kinds
        text = str(exc).lower()
        why = ("truncated or corrupted" if isinstance(exc, (EOFError, OSError))
               or any(w in text for w in ("compress", "truncat", "exhausted", "zlib"))
               else "it cannot be unpickled")
        raise _damaged(path, f"{why}: {type(exc).__name__}: {exc}") from None
    if not isinstance(record, dict) or record.get("format") != MODEL_FORMAT:
        if hasattr(record, "predict"):
            raise _damaged(path, f"it holds a bare {type(record).__name__}, no model "
                                 "record: was it written by joblib.dump? joblib.load reads it")
        raise _damaged(path, "no model record in it")
    fv = record.get("format_version", 1)
    version = record.get("version")
    if not isinstance(fv, int) or fv < 1:
        raise _damaged(path, f"bad format_version {fv!r}")
    if fv > FORMAT_VERSION:
        raise ModelVersionError(
            f"{path} was written in model format {fv} by sklearn-scenecrf {version}; this "
            f"is sklearn-scenecrf {_current_version()}, which reads formats up to "
            f"{FORMAT_VERSION}: upgrade sklearn-scenecrf to read it")
    check_model_version(version, what=str(path))
    if fv == 1:
        record["estimator"] = record.pop("pipeline", None)
    else:
        blob = record.pop("estimator_pickle", None)
        if not isinstance(blob, bytes):
            raise _damaged(path, "the record holds no estimator")
        if hashlib.sha256(blob).hexdigest() != record.get("estimator_sha256"):
            raise _damaged(path, "the estimator's bytes do not match their checksum: "
                                 "corrupted")
        _check_sklearn(record, path)
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", category=_inconsistent_version_warning())
                # a file of the flat 0.1 layout names its classes by the old paths
                warnings.filterwarnings("ignore", category=MovedModuleWarning)
                record["estimator"] = pickle.load(io.BytesIO(blob))
        except ModelVersionError as exc:
            raise ModelVersionError(f"{path}: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - classes missing or changed here
            raise ValueError(
                f"the estimator in {path} cannot be unpickled ({type(exc).__name__}: "
                f"{exc}); it was written with sklearn-scenecrf {version}, scikit-learn "
                f"{record.get('sklearn_version')} and numpy {record.get('numpy_version')}"
            ) from None
    if not hasattr(record.get("estimator"), "predict"):
        raise _damaged(path, "the record's estimator cannot predict")
    return record


def _inconsistent_version_warning():
    try:
        from sklearn.exceptions import InconsistentVersionWarning
    except ImportError:  # scikit-learn < 1.3
        return UserWarning
    return InconsistentVersionWarning
