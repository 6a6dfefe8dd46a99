"""Model files: a fitted estimator saved with what is needed to trust it later.

:func:`save_model` writes a zip archive of two entries: ``record.json``, the
versions of sklearn-scenecrf, scikit-learn, numpy, skops and Python that
wrote it, the time, the classes, the feature names and any extra entries;
and ``estimator.skops``, the estimator in the `skops <https://skops.readthedocs.io>`_
format (JSON describing the objects, arrays in numpy's ``.npy`` format) with
its SHA-256 in the record.  :func:`read_model` reads the record first and
checks the versions, then the checksum, then the types the estimator is
made of, and only then builds the estimator; :func:`load_model` returns the
estimator alone.

What is guaranteed: **loading a file in this format runs no code from the
file**.  The JSON of ``estimator.skops`` names every object's type, and the
file is refused with an :class:`UntrustedModelError` naming the types unless
each one is in :data:`TRUSTED_TYPES` (this package's estimators and the
objects inside them, :class:`sklearn.pipeline.Pipeline`, numpy arrays,
scalars and ``RandomState``, Python's containers) and is read by one of the
skops loaders that only build containers, arrays and objects (no function,
method or ``__reduce__`` call is ever rebuilt).  Nothing is imported or
constructed before that check; the objects are then built with ``__new__``
and their own ``__setstate__``, arrays with ``numpy.load(...,
allow_pickle=False)``.  An estimator holding any other type (a
:class:`~sklearn_scenecrf.SceneGraphStacker` with its forest, a learner
object of your own) cannot be saved in this format: :func:`save_model`
raises a TypeError naming the types.

Files of the legacy format (a joblib pickle, :data:`FORMAT_VERSION` 1 and 2,
sklearn-scenecrf 0.1) are recognised from their first bytes, without
unpickling anything.  Unpickling runs code from the file, so they are read
only with ``trusted=True``, and otherwise refused with an
:class:`UntrustedModelError`; :func:`convert_model` (``scenecrf
convert-model OLD NEW --trusted``) turns a legacy file you trust into one of
the new format once and for all.

The compatibility rule: a model loads into the sklearn-scenecrf release with
the same major and minor version as the one that wrote it (0.1.0 reads
0.1.x); any other release refuses it, as it refuses a record format newer
than its own (:data:`FORMAT_VERSION`), with a :class:`ModelVersionError`
that names both versions, before anything of the estimator is read.  A
different scikit-learn or numpy release only warns.  A
:class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` also carries its
package version in its state, so the same rule holds for a plain
``joblib.dump``/``pickle`` of it or of a pipeline containing it.

A damaged file (truncated, corrupted bytes, a missing entry, a checksum that
does not match, not a model file at all) raises a ValueError naming the file.
"""

import datetime
import hashlib
import io
import json
import pickle
import platform
import re
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .. import _version
from ..utils._atomic import atomic_write_bytes, same_file
from ..utils._moved import MovedModuleWarning

__all__ = ["save_model", "load_model", "read_model", "convert_model", "check_model_version",
           "ModelVersionError", "UntrustedModelError", "MODEL_FORMAT", "FORMAT_VERSION",
           "TRUSTED_TYPES"]

#: The ``format`` entry of every model file.
MODEL_FORMAT = "sklearn-scenecrf model"
#: The layout of the record this release writes (and the newest it reads).
#: 1: a joblib pickle, the estimator inline under ``"pipeline"`` (``scenecrf
#: train`` of 0.1.0); 2: a joblib pickle, the estimator pickled separately,
#: unpickled after the version check; 3: a zip of ``record.json`` and
#: ``estimator.skops``, read without running code from the file.
FORMAT_VERSION = 3
# the pickle formats: read only with trusted=True
_LEGACY_FORMATS = (1, 2)

_RECORD = "record.json"
_ESTIMATOR = "estimator.skops"
# a record is a few kilobytes; refuse to inflate an absurd one
_MAX_RECORD_BYTES = 16 * 2**20

