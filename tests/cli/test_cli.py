"""The ``scenecrf`` command line, end to end in subprocesses, on small simulated scans."""

import csv
import errno
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sklearn_scenecrf.cli import MODEL_FORMAT, load_model, main
from sklearn_scenecrf.pointcloud import HOME_OBJECT_PARTS, OFFICE_CLASSES, read_scene

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--n-views", "4", "--image-size", "80x60"]
FAST = ["--tol", "0.1", "--max-iter", "30", "-q"]


def run(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "sklearn_scenecrf", *map(str, args)],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def assert_clean_error(res, code, *words):
    assert res.returncode == code, res.stderr
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("scenecrf"), lines[0]
    for w in words:
        assert w in lines[0], lines[0]


def assert_one_line(res, code, *words):
    """The whole of stderr is one line, ``scenecrf ...: error: ...``, holding ``words``."""
    assert res.returncode == code, res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("scenecrf") and ": error: " in lines[0], lines[0]
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def call(capsys, *args):
    """``main`` in this process (argument errors need no new interpreter)."""
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Four simulated office scans as .ply files and a model trained on three of them."""
    d = tmp_path_factory.mktemp("cli")
    (d / "train").mkdir()
    res = run("simulate", 4, "--out-dir", "train", "--random-state", "0", *SMALL, "-q", cwd=d)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count(".ply: ") == 4
    (d / "train" / "office_003.ply").rename(d / "test_office_000.ply")  # held out
    res = run("train", "train", "--kind", "office", "--out", "office.skops", *FAST, cwd=d)
    assert res.returncode == 0, res.stderr
    assert "wrote office.skops" in res.stdout
    return d


def test_simulate_writes_labelled_scans(work):
    files = sorted((work / "train").glob("*.ply"))
    assert [f.name for f in files] == ["office_000.ply", "office_001.ply", "office_002.ply"]
    s = read_scene(files[0])
    assert s.labels is not None and set(s.labels) <= set(OFFICE_CLASSES)
    assert s.colors is not None and s.camera_index is not None


def test_train_records_what_label_reports(work):
    rec = load_model(work / "office.skops")
    assert rec["format"] == MODEL_FORMAT
    assert rec["kind"] == "office" and rec["context_range"] == 0.3
    assert rec["n_scenes"] == 3 and rec["potentials"] == "parsimonious"
    clf = rec["pipeline"].steps[-1][1]
    assert rec["classes"] == clf.classes_.tolist()
    assert clf.get_params()["object_parts"] == rec["object_parts"]
    assert rec["pipeline"].named_steps["edges"].context_range == 0.3


def test_train_simulated_home(work):
    res = run("train", "--simulate", 2, "--kind", "home", "--n-views", 3, "--image-size", "80x60",
              "--out", "home.joblib", *FAST, cwd=work)
    assert res.returncode == 0, res.stderr
    rec = load_model(work / "home.joblib")
    assert rec["kind"] == "home" and rec["context_range"] == 0.6
    assert rec["object_parts"] == HOME_OBJECT_PARTS
    assert rec["source"].startswith("simulated home")


def test_label_writes_a_coloured_cloud_and_a_consistent_segment_table(work):
    res = run("label", "office.skops", "test_office_000.ply", "--out-dir", ".", cwd=work)
    assert res.returncode == 0, res.stderr
    assert "[4/4] writing" in res.stderr  # progress on stderr
    assert "segments" in res.stdout and "wrote" in res.stdout
    assert "model: sklearn-scenecrf" in res.stdout and "office" in res.stdout  # the record
    with open(work / "test_office_000_segments.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["segment_id", "label", "n_points", "centroid_x", "centroid_y",
                             "centroid_z", "score"]
    assert f"{len(rows)} segments" in res.stdout
    with open(work / "test_office_000_labelled.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    out = read_scene(work / "test_office_000_labelled.ply")
    scan = read_scene(work / "test_office_000.ply")
    np.testing.assert_array_equal(out.points, scan.points)
    classes = load_model(work / "office.skops")["classes"]
    for r in rows:
        mine = out.segments == int(r["segment_id"])
        assert mine.sum() == int(r["n_points"])
        assert set(out.labels[mine]) == {r["label"]} and r["label"] in classes
        np.testing.assert_allclose(out.points[mine].mean(axis=0),
                                   [float(r[f"centroid_{a}"]) for a in "xyz"], atol=1e-4)
        assert float(r["score"]) >= -1e-6
    assert set(out.labels[out.segments < 0]) <= {""}
    # coloured by class: points of one class share one colour
    wall = out.labels == "wall"
    assert len(np.unique(out.colors[wall], axis=0)) == 1


def test_label_up_keeps_the_outputs_in_the_scan_coordinates(work):
    # a scan turned on its side, labelled with --up: the same labels as the upright scan
    from scipy.spatial.transform import Rotation

    from sklearn_scenecrf.pointcloud import write_scene

    scan = read_scene(work / "test_office_000.ply")
    R = Rotation.from_euler("xz", [90, 20], degrees=True).as_matrix()
    assert scan.cameras is None  # (a PLY keeps no poses: normals face a point above)
    write_scene(scan.replace(points=scan.points @ R.T), work / "side.ply")
    up = ",".join(f"{v:.12f}" for v in R[:, 2])  # where +z went
    res = run("label", "office.skops", "side.ply", "--out-dir", "side", "--up", up, cwd=work)
    assert res.returncode == 0, res.stderr
    out = read_scene(work / "side" / "side_labelled.ply")
    side = read_scene(work / "side.ply")
    np.testing.assert_array_equal(out.points, side.points)  # the scan's own coordinates
    upright = read_scene(work / "test_office_000_labelled.ply")  # (the test above)
    assert np.mean(out.labels == upright.labels) > 0.95
    with open(work / "side" / "side_segments.csv") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        mine = out.segments == int(r["segment_id"])
        np.testing.assert_allclose(out.points[mine].mean(axis=0),
                                   [float(r[f"centroid_{a}"]) for a in "xyz"], atol=1e-3)
    res = run("label", "office.skops", "side.ply", "--out-dir", "side2", cwd=work)
    assert res.returncode == 0 and "probably tilted" in res.stderr
    res = run("label", "office.skops", "side.ply", "--out-dir", "side3", "--up", "0,0,0",
              cwd=work)
    assert_clean_error(res, 2, "--up")


def test_find_reports_the_objects_and_agrees_with_label(work):
    res = run("find", "office.skops", "test_office_000.ply", "wall", "--json", "walls.json",
              "--png", "walls.png", "-q", cwd=work)
    assert res.returncode == 0, res.stderr
    report = json.loads((work / "walls.json").read_text())
    assert report["class"] == "wall" and report["objects"]
    assert "rank" in res.stdout and "wall" in res.stdout
    assert (work / "walls.png").read_bytes()[:4] == b"\x89PNG"
    scan = read_scene(work / "test_office_000.ply")
    lo, hi = scan.points.min(axis=0), scan.points.max(axis=0)
    for o in report["objects"]:
        assert o["label"] == "wall" and o["parts"] == ["wall"]
        assert np.all(np.asarray(o["centroid"]) >= lo) and np.all(np.asarray(o["centroid"]) <= hi)
        np.testing.assert_allclose(o["extent"], np.subtract(o["bbox_max"], o["bbox_min"]),
                                   atol=1e-4)
    scores = [o["score"] for o in report["objects"]]
    assert scores == sorted(scores, reverse=True)
    # every segment that `label` called wall is in exactly one wall object
    csv_path = work / "test_office_000_segments.csv"
    if not csv_path.exists():
        run("label", "office.skops", "test_office_000.ply", "-q", cwd=work)
    with open(csv_path) as fh:
        walls = sorted(int(r["segment_id"]) for r in csv.DictReader(fh) if r["label"] == "wall")
    assert sorted(s for o in report["objects"] for s in o["segment_ids"]) == walls


def test_find_json_to_stdout(work):
    res = run("find", "office.skops", "test_office_000.ply", "floor", "--json", "-", "-q",
              cwd=work)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)  # stdout holds only the JSON
    assert report["class"] == "floor" and report["scan"] == "test_office_000.ply"


def test_find_nothing_is_no_error(work, capsys, monkeypatch):
    from sklearn_scenecrf.search import predict_segments

    rec = load_model(work / "office.skops")
    pred = predict_segments(rec["pipeline"], read_scene(work / "test_office_000.ply"))
    absent = [c for c in rec["classes"] if c not in set(pred.labels)]
    if not absent:
        pytest.skip("the model predicts every class it knows in the scan")
    monkeypatch.chdir(work)
    res = call(capsys, "find", "office.skops", "test_office_000.ply", absent[0], "--json", "-",
               "-q")
    assert res.returncode == 0
    assert json.loads(res.stdout)["objects"] == []
    assert f"no {absent[0]!r} found" in res.stderr
    res = call(capsys, "find", "office.skops", "test_office_000.ply", absent[0],
               "--object-parts", "parts.txt", "-q")
    assert_clean_error(res, 2, "no such object-parts file", "parts.txt")


def test_find_unknown_class(work):
    res = run("find", "office.skops", "test_office_000.ply", "sofa", cwd=work)
    assert_clean_error(res, 2, "unknown class 'sofa'", "wall")



# -- honest defaults ------------------------------------------------------------------
def test_version_imports_nothing_heavy(tmp_path, python_code):
    res = run("--version", cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.startswith("sklearn-scenecrf "), res.stderr
    from sklearn_scenecrf import __version__

    assert res.stdout.split() == ["sklearn-scenecrf", __version__]
    code = ("import sys\n"
            "from sklearn_scenecrf.__main__ import main\n"
            "assert main(['--debug', '--version']) == 0\n"
            "print(sorted(m for m in ('numpy', 'sklearn', 'scipy', 'open3d', 'numba') "
            "if m in sys.modules))\n")
    res = python_code(code, tmp_path, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines() == [f"sklearn-scenecrf {__version__}", "[]"]


def test_the_lazy_package_still_gives_every_public_name():
    import sklearn_scenecrf

    assert set(sklearn_scenecrf.__all__) <= set(dir(sklearn_scenecrf))
    # the TYPE_CHECKING imports (for IDEs) name the same modules as the lazy table
    import ast

    tree = ast.parse(Path(sklearn_scenecrf.__file__).read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If)
                 and ast.unparse(n.test) == "typing.TYPE_CHECKING")
    typed = {a.name: node.module for node in block.body if isinstance(node, ast.ImportFrom)
             for a in node.names}
    assert typed == sklearn_scenecrf._LAZY
    from sklearn_scenecrf import Scene, make_indoor_scenes  # noqa: F401

    assert sklearn_scenecrf.pointcloud.Scene is Scene
    with pytest.raises(AttributeError, match="no_such_name"):
        sklearn_scenecrf.no_such_name  # noqa: B018


def test_simulate_and_train_simulate_share_no_scene(tmp_path):
    from sklearn_scenecrf.cli._commands import _scan_hash

    res = run("simulate", 2, "--out-dir", "a", *SMALL, "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (tmp_path / "parts.txt").write_text("wall nosuchclass\n")
    res = run("train", "--simulate", 3, *SMALL, "--out", "m.skops", "--object-parts",
              "parts.txt", *FAST, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    # a class of the object parts that training never saw is named (point 3)
    assert "not in the training labels" in res.stderr and "nosuchclass" in res.stderr
    trained = set(load_model(tmp_path / "m.skops")["training_scan_hashes"])
    assert len(trained) == 3
    scans = sorted((tmp_path / "a").glob("*.ply"))
    assert len(scans) == 2 and not trained & {_scan_hash(read_scene(f)) for f in scans}
    res = run("label", "m.skops", scans[0], "--out-dir", "o", "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "trained on" not in res.stderr and "training scan" not in res.stdout


def test_labelling_a_training_scan_warns(work):
    rec = load_model(work / "office.skops")
    from sklearn_scenecrf.cli._commands import _scan_hash

    assert sorted(rec["training_scan_hashes"]) == sorted(
        _scan_hash(read_scene(f)) for f in (work / "train").glob("*.ply"))
    res = run("label", "office.skops", "train/office_001.ply", "--out-dir", "trained", "-q",
              cwd=work)
    assert res.returncode == 0, res.stderr
    notes = [ln for ln in res.stderr.splitlines() if "trained on" in ln]
    assert len(notes) == 1 and notes[0].startswith("note: train/office_001.ply"), res.stderr
    assert "(a training scan of the model)" in res.stdout
    res = run("find", "office.skops", "train/office_001.ply", "wall", "-q", cwd=work)
    assert res.returncode == 0 and "trained on" in res.stderr, res.stderr


def test_find_names_the_object_parts_the_model_never_saw(work):
    (work / "odd_parts.txt").write_text("wall sofa\n")
    res = run("find", "office.skops", "test_office_000.ply", "wall", "--object-parts",
              "odd_parts.txt", "-q", cwd=work)
    assert res.returncode == 0, res.stderr
    notes = [ln for ln in res.stderr.splitlines() if "never saw" in ln]
    assert len(notes) == 1 and "sofa" in notes[0] and "the model knows" in notes[0]
    assert "wall" in notes[0].split("the model knows")[1]


@pytest.mark.slow
def test_bad_files_give_one_line_errors(work, capsys, monkeypatch):
    good = (work / "test_office_000.ply").read_bytes()
    (work / "truncated.ply").write_bytes(good[: len(good) // 3])
    (work / "garbage.ply").write_bytes(b"not a point cloud\n" * 10)
    res = run("label", "office.skops", "truncated.ply", cwd=work)
    assert_clean_error(res, 2, "truncated.ply", "truncated")
    res = run("find", "office.skops", "garbage.ply", "wall", cwd=work)
    assert_clean_error(res, 2, "garbage.ply", "header")
    # a model file that is not ours: a scan, and a joblib file of something else (read
    # only with --trusted: it is a pickle)
    res = run("label", "test_office_000.ply", "test_office_000.ply", cwd=work)
    assert_clean_error(res, 2, "not a sklearn-scenecrf model file")
    import joblib

    joblib.dump({"weights": [1, 2]}, work / "other.joblib")
    res = run("find", "other.joblib", "test_office_000.ply", "wall", "--trusted", cwd=work)
    assert_clean_error(res, 2, "other.joblib", "not a sklearn-scenecrf model file")
    res = run("find", "other.joblib", "test_office_000.ply", "wall", cwd=work)
    assert_clean_error(res, 2, "other.joblib", "pickle", "--trusted")
    res = run("train", "truncated.ply", "--out", "x.skops", "-q", cwd=work)
    assert_clean_error(res, 2, "truncated.ply")
    assert not (work / "x.skops").exists()
    # missing files (in this process)
    monkeypatch.chdir(work)
    assert_clean_error(call(capsys, "label", "office.skops", "missing.ply", "-q"), 2,
                       "missing.ply")
    assert_clean_error(call(capsys, "find", "absent.skops", "test_office_000.ply", "wall"), 2,
                       "no such model file")
    assert_clean_error(call(capsys, "train", "nowhere/", "-q"), 2, "no such file or directory")


def test_bad_arguments(work, capsys, monkeypatch):
    monkeypatch.chdir(work)
    assert_clean_error(call(capsys, "train", "-q"), 2, "nothing to train on")
    assert_clean_error(call(capsys, "train", "train", "--simulate", 2, "-q"), 2, "not both")
    assert_clean_error(call(capsys, "train", "--simulate", 0), 2, "--simulate")
    assert_clean_error(call(capsys, "train", "--simulate", 1, "--C", "-1"), 2, "--C")
    assert_clean_error(call(capsys, "train", "--simulate", 1, "--inference", "magic"), 2,
                       "unknown inference method")
    assert_clean_error(call(capsys, "train", "--simulate", 1, "--image-size", "80"), 2,
                       "WIDTHxHEIGHT")
    assert_clean_error(call(capsys, "train", "--simulate", 1, "--out", "nodir/m.skops"), 2,
                       "directory nodir does not exist")
    assert_clean_error(call(capsys, "label", "office.skops", "test_office_000.ply",
                            "--out-dir", "office.skops"), 2, "is a file")
    assert_clean_error(call(capsys, "find", "office.skops", "test_office_000.ply", "wall",
                            "--max-gap", "0"), 2, "--max-gap")
    assert_clean_error(call(capsys, "find", "office.skops", "test_office_000.ply", "wall",
                            "--json", "nodir/x.json"), 2, "nodir")


def test_help_of_every_subcommand(capsys):
    for cmd, words in [("train", ["--simulate", "--object-parts", "--context-range", "--out"]),
                       ("label", ["--out-dir", "segment_id", "--inference"]),
                       ("find", ["CLASS", "--max-gap", "--json"]),
                       ("simulate", ["--kind", "--out-dir"]),
                       ("reproduce", ["--data", "--rows", "--C-grid", "--loss",
                                      "SCENECRF_CORNELL_DIR"])]:
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        text = capsys.readouterr().out
        for w in words:
            assert w in text, (cmd, w)


def test_demo_keeps_its_options(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = capsys.readouterr().out
    for opt in ["--n-scenes", "--kinds", "--C", "--train-inference", "--inference", "--tol",
                "--max-iter", "--out", "--random-state", "--n-jobs", "--data",
                "--cornell-models", "--cornell-C", "--quiet"]:
        assert opt in text
    with pytest.raises(SystemExit) as exc:
        main(["demo", "--n-scenes", "3"])
    assert exc.value.code == 2
    assert "at least 4" in capsys.readouterr().err


def test_reproduce_without_the_data_fails_clearly(tmp_path, capsys):
    res = run("reproduce", "--data", tmp_path / "no_such_dir", cwd=tmp_path)
    assert_clean_error(res, 2, "Cornell data directory", "does not exist")
    res = call(capsys, "reproduce", "--data", tmp_path, "--rows", "chance,everything")
    assert_clean_error(res, 2, "unknown rows", "everything")
    res = call(capsys, "reproduce", "--data", tmp_path, "--rows", "chance")
    assert_clean_error(res, 2, "holds neither home/datas_*.txt nor home_data_nodefeats.txt")
    res = call(capsys, "reproduce", "--data", tmp_path, "--loss", "hamming")
    assert_clean_error(res, 2, "--loss", "hamming")


@pytest.mark.slow
def test_reproduce_quick_rows_on_the_cornell_data(cornell_dir, tmp_path):
    # chance, and node-only on image features with two rounds (a smoke test of the path,
    # not of the figure: the full rows take minutes)
    quick = ["--rows", "chance,svm_node_only_image", "--C", "1", "--max-iter", "2",
             "--bootstrap", "50"]
    res = run("reproduce", "--data", cornell_dir, *quick, "--json", "t.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    line = next(ln for ln in res.stdout.splitlines() if " chance " in ln)
    assert "29.38" in line  # the paper's figure beside ours
    assert "38.00" in next(ln for ln in res.stdout.splitlines() if ln.startswith("image "))
    table = json.loads((tmp_path / "t.json").read_text())
    assert table["edge_features"] == "paper"  # the default, named in the record
    assert table["loss"] == "micro"
    rows = table["rows"]
    assert [r["algorithm"] for r in rows] == ["chance", "svm_node_only"]
    assert 20 < rows[0]["micro_precision"] < 40  # the majority class's share
    assert all(0 <= r["macro_recall"] <= 100 for r in rows)
    assert table["bootstrap"] == 50
    for r in rows:
        assert all(lo <= hi for lo, hi in r["intervals"].values())
        for k in ("micro_precision", "micro_recall"):  # (macro figures may lie outside)
            lo, hi = r["intervals"][k]
            assert lo <= r[k] <= hi, (r["algorithm"], k)
    assert "95 % interval, 50 scene resamples: micro P" in res.stdout
    # the benchmark script is a thin wrapper: the same table
    bench = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "cornell_table1.py"),
                            "--data", str(cornell_dir), *quick],
                           capture_output=True, text=True, cwd=tmp_path, timeout=300,
                           env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert bench.returncode == 0, bench.stderr
    assert bench.stdout.strip() == res.stdout.strip()


def test_reproduce_hands_its_learner_settings_to_the_mrf_rows(cornell_dir, monkeypatch):
    from sklearn_scenecrf import ParsimoniousMRFClassifier
    from sklearn_scenecrf.experiments import _table1 as reproduce

    seen = []

    class Stop(Exception):
        pass

    class Recorder(ParsimoniousMRFClassifier):
        def fit(self, X, y=None):
            seen.append(self.get_params())
            raise Stop

    monkeypatch.setattr(reproduce, "ParsimoniousMRFClassifier", Recorder)
    with pytest.raises(Stop):
        reproduce.run_table1(cornell_dir, rows=["svm_mrf_parsimon"], C=0.5, loss="macro")
    # the defaults are the settings of the README's figures
    assert {k: seen[0][k] for k in ["C", "loss", "train_inference", "tol", "stabilization",
                                    "edge_scale", "max_iter", "potentials"]} == {
        "C": 0.5, "loss": "macro", "train_inference": "qpbo", "tol": 0.005,
        "stabilization": 0.1, "edge_scale": 1.0, "max_iter": 1000, "potentials": "parsimonious"}


def test_reproduce_searches_the_tolerances_it_is_given(cornell_dir, monkeypatch):
    from sklearn_scenecrf.experiments import _table1 as reproduce

    grids = []

    class Stop(Exception):
        pass

    def record(make, data, grid, **kw):
        grids.append(grid)
        assert kw["n_repeats"] == 2 and kw["random_state"] == 3  # --inner-repeats, seeded
        tols = [make(s).tol for s in grid]
        assert tols == [s["tol"] for s in grid]  # each candidate reaches its classifier
        raise Stop

    monkeypatch.setattr(reproduce, "choose_setting", record)
    with pytest.raises(Stop):
        reproduce.run_table1(cornell_dir, rows=["svm_mrf_parsimon"], C=1, tol=[0.005, 0.05],
                             inner_repeats=2, random_state=3)
    assert [s["tol"] for s in grids[0]] == [0.005, 0.05]
    assert {s["C"] for s in grids[0]} == {1.0}


def write_legacy_model(path, record, **changes):
    """A model file of the legacy pickle format (sklearn-scenecrf 0.1: format 2, a joblib
    record with the estimator pickled inside) holding ``record``'s estimator."""
    import hashlib
    import pickle

    import joblib

    blob = pickle.dumps(record["estimator"], protocol=pickle.HIGHEST_PROTOCOL)
    legacy = {k: v for k, v in record.items()
              if k not in ("estimator", "pipeline", "skops_version")}
    legacy.update(format_version=2, estimator_sha256=hashlib.sha256(blob).hexdigest(),
                  estimator_pickle=blob, **changes)
    joblib.dump(legacy, path, compress=3)
    return Path(path)


