"""Model files load without running code from them: hostile files, conversion, fuzzing.

Every hostile file here is live: the tests show that the ordinary reader of its kind
(``pickle``/``joblib``, or skops trusting the type the file names) does run its payload,
which creates a marker file, and that ``load_model``, ``read_model`` and
``convert_model`` refuse it with an :class:`UntrustedModelError` and leave no marker.
"""

import copy
import hashlib
import importlib
import io
import json
import os
import pickle
import shlex
import sys
import time
import warnings
import zipfile
from pathlib import Path

import joblib
import numpy as np
import pytest
import skops.io

from sklearn_scenecrf import (
    ParsimoniousMRFClassifier,
    _version,
    make_indoor_scenes,
    make_scene_graphs,
)
from sklearn_scenecrf.persistence import (
    MODEL_FORMAT,
    TRUSTED_TYPES,
    ModelVersionError,
    UntrustedModelError,
    convert_model,
    load_model,
    read_model,
    save_model,
)

DATA = Path(__file__).resolve().parents[1] / "data"


class SystemCall:
    """Unpickling it runs a shell command."""

    def __init__(self, command):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


class OpensFile:
    """Unpickling it creates a file."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return open, (self.path, "w")


@pytest.fixture(scope="module")
def graphs():
    return make_scene_graphs(n_scenes=6, random_state=1)


@pytest.fixture(scope="module")
def small(graphs):
    """A node-only classifier: the smallest model file, for many reads."""
    return ParsimoniousMRFClassifier(C=10.0, potentials="node_only").fit(graphs[:4])


@pytest.fixture(scope="module")
def small_file(small, tmp_path_factory):
    return save_model(tmp_path_factory.mktemp("small") / "small.skops", small, note="fuzz")


def same_predictions(a, b, X):
    for p, q in zip(a.predict(X), b.predict(X)):
        np.testing.assert_array_equal(p, q)


def entries(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def schema_of(blob):
    with zipfile.ZipFile(io.BytesIO(blob)) as z:
        return json.loads(z.read("schema.json")), {n: z.read(n) for n in z.namelist()}


def skops_blob(schema, files):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in files.items():
            z.writestr(name, json.dumps(schema) if name == "schema.json" else data)
    return buf.getvalue()


def container(src, dst, blob, **changes):
    """The model file ``src`` with ``estimator.skops`` replaced and its checksum right."""
    files = entries(src)
    record = json.loads(files["record.json"])
    record.update(changes)
    record["estimator_sha256"] = hashlib.sha256(blob).hexdigest()
    with zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("record.json", json.dumps(record))
        z.writestr("estimator.skops", blob)
    return dst


def json_node(value):
    return {"__class__": "str", "__module__": "builtins", "__loader__": "JsonNode",
            "content": json.dumps(value), "is_json": True}


# -- round trips -------------------------------------------------------------------


def test_multilabel_and_other_learners_round_trip(tmp_path):
    graphs = make_scene_graphs(10, random_state=1)
    for g in graphs:
        lab = np.asarray(g.labels)
        g.attributes = np.column_stack([np.char.endswith(lab, "_top"),
                                        np.char.startswith(lab, "obj0")]).astype(np.int8)
    ml = ParsimoniousMRFClassifier(C=10.0, multilabel=True,
                                   potentials="non_associative").fit(graphs[:6])
    again = load_model(save_model(tmp_path / "ml.skops", ml))
    same_predictions(ml, again, graphs)
    assert again.multilabel and list(again.classes_) == [0, 1]
    # the learners a fitted model can hold, and random_state as a RandomState
    for kw in (dict(learner="bcfw", random_state=np.random.RandomState(0)),
               dict(learner="multi_plane", random_state=3),
               dict(learner="crammer_singer", potentials="node_only")):
        clf = ParsimoniousMRFClassifier(C=10.0, train_inference="qpbo_complete", **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # qpbo_complete certifies nothing
            clf.fit(graphs[:4])
        again = load_model(save_model(tmp_path / "c.skops", clf))
        same_predictions(clf, again, graphs)
        np.testing.assert_array_equal(again.coef_, clf.coef_)
        assert type(again.learner_) is type(clf.learner_)
        assert again.training_history_ == clf.training_history_


def test_the_trusted_types_are_the_current_paths_of_real_types():
    from sklearn_scenecrf import (
        EdgeGraphBuilder,
        NodeFeaturizer,
        SceneGraphBinner,
        SceneSegmenter,
    )
    from sklearn_scenecrf.crf import JointFeatureMap, PotentialBlock
    from sklearn_scenecrf.features import QuantileStumpBinner
    from sklearn_scenecrf.learning import BCFWLearner, MultiPlaneLearner, OneSlackLearner

    for cls in (SceneSegmenter, NodeFeaturizer, EdgeGraphBuilder, SceneGraphBinner,
                QuantileStumpBinner, ParsimoniousMRFClassifier, JointFeatureMap,
                PotentialBlock, OneSlackLearner, MultiPlaneLearner, BCFWLearner):
        assert f"{cls.__module__}.{cls.__qualname__}" in TRUSTED_TYPES, cls
    for name in TRUSTED_TYPES:
        module, _, attr = name.rpartition(".")
        obj = getattr(importlib.import_module(module), attr, None)
        if name == "numpy.bool_" or name == "numpy.bool":  # one of the two, by numpy
            continue
        assert isinstance(obj, type), name
    assert len(set(TRUSTED_TYPES)) == len(TRUSTED_TYPES)
    # nothing that calls: no function, module or builtin beyond the containers
    assert not any(n.startswith(("os.", "posix.", "subprocess.", "operator."))
                   for n in TRUSTED_TYPES)


def test_convert_model_makes_the_0_1_file_safe(tmp_path):
    src = DATA / "model_0.1.0.joblib"
    with pytest.raises(UntrustedModelError, match="legacy pickle format"):
        convert_model(src, tmp_path / "new.skops")
    assert not (tmp_path / "new.skops").exists()
    dst = convert_model(src, tmp_path / "new.skops", trusted=True)
    assert dst == tmp_path / "new.skops"
    record = read_model(dst)  # no trusted=True needed any more
    assert record["format_version"] == 3 and record["version"] == _version.__version__
    assert record["converted_from"]["file"] == "model_0.1.0.joblib"
    assert record["converted_from"]["format_version"] == 2
    assert record["converted_from"]["version"] == "0.1.0"
    old = read_model(src, trusted=True)
    assert record["classes"] == old["classes"]
    assert record["feature_names"] == old["feature_names"]
    assert record["edge_feature_names"] == old["edge_feature_names"]
    scenes = make_indoor_scenes(3, kind="office", random_state=0)
    np.testing.assert_array_equal(load_model(dst).predict(scenes[:1])[0],
                                  np.load(DATA / "model_0.1.0_predictions.npy"))
    # the new file is not converted again
    with pytest.raises(ValueError, match="nothing to convert"):
        convert_model(dst, tmp_path / "again.skops", trusted=True)


def test_convert_model_keeps_the_extra_entries_and_refuses_to_overwrite_its_source(
        small, graphs, tmp_path):
    joblib.dump({"format": MODEL_FORMAT, "format_version": 1, "version": _version.__version__,
                 "pipeline": small, "kind": "office", "settings": {"C": 10.0},
                 "odd": {1, 2}}, tmp_path / "v1.joblib")
    record = read_model(convert_model(tmp_path / "v1.joblib", tmp_path / "v1.skops",
                                      trusted=True))
    assert record["kind"] == "office" and record["settings"] == {"C": 10.0}
    assert "odd" not in record and record["converted_from"]["dropped_entries"] == ["odd"]
    same_predictions(small, record["estimator"], graphs)
    before = (tmp_path / "v1.joblib").read_bytes()
    os.link(tmp_path / "v1.joblib", tmp_path / "hardlink.joblib")
    for dst in (tmp_path / "v1.joblib", tmp_path / "sub" / ".." / "v1.joblib",
                tmp_path / "hardlink.joblib"):
        with pytest.raises(ValueError, match="itself"):
            convert_model(tmp_path / "v1.joblib", dst, trusted=True)
    assert (tmp_path / "v1.joblib").read_bytes() == before


# -- hostile legacy files -----------------------------------------------------------


def _legacy_files(folder, payload):
    """Legacy files whose reading runs ``payload``: bare, and as a format-2 record."""
    blob = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
    record = {"format": MODEL_FORMAT, "format_version": 2, "version": _version.__version__,
              "estimator_sha256": hashlib.sha256(blob).hexdigest(), "estimator_pickle": blob}
    (folder / "bare.pkl").write_bytes(pickle.dumps(payload))
    joblib.dump(payload, folder / "bare.joblib", compress=3)
    names = ["bare.pkl", "bare.joblib"]
    for compress in (0, 3, ("gzip", 3), ("bz2", 3), ("xz", 3), ("lzma", 3)):
        names.append(f"record_{compress if isinstance(compress, int) else compress[0]}.joblib")
        joblib.dump(record, folder / names[-1], compress=compress)
    return names


@pytest.mark.parametrize("kind", ["system", "open"])
def test_hostile_legacy_files_are_refused_unread(tmp_path, kind, monkeypatch):
    marker = tmp_path / "MARKER"
    payload = (SystemCall(f"touch {shlex.quote(str(marker))}") if kind == "system"
               else OpensFile(marker))
    names = _legacy_files(tmp_path, payload)
    monkeypatch.chdir(tmp_path)
    for name in names:
        for call in (lambda p: load_model(p), lambda p: read_model(p),
                     lambda p: convert_model(p, tmp_path / "converted.skops")):
            with pytest.raises(UntrustedModelError, match="legacy pickle format"):
                call(tmp_path / name)
            assert not marker.exists(), name
        assert not (tmp_path / "converted.skops").exists()
    # the files are live: trusting one runs its payload
    if kind == "system" and sys.platform == "win32":
        return
    with pytest.raises(ValueError):  # the "estimator" it unpickles to cannot predict
        load_model(tmp_path / "record_3.joblib", trusted=True)
    assert marker.exists()


# -- hostile files of the new format ------------------------------------------------


def _hostile_schemas(schema, marker):
    """Copies of a classifier's schema with a hostile object put in as ``learner_``."""
    code = f"open({str(marker)!r}, 'w').close()"
    exec_key = {"__class__": "dict", "__module__": "builtins", "__loader__": "DictNode",
                "content": {code: json_node(1)},
                "key_types": {"__class__": "list", "__module__": "builtins",
                              "__loader__": "ListNode",
                              "content": [{"__class__": "exec", "__module__": "builtins",
                                           "__loader__": "TypeNode"}]}}
    system = {"__class__": "system", "__module__": "posix", "__loader__": "FunctionNode",
              "content": {"module_path": "posix", "function": "system"}}
    foreign = {"__class__": "LogisticRegression",
               "__module__": "sklearn.linear_model._logistic", "__loader__": "ObjectNode",
               "content": {"__class__": "dict", "__module__": "builtins",
                           "__loader__": "DictNode", "content": {},
                           "key_types": {"__class__": "list", "__module__": "builtins",
                                         "__loader__": "ListNode", "content": []}}}
    popen = dict(foreign, __class__="Popen", __module__="subprocess")
    # a trusted type through a loader that calls: a bound method of the classifier
    method = {"__class__": "ParsimoniousMRFClassifier",
              "__module__": "sklearn_scenecrf.model._classifier", "__loader__": "MethodNode",
              "content": {"func": "fit", "obj": json_node(None)}}
    # the flat 0.1 path of a class: a pickle of 0.1 may name it, a model file may not
    moved = dict(foreign, __class__="ParsimoniousMRFClassifier",
                 __module__="sklearn_scenecrf.classifier")
    cases = {"exec_as_key_type": (exec_key, "builtins.exec"),
             "os_system": (system, "posix.system"),
             "skops_default_type": (foreign, "sklearn.linear_model._logistic.LogisticRegression"),
             "popen": (popen, "subprocess.Popen"),
             "method": (method, "loader MethodNode"),
             "moved_path": (moved, "sklearn_scenecrf.classifier.ParsimoniousMRFClassifier")}
    for name, (node, shown) in cases.items():
        hostile = copy.deepcopy(schema)
        hostile["content"]["content"]["learner_"] = node
        yield name, hostile, shown