#: The types an ``estimator.skops`` may name, by the module paths of this
#: release (a type that moves must be listed here under its new path).
#: Anything else is refused before it is imported or constructed.
TRUSTED_TYPES = (
    # this package's estimators and what their fitted attributes hold
    "sklearn_scenecrf.pointcloud._segmentation.SceneSegmenter",
    "sklearn_scenecrf.features._featurizers.NodeFeaturizer",
    "sklearn_scenecrf.features._featurizers.EdgeGraphBuilder",
    "sklearn_scenecrf.features._binning.SceneGraphBinner",
    "sklearn_scenecrf.features._binning.QuantileStumpBinner",
    "sklearn_scenecrf.model._classifier.ParsimoniousMRFClassifier",
    "sklearn_scenecrf.crf._potentials.JointFeatureMap",
    "sklearn_scenecrf.crf._potentials.PotentialBlock",
    "sklearn_scenecrf.learning._learners.OneSlackLearner",
    "sklearn_scenecrf.learning._learners.MultiPlaneLearner",
    "sklearn_scenecrf.learning._learners.BCFWLearner",
    # scikit-learn
    "sklearn.pipeline.Pipeline",
    # numpy: arrays, scalars (also as dict-key types), random_state=RandomState(...)
    "numpy.ndarray",
    "numpy.bool", "numpy.bool_", "numpy.str_",
    "numpy.int8", "numpy.int16", "numpy.int32", "numpy.int64",
    "numpy.uint8", "numpy.uint16", "numpy.uint32", "numpy.uint64",
    "numpy.float16", "numpy.float32", "numpy.float64",
    "numpy.random.mtrand.RandomState",
    # Python's containers and scalars (skops names JSON values "builtins.str")
    "builtins.dict", "builtins.list", "builtins.tuple",
    "builtins.str", "builtins.int", "builtins.float", "builtins.bool",
)
_TRUSTED = frozenset(TRUSTED_TYPES)
# a type node is a type the loader calls on a dict key: scalars only
_KEY_TYPES = frozenset(t for t in TRUSTED_TYPES if t.startswith("builtins.") or (
    t.startswith("numpy.") and t.count(".") == 1 and t != "numpy.ndarray")) - {
    "builtins.dict", "builtins.list", "builtins.tuple"}
# the skops loaders that build only containers, arrays and objects (by __new__ and
# their __setstate__): no function, method, partial, operator or __reduce__ call
_LOADERS = frozenset({"ObjectNode", "DictNode", "ListNode", "TupleNode", "JsonNode",
                      "NdArrayNode", "TypeNode", "RandomStateNode", "CachedNode"})

# entries of the record that save_model writes itself
_RESERVED = ("format", "format_version", "version", "sklearn_version", "numpy_version",
             "skops_version", "python_version", "created", "estimator_class", "classes",
             "n_features_in", "feature_names", "edge_feature_names", "estimator",
             "estimator_pickle", "estimator_sha256", "pipeline")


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


class UntrustedModelError(ValueError):
    """A model file was not read because reading it could run code from it.

    Raised by :func:`load_model`, :func:`read_model` and :func:`convert_model`
    without ``trusted=True`` for a file of the legacy pickle format (which
    they recognise without unpickling it), and, whatever ``trusted`` says,
    for a file of the new format whose estimator names a type outside
    :data:`TRUSTED_TYPES` (the message names them; none was imported or
    constructed).

    Examples
    --------
    >>> import pickle, tempfile, pathlib
    >>> from sklearn_scenecrf.persistence import UntrustedModelError, load_model
    >>> old = pathlib.Path(tempfile.mkdtemp()) / "old.joblib"
    >>> _ = old.write_bytes(pickle.dumps({"format": "sklearn-scenecrf model"}))
    >>> try:
    ...     load_model(old)
    ... except UntrustedModelError as exc:
    ...     print("pickle" in str(exc), "trusted=True" in str(exc))
    True True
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


def _json_value(value, where):
    """``value`` as JSON-ready Python (numpy scalars and arrays, tuples as lists)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    value = _py(value)
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value  # NaN and inf too: Python's json reads what it writes
    if isinstance(value, (list, tuple)):
        return [_json_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"save_model: {where} has the key {k!r} "
                                 f"({type(k).__name__}); the record is JSON: keys are str")
            out[k] = _json_value(v, f"{where}[{k!r}]")
        return out
    raise ValueError(f"save_model: {where} is a {type(value).__name__}; the record is JSON: "
                     "give str, numbers, bool, None, and lists and dicts of them")