def test_a_model_file_of_another_release_or_damaged_is_one_line(work, capsys, monkeypatch,
                                                               tmp_path):
    from sklearn_scenecrf import __version__

    # the current format (a zip of record.json and the estimator) of another release
    with zipfile.ZipFile(work / "office.skops") as z:
        entries = {n: z.read(n) for n in z.namelist()}
    record = json.loads(entries["record.json"])
    record["version"] = "9.0.0"
    entries["record.json"] = json.dumps(record).encode()
    with zipfile.ZipFile(tmp_path / "future.skops", "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)
    good = (work / "office.skops").read_bytes()
    (tmp_path / "cut.skops").write_bytes(good[: len(good) // 2])
    # a legacy file of another release: refused on its version, before it is unpickled
    write_legacy_model(tmp_path / "future.joblib", load_model(work / "office.skops"),
                       version="9.0.0")
    monkeypatch.chdir(work)
    res = call(capsys, "label", tmp_path / "future.skops", "test_office_000.ply", "-q")
    assert_one_line(res, 2, "future.skops", "sklearn-scenecrf 9.0.0",
                    f"this is sklearn-scenecrf {__version__}")
    res = call(capsys, "label", tmp_path / "future.joblib", "test_office_000.ply", "-q",
               "--trusted")
    assert_one_line(res, 2, "future.joblib", "sklearn-scenecrf 9.0.0",
                    f"this is sklearn-scenecrf {__version__}")
    res = call(capsys, "find", tmp_path / "cut.skops", "test_office_000.ply", "wall")
    assert_clean_error(res, 2, "cut.skops", "not a sklearn-scenecrf model file", "corrupted")


# -- nothing lost: no output is written onto an input --------------------------------
def snapshot(folder):
    """Every entry under ``folder``: a file's bytes, a link's target, a directory."""
    seen = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(folder))
            if p.is_symlink():
                seen[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                seen[rel] = ("dir",)
            else:
                seen[rel] = ("file", p.read_bytes(), p.stat().st_ino)
    return seen


@pytest.fixture
def inputs(work, tmp_path):
    """A model, a scan and an object-parts file in a fresh folder, with symbolic and
    hard links to them and output folders whose default names lead onto them."""
    d = tmp_path
    (d / "m.skops").write_bytes((work / "office.skops").read_bytes())
    (d / "scan.ply").write_bytes((work / "test_office_000.ply").read_bytes())
    (d / "parts.txt").write_text("chairBase chairBackRest\ntableTop tableLeg\n")
    (d / "scans").mkdir()
    for name in ("a.ply", "b.ply"):
        (d / "scans" / name).write_bytes((work / "train" / "office_000.ply").read_bytes())
    (d / "sub").mkdir()
    (d / "link.ply").symlink_to("scan.ply")
    os.link(d / "scan.ply", d / "hard.ply")
    (d / "mlink").symlink_to("m.skops")
    os.link(d / "m.skops", d / "mhard")
    (d / "partslink").symlink_to("parts.txt")
    # output folders: a default name in them is (a link to) an input
    (d / "out1").mkdir()
    (d / "out1" / "scan_segments.csv").symlink_to("../scan.ply")
    (d / "out2").mkdir()
    os.link(d / "m.skops", d / "out2" / "scan_labelled.ply")
    (d / "out3").mkdir()
    (d / "out3" / "scan_labelled.png").symlink_to(d / "m.skops")  # absolute link
    # a Cornell-like data folder (demo --data, reproduce --data)
    (d / "cornell" / "home").mkdir(parents=True)
    (d / "cornell" / "home" / "datas_1.txt").write_text("1 qid:1 1:0.5\n")
    (d / "cornell" / "office_prediction.png").write_bytes(b"\x89PNG not really")
    (d / "datalink").symlink_to("cornell/home/datas_1.txt")
    (d / "out4").mkdir()
    (d / "out4" / "home_prediction.ply").symlink_to("../cornell/home/datas_1.txt")
    return d


M, S = "m.skops", "scan.ply"
REFUSALS = [
    # label: the labelled cloud, the CSV, the PNG onto the scan or the model
    (["label", M, S, "--ply", S], "labelled cloud", "scan"),
    (["label", M, S, "--ply", "sub/../scan.ply"], "labelled cloud", "scan"),
    (["label", M, S, "--ply", "{tmp}/scan.ply"], "labelled cloud", "scan"),
    (["label", M, S, "--ply", "link.ply"], "labelled cloud", "scan"),  # symbolic link
    (["label", M, S, "--ply", "hard.ply"], "labelled cloud", "scan"),  # hard link
    (["label", M, "link.ply", "--ply", S], "labelled cloud", "scan"),  # the scan via a link
    (["label", M, S, "--csv", S], "segment table", "scan"),
    (["label", M, S, "--csv", M], "segment table", "model file"),
    (["label", M, S, "--csv", "mhard"], "segment table", "model file"),
    (["label", M, S, "--png", M], "picture", "model file"),
    (["label", M, S, "--png", "./mlink"], "picture", "model file"),
    (["label", M, S, "--png", "hard.ply"], "picture", "scan"),
    (["label", M, S, "--ply", "{tmp}/mlink"], "labelled cloud", "model file"),
    # an output folder, by the names written in it
    (["label", M, S, "--out-dir", "out1"], "segment table", "scan"),
    (["label", M, S, "--out-dir", "out2"], "labelled cloud", "model file"),
    (["label", M, S, "--out-dir", "{tmp}/out3"], "picture", "model file"),
    # refused before anything else is looked at (here: a missing model)
    (["label", "absent.skops", S, "--csv", S], "segment table", "scan"),
    # two outputs onto one file
    (["label", M, S, "--csv", "x.out", "--png", "x.out"], "both be written", "x.out"),
    # find: --json and --png onto the model, the scan, --object-parts
    (["find", M, S, "wall", "--json", S], "JSON file", "scan"),
    (["find", M, S, "wall", "--json", M], "JSON file", "model file"),
    (["find", M, S, "wall", "--json", "mlink"], "JSON file", "model file"),
    (["find", M, S, "wall", "--png", "hard.ply"], "picture", "scan"),
    (["find", M, S, "wall", "--png", "link.ply"], "picture", "scan"),
    (["find", M, S, "wall", "--object-parts", "parts.txt", "--json", "partslink"],
     "JSON file", "object-parts file"),
    (["find", M, S, "wall", "--object-parts", "partslink", "--png", "parts.txt"],
     "picture", "object-parts file"),
    (["find", M, S, "wall", "--json", "o.x", "--png", "./o.x"], "both be written", "o.x"),
    # train: the model file onto a scan (also one found in a folder) or --object-parts
    (["train", "scans", "--out", "scans/a.ply"], "model file", "scan"),
    (["train", S, "--out", "link.ply"], "model file", "scan"),
    (["train", S, "--out", "hard.ply"], "model file", "scan"),
    (["train", "link.ply", "--out", S], "model file", "scan"),
    (["train", "--simulate", "1", "--object-parts", "parts.txt", "--out", "partslink"],
     "model file", "object-parts file"),
    # convert-model: NEW onto OLD
    (["convert-model", M, M], "new model file", "old model file"),
    (["convert-model", M, "./sub/../m.skops"], "new model file", "old model file"),
    (["convert-model", M, "mhard"], "new model file", "old model file"),
    (["convert-model", M, "mlink", "--trusted"], "new model file", "old model file"),
    (["convert-model", "mlink", M], "new model file", "old model file"),
    # demo and reproduce: their outputs onto a file of the --data folder
    (["demo", "--data", "cornell", "--out", "cornell"], "office picture", "Cornell data file"),
    (["demo", "--data", "cornell", "--out", "out4", "--kinds", "home"], "home cloud",
     "Cornell data file"),
    (["reproduce", "--data", "cornell", "--json", "cornell/home/datas_1.txt"], "JSON file",
     "Cornell data file"),
    (["reproduce", "--data", "cornell", "--json", "datalink"], "JSON file",
     "Cornell data file"),
]


@pytest.mark.parametrize("argv, output, the_input", REFUSALS,
                         ids=[" ".join(r[0]) for r in REFUSALS])
def test_no_output_is_written_onto_an_input(inputs, capsys, monkeypatch, argv, output,
                                            the_input):
    monkeypatch.chdir(inputs)
    before = snapshot(inputs)
    res = call(capsys, *[a.replace("{tmp}", str(inputs)) for a in argv])
    line = assert_one_line(res, 2, output, the_input)
    assert "refusing to write" in line or "both be written" in line
    assert res.stdout == ""
    assert snapshot(inputs) == before  # nothing written, created or replaced


def test_an_output_elsewhere_is_not_refused(inputs, capsys, monkeypatch):
    # a link to an input is refused, a copy of it is not: label writes beside it
    monkeypatch.chdir(inputs)
    (inputs / "copy.ply").write_bytes((inputs / S).read_bytes())
    scan = (inputs / S).read_bytes()
    res = call(capsys, "label", M, S, "--ply", "copy.ply", "--out-dir", "new", "-q")
    assert res.returncode == 0, res.stderr
    assert read_scene(inputs / "copy.ply").labels is not None
    assert (inputs / S).read_bytes() == scan
    assert sorted(p.name for p in (inputs / "new").iterdir()) == [
        "scan_labelled.png", "scan_segments.csv"]


# -- every error is one line --------------------------------------------------------
# (argv, exit code, words of the line); "{M}" the model, "{S}" the scan, "{T}" a folder
ARGUMENT_ERRORS = [
    ([], 2, ["scenecrf: error:", "COMMAND"]),
    (["nosuch"], 2, ["invalid choice", "nosuch"]),
    (["label"], 2, ["scenecrf label: error:", "model, scan"]),
    (["label", "{M}", "{S}", "--frobnicate"], 2, ["unrecognized arguments", "--frobnicate"]),
    (["label", "{M}", "{S}", "--inference", "magic"], 2, ["unknown inference method"]),
    (["train", "--simulate", "0"], 2, ["--simulate"]),
    (["train", "--simulate", "1", "--C", "-1"], 2, ["--C"]),
    (["train", "--simulate", "1", "--image-size", "80"], 2, ["WIDTHxHEIGHT"]),
    (["find", "{M}", "{S}", "wall", "--max-gap", "0"], 2, ["--max-gap"]),
    (["demo", "--n-scenes", "3"], 2, ["scenecrf demo: error:", "at least 4"]),
    (["reproduce", "--data", "{T}", "--loss", "hamming"], 2, ["--loss", "hamming"]),
    (["convert-model", "only-one.joblib"], 2, ["NEW"]),
]
RUN_ERRORS = [
    # refused by the command line (CLIError)
    (["train", "-q"], 2, ["nothing to train on"]),
    (["label", "absent.skops", "{S}", "-q"], 2, ["no such model file", "absent.skops"]),
    (["label", "{M}", "missing.ply", "-q"], 2, ["missing.ply"]),
    (["label", "{M}", "{S}", "--out-dir", "{M}", "-q"], 2, ["is a file"]),
    (["label", "{M}", "{S}", "--ply", "x.txt", "-q"], 2, ["must end in .ply or .pcd"]),
    (["label", "{M}", "{T}", "-q"], 2, ["cannot read the scan"]),
    (["label", "{S}", "{S}", "-q"], 2, ["not a sklearn-scenecrf model file"]),
    (["find", "{M}", "{S}", "sofa", "-q"], 2, ["unknown class 'sofa'"]),
    (["find", "{M}", "{S}", "wall", "--json", "nodir/x.json", "-q"], 2, ["nodir"]),
    (["find", "{M}", "{S}", "wall", "--object-parts", "no.txt", "-q"], 2, ["no.txt"]),
    (["train", "--simulate", "1", "--out", "nodir/m.skops", "-q"], 2, ["does not exist"]),
    (["train", "--simulate", "1", "--out", "{M}/m.skops", "-q"], 2, ["is not a directory"]),
    (["train", "nowhere/", "-q"], 2, ["no such file or directory"]),
    (["convert-model", "absent.joblib", "new.skops"], 2, ["no such model file"]),
    (["convert-model", "{M}", "new.skops"], 2, ["nothing to convert"]),
    (["reproduce", "--data", "no_such_dir"], 2, ["does not exist"]),
    (["reproduce", "--data", "{T}", "--rows", "chance", "-q"], 2, ["holds neither"]),
    # a parameter the estimators refuse (a ValueError of the package)
    (["train", "--simulate", "1", *SMALL, "--n-jobs", "0", "-q"], 2,
     ["n_jobs", "Got 0", "InvalidParameterError"]),
]


def _argv(argv, work, tmp_path):
    return [a.replace("{M}", str(work / "office.skops"))
             .replace("{S}", str(work / "test_office_000.ply"))
             .replace("{T}", str(tmp_path)) for a in argv]


@pytest.mark.parametrize("argv, code, words", ARGUMENT_ERRORS,
                         ids=[" ".join(r[0]) or "(nothing)" for r in ARGUMENT_ERRORS])
def test_an_argument_error_is_one_line(work, capsys, monkeypatch, tmp_path, argv, code, words):
    monkeypatch.chdir(tmp_path)
    argv = _argv(argv, work, tmp_path)
    assert_one_line(call(capsys, *argv), code, *words)
    # no usage text; a traceback would show argparse only: none with --debug either
    assert_one_line(call(capsys, "--debug", *argv), code, *words)


@pytest.mark.parametrize("argv, code, words", RUN_ERRORS,
                         ids=[" ".join(r[0]) for r in RUN_ERRORS])
def test_an_error_is_one_line_and_the_traceback_only_with_debug(work, capsys, monkeypatch,
                                                                 tmp_path, argv, code, words):
    monkeypatch.chdir(tmp_path)
    argv = _argv(argv, work, tmp_path)
    line = assert_one_line(call(capsys, *argv), code, *words)
    for debug in (["--debug"], ["--traceback"]):
        res = call(capsys, *debug, *argv)
        assert res.returncode == code
        assert "Traceback (most recent call last)" in res.stderr
        assert res.stderr.splitlines()[-1] == line  # and the same line last
    # --debug after the subcommand works too
    res = call(capsys, argv[0], "--debug", *argv[1:])
    assert res.returncode == code and "Traceback" in res.stderr


def _scan(work):
    return read_scene(work / "test_office_000.ply")


FAILURES = [
    # what the package raises -> exit code, words of the one line
    ("simulate", TypeError("n_views must be an integer,\nnot 'four'"), 2,
     ["n_views must be an integer, not 'four'", "TypeError"]),
    ("simulate", ValueError("bad kind of room\n  (office or home)"), 2,
     ["bad kind of room (office or home)"]),
    ("simulate", OSError(errno.ENOENT, "No such file or directory", "rooms.cfg"), 2,
     ["rooms.cfg: No such file or directory"]),
    ("simulate", OSError(errno.EIO, "Input/output error"), 1, ["Input/output error"]),
    ("simulate", RuntimeError("the ray caster gave up"), 1,
     ["the ray caster gave up", "RuntimeError", "--debug"]),
    ("write", OSError(errno.ENOSPC, "No space left on device"), 1,
     ["cannot write the scan", "office_000.ply", "No space left on device"]),
    ("write", PermissionError(errno.EACCES, "Permission denied"), 2,
     ["cannot write the scan", "Permission denied"]),
]


@pytest.mark.parametrize("where, exc, code, words", FAILURES,
                         ids=[f"{w}-{type(e).__name__}-{c}" for w, e, c, _ in FAILURES])
def test_a_failure_inside_the_package_is_one_line(work, capsys, monkeypatch, tmp_path, where,
                                                  exc, code, words):
    import sklearn_scenecrf.pointcloud as pointcloud

    def fail(*args, **kwargs):
        raise exc

    if where == "simulate":
        monkeypatch.setattr(pointcloud, "make_indoor_scenes", fail)
    else:
        monkeypatch.setattr(pointcloud, "make_indoor_scenes", lambda *a, **k: [_scan(work)])
        monkeypatch.setattr(pointcloud, "write_scene", fail)
    monkeypatch.chdir(tmp_path)
    line = assert_one_line(call(capsys, "simulate", 1, "-q"), code, *words)
    res = call(capsys, "--debug", "simulate", 1, "-q")
    assert res.returncode == code and "Traceback" in res.stderr
    assert res.stderr.splitlines()[-1] == line
    assert list(tmp_path.iterdir()) == []  # no scan, no stray temporary file


def test_errors_in_a_new_interpreter_are_one_line(work, tmp_path):
    res = run("label", "absent.skops", "scan.ply", "-q", cwd=tmp_path)
    assert_one_line(res, 2, "scenecrf label: error: no such model file")
    res = run("label", "absent.skops", "scan.ply", cwd=tmp_path)  # after the progress
    assert_clean_error(res, 2, "no such model file")
    assert [ln for ln in res.stderr.splitlines() if ln.startswith("scenecrf")] == [
        "scenecrf label: error: no such model file: absent.skops"]
    res = run("label", "--out-dir", "x", cwd=tmp_path)
    assert_one_line(res, 2, "scenecrf label: error:", "model, scan")
    res = run("--debug", "label", "absent.skops", "scan.ply", cwd=tmp_path)
    assert res.returncode == 2 and "Traceback" in res.stderr
    assert res.stderr.splitlines()[-1].startswith("scenecrf label: error: no such model file")


# -- atomic writes -------------------------------------------------------------------
def test_a_failed_write_leaves_the_old_outputs_whole(work, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    scan = str(work / "test_office_000.ply")
    model = str(work / "office.skops")
    old = {name: f"old {name}\n".encode() for name in ("c.ply", "t.csv", "p.png", "o.json")}
    for name, data in old.items():
        (tmp_path / name).write_bytes(data)

    def disk_error(fd):
        raise OSError(errno.EIO, "Input/output error")

    # the labelled cloud: its fsync fails, the old file stays
    with monkeypatch.context() as m:
        m.setattr(os, "fsync", disk_error)
        res = call(capsys, "label", model, scan, "--ply", "c.ply", "--csv", "t.csv",
                   "--png", "p.png", "-q")
        assert_one_line(res, 1, "cannot write the labelled cloud c.ply", "Input/output error")
        # the JSON of find likewise
        res = call(capsys, "find", model, scan, "wall", "--json", "o.json", "-q")
        assert_one_line(res, 1, "cannot write the JSON file o.json", "Input/output error")

    # the segment table: the disk fills up after its first row
    real_writer = csv.writer

    def filling_writer(fh, *args, **kwargs):
        w = real_writer(fh, *args, **kwargs)

        class Writer:
            rows = 0

            def writerow(self, row):
                if self.rows:
                    raise OSError(errno.ENOSPC, "No space left on device")
                self.rows += 1
                return w.writerow(row)

        return Writer()

    with monkeypatch.context() as m:
        m.setattr(csv, "writer", filling_writer)
        res = call(capsys, "label", model, scan, "--ply", "c2.ply", "--csv", "t.csv",
                   "--png", "p.png", "-q")
        assert_one_line(res, 1, "cannot write the segment table t.csv", "No space left")
    assert {n: (tmp_path / n).read_bytes() for n in old} == old
    assert read_scene(tmp_path / "c2.ply").labels is not None  # written before the table
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*old, "c2.ply"])  # no .tmp


# -- model files: --trusted and convert-model -----------------------------------------
def test_a_legacy_model_file_needs_trusted(work, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(work)
    legacy = write_legacy_model(tmp_path / "old.joblib", load_model(work / "office.skops"))
    legacy_bytes = legacy.read_bytes()
    for argv in (["label", legacy, "test_office_000.ply", "--out-dir", tmp_path, "-q"],
                 ["find", legacy, "test_office_000.ply", "wall", "-q"]):
        line = assert_one_line(call(capsys, *argv), 2, "old.joblib", "pickle", "--trusted")
        assert f"scenecrf convert-model {legacy} NEW --trusted" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.joblib"]  # nothing written
    res = call(capsys, "find", legacy, "test_office_000.ply", "wall", "--json", "-", "-q",
               "--trusted")
    assert res.returncode == 0, res.stderr
    trusted_report = json.loads(res.stdout)

    # convert-model: refused without --trusted, saying why; then done once and for all
    new = tmp_path / "new.skops"
    line = assert_one_line(call(capsys, "convert-model", legacy, new), 2,
                           "old.joblib", "pickle", "runs whatever code", "--trusted")
    assert not new.exists()
    res = call(capsys, "convert-model", legacy, new, "--trusted")
    assert res.returncode == 0, res.stderr
    assert f"wrote {new}" in res.stdout
    assert legacy.read_bytes() == legacy_bytes  # the old file is left as it was
    assert zipfile.is_zipfile(new)
    res = call(capsys, "find", new, "test_office_000.ply", "wall", "--json", "-", "-q")
    assert res.returncode == 0, res.stderr  # no --trusted needed any more
    report = json.loads(res.stdout)
    assert report["objects"] == trusted_report["objects"]
    assert load_model(new)["kind"] == "office"  # the record's entries kept
    # converting the new file again: nothing to convert
    assert_one_line(call(capsys, "convert-model", new, tmp_path / "again.skops", "--trusted"),
                    2, "nothing to convert")


def test_every_command_that_reads_a_model_takes_trusted(capsys):
    for cmd in ("label", "find", "convert-model"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = capsys.readouterr().out
        assert "--trusted" in text and "--debug" in text, cmd


def test_train_verbose_shows_the_learning_rounds_and_quiet_excludes_it(tmp_path):
    base = ["train", "--simulate", 3, *SMALL, "--tol", "0.1", "--max-iter", "30"]
    res = run(*base, "--out", "v.skops", "-v", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "learning" in res.stderr and "gap=" in res.stderr and "target=" in res.stderr
    assert "round 1:" not in res.stderr  # per-round log lines only at -vv
    res = run(*base, "--out", "vv.skops", "-vv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "scenecrf: " in res.stderr and "round 1" in res.stderr
    res = run(*base, "--out", "q.skops", "-q", "-v", cwd=tmp_path)
    assert res.returncode == 2 and "not allowed with" in res.stderr
    # the saved model labels quietly
    assert load_model(tmp_path / "v.skops")["pipeline"].named_steps["mrf"].verbose == 0


def test_train_reads_other_formats_and_s3dis_rooms(tmp_path):
    # two simulated scans as .xyz (with labels) and one as an S3DIS room folder
    from sklearn_scenecrf.pointcloud import make_indoor_scenes, write_scene

    scans = make_indoor_scenes(3, n_views=3, image_size=(80, 60), random_state=4)
    data = tmp_path / "data"
    data.mkdir()
    for k, s in enumerate(scans[:2]):
        write_scene(s.replace(camera_index=None, cameras=None, intrinsics=None, pixels=None,
                              images=None), data / f"scan{k}.xyz")
    room = data / "room" / "Annotations"
    room.mkdir(parents=True)
    s = scans[2]
    for c in np.unique(s.labels):
        m = s.labels == c
        np.savetxt(room / f"{c}_1.txt", np.column_stack([s.points[m], 255 * s.colors[m]]),
                   fmt="%.6f")
    res = run("train", data, "--out", "m.skops", "--tol", "0.2", "--max-iter", "10", "-q",
              cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "trained on 3 scans" in res.stdout
    (tmp_path / "empty").mkdir()
    res = run("train", tmp_path / "empty", "--out", "n.skops", cwd=tmp_path)
    assert res.returncode == 2 and "holds no point files" in res.stderr


def test_train_and_label_attributes(tmp_path):
    res = run("simulate", 1, "--out-dir", "scans", *SMALL, "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    res = run("train", "--simulate", 4, *SMALL, "--attributes", "--out", "a.skops", *FAST,
              cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "10 attributes" in res.stdout and "attributes: wall floor" in res.stdout
    record = load_model(tmp_path / "a.skops")
    assert record["attribute_names"][:2] == ["wall", "floor"]
    assert record["pipeline"].named_steps["mrf"].multilabel
    (scan,) = sorted((tmp_path / "scans").glob("*.ply"))
    res = run("label", "a.skops", scan, "--out-dir", "o", "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("segment ")]
    assert lines and all(":" in ln for ln in lines)
    rows = list(csv.DictReader(open(tmp_path / "o" / f"{scan.stem}_segments.csv")))
    assert len(rows) == len(lines)
    for row, line in zip(rows, lines):
        on = [a for a in record["attribute_names"] if row[a] == "1"]
        assert row["attributes"] == ";".join(on)  # the words and the 0/1 columns agree
        assert line.split(": ", 1)[1] == (", ".join(on) or "(none)")
    out = read_scene(tmp_path / "o" / f"{scan.stem}_labelled.ply")
    assert out.attribute_names == tuple(record["attribute_names"])
    assert out.attributes.shape == (out.n_points, 10)
    # an inference that labels one class a segment cannot give attributes
    res = run("train", "--simulate", 2, *SMALL, "--attributes", "--out", "b.skops",
              "--inference", "expansion", *FAST, cwd=tmp_path)
    assert res.returncode == 2 and "with --attributes use qpbo, lp or mip" in res.stderr


def test_label_unsegmented_points_get_their_nearest_neighbours_label(tmp_path):
    res = run("simulate", 1, "--out-dir", "scans", *SMALL, "-q", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    res = run("train", "--simulate", 3, *SMALL, "--out", "m.skops", *FAST, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    (scan,) = sorted((tmp_path / "scans").glob("*.ply"))
    for flag, out in (([], "a"), (["--label-unsegmented"], "b")):
        res = run("label", "m.skops", scan, "--out-dir", out, "-q", *flag, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    a = read_scene(tmp_path / "a" / f"{scan.stem}_labelled.ply")
    b = read_scene(tmp_path / "b" / f"{scan.stem}_labelled.ply")
    free = a.segments < 0
    assert free.any() and (a.labels[free] == "").all() and (b.labels != "").all()
    np.testing.assert_array_equal(a.labels[~free], b.labels[~free])