def test_hostile_new_format_files_are_refused_before_anything_is_built(
        small_file, tmp_path, monkeypatch):
    marker = tmp_path / "MARKER"
    schema, files = schema_of(entries(small_file)["estimator.skops"])
    assert schema["content"]["content"]["learner_"]["content"] == '"crammer_singer"'
    built = []
    real_loads = skops.io.loads
    monkeypatch.setattr(skops.io, "loads", lambda *a, **k: built.append(a) or real_loads(*a, **k))
    monkeypatch.chdir(tmp_path)
    for name, hostile, shown in _hostile_schemas(schema, marker):
        blob = skops_blob(hostile, files)
        path = container(small_file, tmp_path / f"{name}.skops", blob)
        for read in (load_model, read_model):
            for trusted in (False, True):  # trusted=True does not widen the types
                with pytest.raises(UntrustedModelError, match="not loaded") as info:
                    read(path, trusted=trusted)
                assert shown in str(info.value), (name, str(info.value))
                assert "none was imported or constructed" in str(info.value)
        assert not built, name  # skops was never asked to build anything
        assert not marker.exists(), name
        if name == "exec_as_key_type":
            # live: skops trusting the type the file names runs the code
            real_loads(blob, trusted=skops.io.get_untrusted_types(data=blob))
            assert marker.exists()
            marker.unlink()
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.endswith(".skops")) == []