def _schema_types(schema):
    """The ``(loader, type)`` pairs an ``estimator.skops`` schema names, read as plain JSON."""
    found, stack = set(), [schema]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if "__loader__" in node or "__class__" in node or "__module__" in node:
                loader, cls, mod = (node.get(k) for k in ("__loader__", "__class__",
                                                         "__module__"))
                found.add((str(loader), f"{mod}.{cls}"))
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return found


def _untrusted(schema):
    """Sorted descriptions of what in the schema is not allowed (empty if all is)."""
    bad = set()
    for loader, name in _schema_types(schema):
        if loader not in _LOADERS:
            bad.add(f"{name} (skops loader {loader})")
        elif name not in _TRUSTED or (loader == "TypeNode" and name not in _KEY_TYPES):
            bad.add(name)
    return sorted(bad)


def _skops_schema(blob):
    with zipfile.ZipFile(io.BytesIO(blob)) as z:
        return json.loads(z.read("schema.json"))


def save_model(path, estimator, **info):
    """Write a fitted estimator and what it was trained with to a model file.

    The file is a zip archive holding ``record.json`` and the estimator in
    the skops format (see the module's documentation); loading it runs no
    code from the file.  It is written to a temporary file beside ``path``
    that replaces ``path`` only once complete.

    Parameters
    ----------
    path : str or Path
        The file to write (conventionally ``.skops``); its directory must
        exist.
    estimator : estimator
        Fitted: a :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` or a
        pipeline ending in one, made of the types in :data:`TRUSTED_TYPES`
        (the steps of :func:`~sklearn_scenecrf.make_scene_pipeline` are).
    **info
        Extra entries for the record, JSON values (str, numbers, bool, None,
        lists and dicts with str keys of them; numpy scalars and arrays are
        stored as Python values, tuples as lists), returned by
        :func:`read_model` as stored.

    Returns
    -------
    path : Path

    Raises
    ------
    sklearn.exceptions.NotFittedError
        If the estimator (its last step) is not fitted.
    ValueError
        If an ``info`` key is one the record uses itself, or a value is not
        JSON.
    TypeError
        If the estimator holds objects of a type outside
        :data:`TRUSTED_TYPES` (the message names them): loading refuses
        such a file, so none is written.

    Notes
    -----
    The record holds ``format`` (:data:`MODEL_FORMAT`), ``format_version``
    (:data:`FORMAT_VERSION`), ``version`` (of sklearn-scenecrf),
    ``sklearn_version``, ``numpy_version``, ``skops_version``,
    ``python_version``, ``created`` (UTC, ISO 8601), ``estimator_class``,
    ``classes`` (as Python values), ``n_features_in``, ``feature_names``
    (the node features of the pipeline's
    :class:`~sklearn_scenecrf.NodeFeaturizer`, else None),
    ``edge_feature_names`` (by edge-feature type, from its
    :class:`~sklearn_scenecrf.EdgeGraphBuilder`, else None), the ``info``
    entries, and ``estimator_sha256``, the SHA-256 of ``estimator.skops``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from sklearn_scenecrf import (ParsimoniousMRFClassifier, load_model,
    ...                               make_scene_graphs, save_model)
    >>> graphs = make_scene_graphs(n_scenes=4, random_state=0)
    >>> clf = ParsimoniousMRFClassifier(C=10.0, potentials="node_only").fit(graphs)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "model.skops"
    >>> _ = save_model(path, clf, note="four synthetic scenes")
    >>> again = load_model(path)
    >>> all(np.array_equal(a, b) for a, b in zip(again.predict(graphs), clf.predict(graphs)))
    True
    """
    import sklearn
    import skops
    import skops.io
    from sklearn.utils.validation import check_is_fitted

    clash = sorted(set(info) & set(_RESERVED))
    if clash:
        raise ValueError(f"save_model: {clash} are entries of the record itself; "
                         "give the extra information other names")
    info = {k: _json_value(v, f"the entry {k!r}") for k, v in info.items()}
    final = _final_step(estimator)
    check_is_fitted(final)
    classes = getattr(final, "classes_", None)
    node, edge = _feature_names(estimator)
    try:
        blob = skops.io.dumps(estimator)
    except Exception as exc:  # noqa: BLE001 - skops refuses what it cannot describe
        raise TypeError(f"save_model: the estimator cannot be written in the skops format "
                        f"({type(exc).__name__}: {exc})") from exc
    bad = _untrusted(_skops_schema(blob))
    if bad:
        raise TypeError(
            f"save_model: the estimator holds objects of types a model file may not hold, "
            f"{bad}; a model file holds only the types of "
            "sklearn_scenecrf.persistence.TRUSTED_TYPES (this package's estimators, a "
            "Pipeline of them, numpy arrays and Python containers), the only ones it builds "
            "when it is loaded")
    record = {
        "format": MODEL_FORMAT, "format_version": FORMAT_VERSION,
        "version": _current_version(), "sklearn_version": sklearn.__version__,
        "numpy_version": np.__version__, "skops_version": skops.__version__,
        "python_version": platform.python_version(),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "estimator_class": f"{type(estimator).__module__}.{type(estimator).__qualname__}",
        "classes": None if classes is None else [_json_value(c, "classes_") for c in classes],
        "n_features_in": _json_value(getattr(final, "n_features_in_", None), "n_features_in_"),
        "feature_names": node, "edge_feature_names": edge,
    }
    record.update(info)
    record["estimator_sha256"] = hashlib.sha256(blob).hexdigest()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as z:
        # the record first: a reader finds it without inflating the estimator
        z.writestr(_RECORD, json.dumps(record, indent=1, allow_nan=True))
        z.writestr(_ESTIMATOR, blob)
    path = Path(path)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def _damaged(path, why):
    return ValueError(f"{path} is not a sklearn-scenecrf model file, or it is damaged "
                      f"({why}); write one with save_model or `scenecrf train`")


