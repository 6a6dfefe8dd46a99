"""Model files: round trips, the version rule, damaged files, plain joblib dumps."""

import copy
import datetime
import hashlib
import json
import pickle
import re
import warnings
import zipfile
from pathlib import Path

import joblib
import numpy as np
import pytest
import sklearn
from sklearn.exceptions import NotFittedError

from sklearn_scenecrf import (
    ModelVersionError,
    ParsimoniousMRFClassifier,
    _version,
    check_model_version,
    load_model,
    make_indoor_scenes,
    make_scene_graphs,
    make_scene_pipeline,
    save_model,
)
from sklearn_scenecrf.features import EDGE_FEATURE_NAMES, NODE_FEATURE_NAMES
from sklearn_scenecrf.persistence import UntrustedModelError, read_model
from sklearn_scenecrf.persistence import _model_files as persistence
from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS
from sklearn_scenecrf.search import predict_segments

HERE = re.escape(_version.__version__)
LINE = re.escape(".".join(_version.__version__.split(".")[:2]))


@pytest.fixture(scope="module")
def scenes():
    return make_indoor_scenes(4, kind="office", image_size=(80, 60), n_views=4,
                              random_state=0)


@pytest.fixture(scope="module")
def pipe(scenes):
    p = make_scene_pipeline(
        segment__min_size=50, edges__context_range=0.3, bins__n_bins=5,
        mrf__object_parts=OFFICE_OBJECT_PARTS, mrf__train_inference="qpbo_complete",
        mrf__inference="qpbo_complete", mrf__tol=0.05, mrf__max_iter=50)
    with pytest.warns(UserWarning):  # three scans lack some object parts
        return p.fit(scenes[:3])


@pytest.fixture(scope="module")
def graphs():
    return make_scene_graphs(n_scenes=6, random_state=1)


@pytest.fixture(scope="module")
def clf(graphs):
    return ParsimoniousMRFClassifier(C=10.0, inference="mip",
                                     train_inference="qpbo_complete").fit(graphs[:4])


def legacy_record(clf):
    """What save_model of 0.1 (format 2) wrote with joblib, for clf."""
    blob = pickle.dumps(clf)
    return {"format": persistence.MODEL_FORMAT, "format_version": 2,
            "version": _version.__version__, "sklearn_version": sklearn.__version__,
            "numpy_version": np.__version__, "classes": clf.classes_.tolist(),
            "estimator_sha256": hashlib.sha256(blob).hexdigest(), "estimator_pickle": blob}