def test_a_newer_release_file_naming_unknown_types_gives_the_version_error(small_file,
                                                                           tmp_path):
    schema, files = schema_of(entries(small_file)["estimator.skops"])
    hostile = next(h for n, h, _ in _hostile_schemas(schema, tmp_path / "M") if n == "popen")
    path = container(small_file, tmp_path / "future.skops", skops_blob(hostile, files),
                     version="7.3.0")
    with pytest.raises(ModelVersionError, match="7.3.0"):
        load_model(path)


# -- fuzzing ------------------------------------------------------------------------


def _mutations(good, rng, n):
    for i in range(n):
        data = bytearray(good)
        op = i % 5
        at = int(rng.integers(0, len(data)))
        if op == 0:  # flip bits of one to eight bytes
            for j in range(int(rng.integers(1, 9))):
                k = min(at + j, len(data) - 1)
                data[k] ^= int(rng.integers(1, 256))
        elif op == 1:  # truncate
            del data[at:]
        elif op == 2:  # insert
            data[at:at] = rng.integers(0, 256, int(rng.integers(1, 64))).astype(np.uint8).tobytes()
        elif op == 3:  # delete a run
            del data[at:at + int(rng.integers(1, 256))]
        else:  # overwrite a run with one byte value
            run = len(data[at:at + int(rng.integers(1, 32))])
            data[at:at + run] = bytes([int(rng.integers(0, 256))]) * run
        yield f"{i}_op{op}_at{at}", bytes(data)