def _legacy_message(path):
    return (f"{path} is a model file of the legacy pickle format (sklearn-scenecrf 0.1): "
            "reading it unpickles it, which can run any code stored in the file, so it was "
            "not read. Pass trusted=True only for a file you trust (you wrote it, or it "
            "comes from someone you trust), or convert it once, with "
            "convert_model(old, new, trusted=True) or `scenecrf convert-model OLD NEW "
            "--trusted`, and load the new file, which runs no code from the file")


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
                      UserWarning, stacklevel=5)  # at the caller of load/read_model


# what the legacy (joblib) files begin with: a pickle, or one compressed by joblib
_PICKLE = b"\x80"  # PROTO: protocol 2 and later (joblib and pickle.dumps write those)
_COMPRESSED = {b"\x1f\x8b": "gzip", b"BZh": "bz2", b"\xfd7zXZ\x00": "xz",
               b"\x5d\x00\x00": "lzma", b"\x04\x22\x4d\x18": "lz4"}


def _inflate_head(data, kind):
    """The first bytes of a compressed stream (no pickle is read), or None."""
    import bz2
    import lzma

    head = data[:1 << 16]
    try:
        if kind == "zlib":
            return zlib.decompressobj().decompress(head, 16)
        if kind == "gzip":
            return zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(head, 16)
        if kind == "bz2":
            return bz2.BZ2Decompressor().decompress(head, 16)
        if kind in ("xz", "lzma"):
            fmt = lzma.FORMAT_XZ if kind == "xz" else lzma.FORMAT_ALONE
            return lzma.LZMADecompressor(format=fmt).decompress(head, 16)
    except (zlib.error, OSError, EOFError, lzma.LZMAError, ValueError):
        return None
    return _PICKLE  # lz4 (not in the standard library): by its magic alone


def _sniff(data):
    """``"zip"``, ``"pickle"`` (a legacy file) or None, from the first bytes alone."""
    if data[:4] in (b"PK\x03\x04", b"PK\x05\x06"):
        return "zip"
    if data[:1] == _PICKLE:
        return "pickle"
    kind = None
    if len(data) >= 2 and data[0] == 0x78 and (data[0] << 8 | data[1]) % 31 == 0:
        kind = "zlib"  # joblib's compress=True / a level: a zlib stream of the pickle
    for magic, name in _COMPRESSED.items():
        if data.startswith(magic):
            kind = name
    if kind is None:
        return None
    head = _inflate_head(data, kind)
    return "pickle" if head is not None and head[:1] == _PICKLE else None