def entries(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def rewrite(src, dst, *, record=None, blob=None, sha=True, drop=(), extra=None):
    """A copy of the model file ``src`` with its record or estimator replaced."""
    files = entries(src)
    rec = json.loads(files["record.json"])
    rec.update(record or {})
    if blob is not None:
        files["estimator.skops"] = blob
        if sha:
            rec["estimator_sha256"] = hashlib.sha256(blob).hexdigest()
    files["record.json"] = json.dumps(rec).encode()
    files.update(extra or {})
    with zipfile.ZipFile(dst, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            if name not in drop:
                z.writestr(name, data)
    return dst


def same_predictions(a, b, X):
    for p, q in zip(a.predict(X), b.predict(X)):
        np.testing.assert_array_equal(p, q)


def same_energies(a, b, X):
    for e, f in zip(a.energies(X), b.energies(X)):
        np.testing.assert_array_equal(e.unary, f.unary)
        np.testing.assert_array_equal(e.pairwise, f.pairwise)
        np.testing.assert_array_equal(e.edges, f.edges)


def test_saved_pipeline_predicts_the_same_after_reload(pipe, scenes, tmp_path):
    path = save_model(tmp_path / "office.skops", pipe, kind="office")
    record = read_model(path)
    again = record["estimator"]
    assert again is not pipe
    same_predictions(pipe, load_model(path), scenes)  # load_model: the estimator alone
    same_predictions(pipe, again, scenes)
    # decision scores: the segments' confidences and the energies inference sees
    a, b = predict_segments(pipe, scenes[3]), predict_segments(again, scenes[3])
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.scores, b.scores)  # NaN where none, in both
    graphs = pipe[:-1].transform(scenes[3:])
    same_energies(pipe[-1], again[-1], graphs)
    # what the record says
    assert record["classes"] == pipe[-1].classes_.tolist()
    assert record["feature_names"] == list(NODE_FEATURE_NAMES)
    assert record["edge_feature_names"] == {t: list(v) for t, v in EDGE_FEATURE_NAMES.items()}
    assert record["version"] == _version.__version__
    assert record["sklearn_version"] == sklearn.__version__
    assert record["numpy_version"] == np.__version__
    assert record["skops_version"] == __import__("skops").__version__
    assert record["estimator_class"] == "sklearn.pipeline.Pipeline"
    assert record["kind"] == "office" and record["format_version"] == persistence.FORMAT_VERSION
    created = datetime.datetime.fromisoformat(record["created"])
    assert abs((datetime.datetime.now(datetime.timezone.utc) - created).total_seconds()) < 600


def test_saved_classifier_predicts_the_same_after_reload(clf, graphs, tmp_path):
    record = read_model(save_model(tmp_path / "clf.skops", clf))
    again = record["estimator"]
    same_predictions(clf, again, graphs)
    same_energies(clf, again, graphs)
    np.testing.assert_array_equal(again.coef_, clf.coef_)
    assert record["classes"] == clf.classes_.tolist()
    assert record["n_features_in"] == clf.n_features_in_
    assert record["feature_names"] is None and record["edge_feature_names"] is None


def test_a_plain_joblib_dump_carries_the_version(pipe, scenes, clf, graphs, tmp_path,
                                                  monkeypatch):
    joblib.dump(pipe, tmp_path / "pipe.joblib")
    same_predictions(pipe, joblib.load(tmp_path / "pipe.joblib"), scenes[3:])
    joblib.dump(clf, tmp_path / "clf.joblib")
    assert "_scenecrf_version" not in clf.__dict__  # pickling left the model alone
    assert "_scenecrf_version" not in joblib.load(tmp_path / "clf.joblib").__dict__
    monkeypatch.setattr(_version, "__version__", "9.9.0")  # a later release reads them
    for name in ("pipe.joblib", "clf.joblib"):
        with pytest.raises(ModelVersionError, match=f"written by sklearn-scenecrf {HERE}; "
                                                    r"this is sklearn-scenecrf 9\.9\.0"):
            joblib.load(tmp_path / name)
    blob = pickle.dumps(clf)  # written by "9.9.0" now
    monkeypatch.setattr(_version, "__version__", "9.9.5")
    same_predictions(clf, pickle.loads(blob), graphs)  # same major.minor: fine


def test_an_incompatible_version_is_refused_with_both_versions(clf, graphs, tmp_path,
                                                               monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(_version, "__version__", "0.0.3")
        old = save_model(tmp_path / "old.skops", clf)
    for read in (load_model, read_model):
        with pytest.raises(ModelVersionError) as info:
            read(old)
        assert "written by sklearn-scenecrf 0.0.3" in str(info.value)
        assert f"this is sklearn-scenecrf {_version.__version__}" in str(info.value)
        assert "old.skops" in str(info.value)
    # a later patch release of the same line reads this one's files
    now = save_model(tmp_path / "now.skops", clf)
    with monkeypatch.context() as m:
        m.setattr(_version, "__version__", _version.__version__.rsplit(".", 1)[0] + ".99")
        same_predictions(clf, load_model(now), graphs)
    # the record is checked before the estimator is read: a newer release's estimator
    # that this one could not even read (nor trust) still gives the version error
    rewrite(now, tmp_path / "future.skops", record={"version": "1.4.0"},
            blob=b"classes this release lacks")
    with pytest.raises(ModelVersionError, match=rf"1\.4\.0.*reads models of {LINE}\.x"):
        load_model(tmp_path / "future.skops")
    rewrite(now, tmp_path / "newformat.skops", blob=b"a layout this release lacks",
            record={"format_version": persistence.FORMAT_VERSION + 1})
    with pytest.raises(ModelVersionError, match=f"model format {persistence.FORMAT_VERSION + 1} "
                                                f".* reads formats up to "
                                                f"{persistence.FORMAT_VERSION}"):
        load_model(tmp_path / "newformat.skops")
    # the same for the legacy files, read with trusted=True
    record = legacy_record(clf)
    record.update(version="1.4.0", estimator_pickle=b"classes this release lacks")
    joblib.dump(record, tmp_path / "future.joblib")
    with pytest.raises(ModelVersionError, match=rf"1\.4\.0.*reads models of {LINE}\.x"):
        load_model(tmp_path / "future.joblib", trusted=True)
    record.update(version=_version.__version__, format_version=persistence.FORMAT_VERSION + 1)
    joblib.dump(record, tmp_path / "newformat.joblib")
    with pytest.raises(ModelVersionError, match="reads formats up to"):
        load_model(tmp_path / "newformat.joblib", trusted=True)


def test_the_version_rule():
    check_model_version("0.1.0", current="0.1.0")
    check_model_version("0.1.12", current="0.1.0.dev3")
    for saved, current in [("0.2.0", "0.1.0"), ("0.0.9", "0.1.0"), ("1.1.0", "0.1.0"),
                           ("banana", "0.1.0"), (None, "0.1.0")]:
        with pytest.raises(ModelVersionError, match="sklearn-scenecrf"):
            check_model_version(saved, current=current)
    assert issubclass(ModelVersionError, ValueError)


def test_damaged_and_foreign_files_raise_value_errors(clf, tmp_path):
    good_path = save_model(tmp_path / "good.skops", clf)
    good = good_path.read_bytes()
    import skops.io

    cases = {
        "empty": b"",
        "text": b"not a model at all\n" * 20,
        "truncated_head": good[:16],
        "truncated_half": good[: len(good) // 2],
        "truncated_tail": good[:-7],
        "flipped": good[:300] + bytes([good[300] ^ 0x5A]) + good[301:],
        "flipped_late": good[:-3000] + bytes([good[-3000] ^ 0x5A]) + good[-2999:],
        "zlib_text": __import__("zlib").compress(b"no pickle in here"),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    # zip archives that are no model file, or lack a part of one
    zipfile.ZipFile(tmp_path / "empty_zip", "w").close()
    (tmp_path / "plain_skops").write_bytes(skops.io.dumps(clf))
    rewrite(good_path, tmp_path / "no_estimator", drop=("estimator.skops",))
    rewrite(good_path, tmp_path / "not_skops", blob=b"no zip archive")
    rewrite(good_path, tmp_path / "no_record_format", record={"format": "something else"})
    rewrite(good_path, tmp_path / "bad_format_version", record={"format_version": "3"})
    rewrite(good_path, tmp_path / "pickle_format_in_zip", record={"format_version": 2})
    rewrite(good_path, tmp_path / "bad_json", extra={"record.json": b"{not json"})
    rewrite(good_path, tmp_path / "json_list", extra={"record.json": b"[1, 2]"})
    expected = {"empty_zip": "no record.json", "plain_skops": "skops.io.load",
                "no_estimator": "no estimator.skops", "not_skops": "cannot be read",
                "no_record_format": "no model record", "bad_json": "no JSON",
                "bad_format_version": "bad format_version", "json_list": "no model record",
                "pickle_format_in_zip": "is a pickle, not a zip",
                "empty": "empty", "text": "neither a zip archive nor a pickle"}
    for name in list(cases) + list(expected):
        for read in (load_model, read_model):
            with pytest.raises(ValueError, match="not a sklearn-scenecrf model file") as info:
                read(tmp_path / name)
            assert not isinstance(info.value, (ModelVersionError, UntrustedModelError)), name
            assert name in str(info.value)
            assert expected.get(name, "") in str(info.value), (name, str(info.value))
    # bytes of the estimator changed inside an intact archive
    blob = bytearray(entries(good_path)["estimator.skops"])
    blob[len(blob) // 2] ^= 0xFF
    rewrite(good_path, tmp_path / "tampered.skops", blob=bytes(blob), sha=False)
    with pytest.raises(ValueError, match="checksum"):
        load_model(tmp_path / "tampered.skops")
    with pytest.raises(FileNotFoundError, match="no such model file"):
        load_model(tmp_path / "absent.skops")
    with pytest.raises(ValueError, match="is not a file"):
        load_model(tmp_path)


def test_damaged_and_foreign_legacy_files_raise_value_errors(clf, tmp_path):
    joblib.dump(legacy_record(clf), tmp_path / "good.joblib")
    good = (tmp_path / "good.joblib").read_bytes()
    cases = {
        "truncated_half": good[: len(good) // 2],
        "truncated_tail": good[:-7],
        "foreign_pickle": pickle.dumps({"weights": [1, 2, 3]}),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(UntrustedModelError):  # a pickle: not even looked into
            load_model(tmp_path / name)
        with pytest.raises(ValueError, match="not a sklearn-scenecrf model file") as info:
            load_model(tmp_path / name, trusted=True)
        assert not isinstance(info.value, (ModelVersionError, UntrustedModelError)), name
        assert name in str(info.value)
    joblib.dump({"weights": [1, 2]}, tmp_path / "dict.joblib")
    with pytest.raises(ValueError, match="no model record"):
        load_model(tmp_path / "dict.joblib", trusted=True)
    joblib.dump(clf, tmp_path / "bare.joblib")
    with pytest.raises(ValueError, match="bare ParsimoniousMRFClassifier.*joblib.load"):
        read_model(tmp_path / "bare.joblib", trusted=True)
    # bytes of the estimator changed inside an intact record
    record = legacy_record(clf)
    blob = bytearray(record["estimator_pickle"])
    blob[len(blob) // 2] ^= 0xFF
    record["estimator_pickle"] = bytes(blob)
    joblib.dump(record, tmp_path / "tampered.joblib")
    with pytest.raises(ValueError, match="checksum"):
        load_model(tmp_path / "tampered.joblib", trusted=True)


def test_a_model_from_another_scikit_learn_warns(clf, graphs, tmp_path):
    path = save_model(tmp_path / "m.skops", clf)
    rewrite(path, tmp_path / "other.skops", record={"sklearn_version": "1.2.0"})
    with pytest.warns(UserWarning, match=r"scikit-learn 1\.2\.0 \(this is"):
        again = load_model(tmp_path / "other.skops")
    same_predictions(clf, again, graphs)
    record = legacy_record(clf)
    record["sklearn_version"] = "1.2.0"
    joblib.dump(record, tmp_path / "other.joblib")
    with pytest.warns(UserWarning, match=r"scikit-learn 1\.2\.0 \(this is"):
        again = load_model(tmp_path / "other.joblib", trusted=True)
    same_predictions(clf, again, graphs)


def test_format_1_and_2_files_load_only_when_trusted(clf, graphs, tmp_path):
    # what `scenecrf train` of 0.1.0 wrote: the estimator inline under "pipeline"
    joblib.dump({"format": persistence.MODEL_FORMAT, "format_version": 1,
                 "version": _version.__version__, "classes": clf.classes_.tolist(),
                 "pipeline": clf}, tmp_path / "v1.joblib")
    joblib.dump(legacy_record(clf), tmp_path / "v2.joblib")
    joblib.dump(legacy_record(clf), tmp_path / "v2_raw.joblib", compress=0)
    joblib.dump(legacy_record(clf), tmp_path / "v2_gzip.joblib", compress=("gzip", 3))
    for name in ("v1.joblib", "v2.joblib", "v2_raw.joblib", "v2_gzip.joblib"):
        for read in (load_model, read_model):
            with pytest.raises(UntrustedModelError, match="legacy pickle format") as info:
                read(tmp_path / name)
            assert name in str(info.value) and "trusted=True" in str(info.value)
            assert "convert_model" in str(info.value)
        same_predictions(clf, load_model(tmp_path / name, trusted=True), graphs)
        assert read_model(tmp_path / name, trusted=True)["classes"] == clf.classes_.tolist()


class _OwnLearner:
    """A learner of the user's own: not a type a model file may hold."""


def test_save_model_refuses_what_it_cannot_record(clf, tmp_path):
    with pytest.raises(NotFittedError):
        save_model(tmp_path / "u.skops", ParsimoniousMRFClassifier())
    with pytest.raises(ValueError, match="entries of the record"):
        save_model(tmp_path / "c.skops", clf, classes=["a"])
    with pytest.raises(ValueError, match="'tags' is a set; the record is JSON"):
        save_model(tmp_path / "j.skops", clf, tags={"a"})
    with pytest.raises(ValueError, match="the key 1 "):
        save_model(tmp_path / "k.skops", clf, settings={1: "a"})
    odd = copy.deepcopy(clf)
    odd.learner_ = _OwnLearner()
    with pytest.raises(TypeError, match=r"types a model file may not hold.*_OwnLearner"):
        save_model(tmp_path / "o.skops", odd)
    from sklearn.linear_model import LogisticRegression

    lr = LogisticRegression().fit([[0.0], [1.0]], [0, 1])
    with pytest.raises(TypeError, match=r"sklearn\.linear_model\._logistic\.LogisticRegression"):
        save_model(tmp_path / "lr.skops", lr)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written, no temporary


def test_a_model_file_of_the_flat_0_1_layout_still_loads():
    """A file written by 0.1.0 before the subpackages (commit 52fe65a) loads and predicts
    as it did then, without warning about the old module paths its pickle names, if it is
    trusted; without trusted=True it is refused unread."""
    data = Path(__file__).resolve().parents[1] / "data"
    with pytest.raises(UntrustedModelError, match="legacy pickle format"):
        load_model(data / "model_0.1.0.joblib")
    with pytest.raises(UntrustedModelError, match="legacy pickle format"):
        read_model(data / "model_0.1.0.joblib")
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        record = read_model(data / "model_0.1.0.joblib", trusted=True)
        estimator = load_model(data / "model_0.1.0.joblib", trusted=True)
    scenes = make_indoor_scenes(3, kind="office", random_state=0)
    pred = record["estimator"].predict(scenes[:1])[0]
    np.testing.assert_array_equal(pred, np.load(data / "model_0.1.0_predictions.npy"))
    np.testing.assert_array_equal(estimator.predict(scenes[:1])[0], pred)
    assert record["version"] == "0.1.0" and record["format_version"] == 2