def _check_only_value_errors(path, what):
    try:
        record = read_model(path)
    except ValueError:  # ModelVersionError and UntrustedModelError are ValueErrors
        return "refused"
    except Exception as exc:  # pragma: no cover - the failure this test looks for
        pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
    assert hasattr(record["estimator"], "predict"), what
    return "read"


def test_mutated_model_files_raise_only_value_errors(small_file, tmp_path, monkeypatch):
    good = small_file.read_bytes()
    rng = np.random.default_rng(20240607)
    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    outcomes = {}
    for name, data in _mutations(good, rng, 200):
        path = tmp_path / "fuzzed.skops"
        path.write_bytes(data)
        outcomes[name] = _check_only_value_errors(path, name)
    assert list(tmp_path.iterdir()) == [tmp_path / "fuzzed.skops"]  # no side effect
    assert sum(o == "refused" for o in outcomes.values()) > 150
    assert time.perf_counter() - t0 < 20


def _loader_nodes(schema):
    """Every node of a skops schema (a dict with a ``__loader__``), depth first."""
    nodes, stack = [], [schema]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if "__loader__" in node:
                nodes.append(node)
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return nodes


def _schema_mutations(schema, rng, n):
    """Schemas with one node's type, loader or content changed, or a node dropped."""
    assert _loader_nodes(schema)
    loaders = ["ObjectNode", "DictNode", "ListNode", "TupleNode", "JsonNode", "NdArrayNode",
               "TypeNode", "RandomStateNode", "CachedNode", "FunctionNode", "ReduceNode",
               "Nonsense"]
    types = [("builtins", "dict"), ("builtins", "list"), ("builtins", "str"),
             ("numpy", "ndarray"), ("numpy", "float64"), ("posix", "system"),
             ("sklearn_scenecrf.crf._potentials", "JointFeatureMap"),
             ("sklearn_scenecrf.model._classifier", "ParsimoniousMRFClassifier"),
             ("sklearn.pipeline", "Pipeline"), ("numpy.random.mtrand", "RandomState")]
    values = [None, 0, -1, 2**70, "", "x", [], {}, [1, "a"], {"a": 1}, 1.5, True]
    for i in range(n):
        mutated = copy.deepcopy(schema)
        flat = _loader_nodes(mutated)
        node = flat[int(rng.integers(0, len(flat)))]
        op = i % 5
        if op == 0:
            node["__loader__"] = loaders[int(rng.integers(0, len(loaders)))]
        elif op == 1:
            node["__module__"], node["__class__"] = types[int(rng.integers(0, len(types)))]
        elif op == 2:
            node["content"] = values[int(rng.integers(0, len(values)))]
        elif op == 3:
            keys = [k for k in node if k != "__loader__"] or ["__loader__"]
            del node[keys[int(rng.integers(0, len(keys)))]]
        else:
            for k in list(node):
                if k not in ("__loader__", "__class__", "__module__"):
                    node[k] = values[int(rng.integers(0, len(values)))]
        yield f"{i}_op{op}", mutated


def test_mutated_estimators_with_right_checksums_raise_only_value_errors(small_file, tmp_path,
                                                                         monkeypatch):
    """Past the zip's CRCs and the checksum: the schema itself is what is damaged."""
    schema, files = schema_of(entries(small_file)["estimator.skops"])
    rng = np.random.default_rng(7)
    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    for name, mutated in _schema_mutations(schema, rng, 100):
        path = container(small_file, tmp_path / "fuzzed.skops", skops_blob(mutated, files))
        _check_only_value_errors(path, name)
    assert list(tmp_path.iterdir()) == [tmp_path / "fuzzed.skops"]
    assert time.perf_counter() - t0 < 20