def _read_file(path):
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such model file: {path}")
    if not path.is_file():
        raise ValueError(f"{path} is not a file")
    return path, path.read_bytes()


def read_model(path, *, trusted=False):
    """Read a model file: its record, with the estimator under ``"estimator"``.

    For a file of the current format, the record is read and its versions
    checked, then the estimator's checksum, then the types it is made of
    (:data:`TRUSTED_TYPES`); only then is the estimator built.  No code
    from the file runs, whatever ``trusted`` says.  A legacy (pickle) file
    is read only with ``trusted=True``: its versions are checked before its
    estimator is unpickled, but unpickling runs code from the file.

    Parameters
    ----------
    path : str or Path
    trusted : bool, default=False
        Unpickle a legacy model file (format 1 or 2, sklearn-scenecrf 0.1).
        Give True only for a file you trust; it does not widen the types a
        file of the current format may hold.

    Returns
    -------
    record : dict
        The entries :func:`save_model` wrote (see its Notes) with the
        estimator under ``"estimator"``.

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    UntrustedModelError
        If the file is a legacy pickle and ``trusted`` is False, or its
        estimator names types outside :data:`TRUSTED_TYPES`.
    ModelVersionError
        If the file was written by an incompatible sklearn-scenecrf release
        (another major.minor version, see :func:`check_model_version`) or in
        a newer record format; the message names both releases.
    ValueError
        If the file is not a model file, or is truncated or corrupted.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs, save_model
    >>> from sklearn_scenecrf.persistence import read_model
    >>> graphs = make_scene_graphs(n_scenes=4, random_state=0)
    >>> clf = ParsimoniousMRFClassifier(C=10.0, potentials="node_only").fit(graphs)
    >>> path = save_model(pathlib.Path(tempfile.mkdtemp()) / "m.skops", clf, note="demo")
    >>> record = read_model(path)
    >>> record["note"], record["classes"] == clf.classes_.tolist()
    ('demo', True)
    >>> type(record["estimator"]).__name__
    'ParsimoniousMRFClassifier'
    """
    return _read(path, trusted)


def _read(path, trusted):
    path, data = _read_file(path)
    kind = _sniff(data)
    if kind == "pickle":
        if not trusted:
            raise UntrustedModelError(_legacy_message(path))
        return _read_legacy(path)
    if kind != "zip":
        raise _damaged(path, "empty" if not data else "neither a zip archive nor a pickle")
    return _read_zip(path, data)


def load_model(path, *, trusted=False):
    """Read a model file written by :func:`save_model`: the fitted estimator.

    :func:`read_model` without the record.  Loading a file of the current
    format runs no code from the file; a legacy (pickle) file loads only with
    ``trusted=True``.

    Parameters
    ----------
    path : str or Path
    trusted : bool, default=False
        Unpickle a legacy model file (format 1 or 2, sklearn-scenecrf 0.1);
        give True only for a file you trust.

    Returns
    -------
    estimator : estimator
        The fitted estimator (a pipeline or a classifier).

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    UntrustedModelError
        If the file is a legacy pickle and ``trusted`` is False, or names
        types outside :data:`TRUSTED_TYPES`.
    ModelVersionError
        If the file was written by an incompatible sklearn-scenecrf release
        or in a newer record format; the message names both releases.
    ValueError
        If the file is not a model file, or is truncated or corrupted.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from sklearn_scenecrf import load_model
    >>> bad = pathlib.Path(tempfile.mkdtemp()) / "bad.skops"
    >>> _ = bad.write_bytes(b"not a model")
    >>> try:
    ...     load_model(bad)
    ... except ValueError as exc:
    ...     print("not a sklearn-scenecrf model file" in str(exc))
    True
    """
    return _read(path, trusted)["estimator"]


def convert_model(src, dst, *, trusted=False):
    """Rewrite a legacy (pickle) model file in the current format.

    The legacy file is unpickled (so it needs ``trusted=True``: unpickling
    runs code from the file) and its estimator and record entries written to
    ``dst`` by :func:`save_model`; ``dst`` then loads without ``trusted``.
    The new record describes the release that wrote ``dst`` and keeps the
    legacy file's extra entries, and under ``"converted_from"`` its name,
    format, versions and creation time.

    Parameters
    ----------
    src : str or Path
        A model file of format 1 or 2 (sklearn-scenecrf 0.1).
    dst : str or Path
        The file to write; not ``src`` itself.
    trusted : bool, default=False
        Must be True: you trust ``src``.

    Returns
    -------
    dst : Path

    Raises
    ------
    UntrustedModelError
        If ``trusted`` is False.
    ValueError
        If ``dst`` is ``src``, or ``src`` is already in the current format,
        damaged or no model file (:func:`read_model` says which).
    TypeError
        If the estimator holds types the current format cannot hold
        (:func:`save_model`).

    Examples
    --------
    >>> import tempfile, pathlib, joblib
    >>> from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs, __version__
    >>> from sklearn_scenecrf.persistence import convert_model, load_model
    >>> graphs = make_scene_graphs(n_scenes=4, random_state=0)
    >>> clf = ParsimoniousMRFClassifier(C=10.0, potentials="node_only").fit(graphs)
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = joblib.dump({"format": "sklearn-scenecrf model", "format_version": 1,
    ...                  "version": __version__, "pipeline": clf}, folder / "old.joblib")
    >>> new = convert_model(folder / "old.joblib", folder / "new.skops", trusted=True)
    >>> type(load_model(new)).__name__  # no trusted needed any more
    'ParsimoniousMRFClassifier'
    """
    src, dst = Path(src), Path(dst)
    if same_file(src, dst):
        raise ValueError(f"convert_model: {dst} is {src} itself; write the converted model "
                         "to another file (the legacy one is left as it is)")
    _, data = _read_file(src)
    if _sniff(data) == "zip":
        raise ValueError(f"convert_model: {src} is not a legacy model file (it is a zip "
                         "archive, the current format, or no model file): there is nothing "
                         "to convert; load it with load_model")
    record = read_model(src, trusted=trusted)
    estimator = record.pop("estimator")
    origin = {"file": src.name}
    for key in ("format_version", "version", "sklearn_version", "numpy_version",
                "python_version", "created", "estimator_sha256"):
        if key in record:
            origin[key] = _py(record[key])
    info = {k: v for k, v in record.items() if k not in _RESERVED and k != "converted_from"}
    try:
        info = {k: _json_value(v, f"the entry {k!r}") for k, v in info.items()}
    except ValueError:
        # a legacy record could hold anything a pickle holds: keep what JSON can
        kept = {}
        for k, v in info.items():
            try:
                kept[k] = _json_value(v, k)
            except ValueError:
                origin.setdefault("dropped_entries", []).append(k)
        info = kept
    return save_model(dst, estimator, **info, converted_from=origin)


def _open_zip(path, data):
    """The record's bytes and the entries' names of a zip archive (nothing inflated else)."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = z.namelist()
            if _RECORD not in names:
                return None, names
            if z.getinfo(_RECORD).file_size > _MAX_RECORD_BYTES:
                raise _Damaged(f"its {_RECORD} is implausibly large")
            return z.read(_RECORD), names
    except _Damaged as exc:
        raise _damaged(path, str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - broken zip bytes raise many kinds
        raise _damaged(path, f"truncated or corrupted: {type(exc).__name__}: {exc}") from None


class _Damaged(Exception):
    """What is wrong with a file, before the path is added."""


def _read_zip(path, data):
    """Read a file of the current format; nothing in it is run."""
    raw, names = _open_zip(path, data)
    if len(names) != len(set(names)):
        raise _damaged(path, "an entry occurs twice")
    if raw is None:
        hint = ": a plain skops file? skops.io.load reads it" if "schema.json" in names else ""
        raise _damaged(path, f"it has no {_RECORD}{hint}")
    try:
        record = json.loads(raw.decode("utf-8"))
    except Exception as exc:  # noqa: BLE001 - bad UTF-8, bad JSON, absurd nesting
        raise _damaged(path, f"its {_RECORD} is no JSON: {type(exc).__name__}: {exc}") \
            from None
    if not isinstance(record, dict) or record.get("format") != MODEL_FORMAT:
        raise _damaged(path, f"its {_RECORD} is no model record")
    fv, version = _check_format(path, record, legacy=False)
    if _ESTIMATOR not in names:
        raise _damaged(path, f"it has no {_ESTIMATOR}")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            blob = z.read(_ESTIMATOR)
    except Exception as exc:  # noqa: BLE001 - broken zip bytes raise many kinds
        raise _damaged(path, f"truncated or corrupted: {type(exc).__name__}: {exc}") from None
    if hashlib.sha256(blob).hexdigest() != record.get("estimator_sha256"):
        raise _damaged(path, "the estimator's bytes do not match their checksum: corrupted")
    try:
        schema = _skops_schema(blob)
        if not isinstance(schema, dict):
            raise TypeError("schema.json is no JSON object")
        bad = _untrusted(schema)
    except Exception as exc:  # noqa: BLE001 - not a skops file, though its checksum holds
        raise _damaged(path, f"its estimator cannot be read: {type(exc).__name__}: {exc}") \
            from None
    if bad:
        raise UntrustedModelError(
            f"{path} was not loaded: its estimator names types a sklearn-scenecrf model may "
            f"not hold, {bad}; none was imported or constructed. save_model writes only "
            "this package's estimators in a Pipeline, numpy arrays and Python containers "
            "(sklearn_scenecrf.persistence.TRUSTED_TYPES): the file was written by "
            "something else, or tampered with (trusted=True does not lift this)")
    _check_sklearn(record, path)
    record["estimator"] = _build(path, blob, record)
    if not hasattr(record["estimator"], "predict"):
        raise _damaged(path, "the record's estimator cannot predict")
    return record


def _build(path, blob, record):
    """The estimator from ``estimator.skops`` whose types have been checked."""
    import skops.io

    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=_inconsistent_version_warning())
            return skops.io.loads(blob, trusted=list(TRUSTED_TYPES))
    except ModelVersionError as exc:
        raise ModelVersionError(f"{path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a damaged or hand-made estimator.skops
        raise ValueError(
            f"the estimator in {path} cannot be read ({type(exc).__name__}: {exc}); it was "
            f"written with sklearn-scenecrf {record.get('version')}, scikit-learn "
            f"{record.get('sklearn_version')}, numpy {record.get('numpy_version')} and "
            f"skops {record.get('skops_version')}") from None


def _read_legacy(path):
    """Read a joblib file of format 1 or 2: unpickling runs code from the file."""
    import joblib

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
    fv, version = _check_format(path, record, legacy=True)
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


def _check_format(path, record, legacy):
    """The record's format and release, checked: ``(format_version, version)``.

    A format newer than this release reads, or a release of another major.minor
    version, raises :class:`ModelVersionError`; a format of the other kind (a
    pickle's number in a zip, a zip's in a pickle) or no number is a damaged file.
    """
    fv = record.get("format_version", 1 if legacy else None)
    version = record.get("version")
    if isinstance(fv, bool) or not isinstance(fv, int) or fv < 1:
        raise _damaged(path, f"bad format_version {fv!r}")
    if fv > FORMAT_VERSION:
        raise ModelVersionError(
            f"{path} was written in model format {fv} by sklearn-scenecrf {version}; "
            f"this is sklearn-scenecrf {_current_version()}, which reads formats up "
            f"to {FORMAT_VERSION}: upgrade sklearn-scenecrf to read it")
    if (fv in _LEGACY_FORMATS) != legacy:
        kind = "a pickle, not a zip archive" if legacy is False else "a zip archive, not a pickle"
        raise _damaged(path, f"format {fv} is {kind}")
    check_model_version(version, what=str(path))
    return fv, version


def _inconsistent_version_warning():
    try:
        from sklearn.exceptions import InconsistentVersionWarning
    except ImportError:  # scikit-learn < 1.3
        return UserWarning
    return InconsistentVersionWarning

