"""The ``scenecrf`` command line, end to end in subprocesses, on small simulated scans."""

import csv
import json
import os
import subprocess
import sys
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
    for w in words:
        assert w in lines[0], lines[0]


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
    res = run("train", "train", "--kind", "office", "--out", "office.joblib", *FAST, cwd=d)
    assert res.returncode == 0, res.stderr
    assert "wrote office.joblib" in res.stdout
    return d


def test_simulate_writes_labelled_scans(work):
    files = sorted((work / "train").glob("*.ply"))
    assert [f.name for f in files] == ["office_000.ply", "office_001.ply", "office_002.ply"]
    s = read_scene(files[0])
    assert s.labels is not None and set(s.labels) <= set(OFFICE_CLASSES)
    assert s.colors is not None and s.camera_index is not None


def test_train_records_what_label_reports(work):
    rec = load_model(work / "office.joblib")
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
    res = run("label", "office.joblib", "test_office_000.ply", "--out-dir", ".", cwd=work)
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
    classes = load_model(work / "office.joblib")["classes"]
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


def test_find_reports_the_objects_and_agrees_with_label(work):
    res = run("find", "office.joblib", "test_office_000.ply", "wall", "--json", "walls.json",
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
        run("label", "office.joblib", "test_office_000.ply", "-q", cwd=work)
    with open(csv_path) as fh:
        walls = sorted(int(r["segment_id"]) for r in csv.DictReader(fh) if r["label"] == "wall")
    assert sorted(s for o in report["objects"] for s in o["segment_ids"]) == walls


def test_find_json_to_stdout(work):
    res = run("find", "office.joblib", "test_office_000.ply", "floor", "--json", "-", "-q",
              cwd=work)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)  # stdout holds only the JSON
    assert report["class"] == "floor" and report["scan"] == "test_office_000.ply"


def test_find_nothing_is_no_error(work, capsys, monkeypatch):
    from sklearn_scenecrf.search import predict_segments

    rec = load_model(work / "office.joblib")
    pred = predict_segments(rec["pipeline"], read_scene(work / "test_office_000.ply"))
    absent = [c for c in rec["classes"] if c not in set(pred.labels)]
    if not absent:
        pytest.skip("the model predicts every class it knows in the scan")
    monkeypatch.chdir(work)
    res = call(capsys, "find", "office.joblib", "test_office_000.ply", absent[0], "--json", "-",
               "-q")
    assert res.returncode == 0
    assert json.loads(res.stdout)["objects"] == []
    assert f"no {absent[0]!r} found" in res.stderr
    res = call(capsys, "find", "office.joblib", "test_office_000.ply", absent[0],
               "--object-parts", "parts.txt", "-q")
    assert_clean_error(res, 1, "no such object-parts file", "parts.txt")


def test_find_unknown_class(work):
    res = run("find", "office.joblib", "test_office_000.ply", "sofa", cwd=work)
    assert_clean_error(res, 2, "unknown class 'sofa'", "wall")


@pytest.mark.slow
def test_bad_files_give_one_line_errors(work, capsys, monkeypatch):
    good = (work / "test_office_000.ply").read_bytes()
    (work / "truncated.ply").write_bytes(good[: len(good) // 3])
    (work / "garbage.ply").write_bytes(b"not a point cloud\n" * 10)
    res = run("label", "office.joblib", "truncated.ply", cwd=work)
    assert_clean_error(res, 1, "truncated.ply", "truncated")
    res = run("find", "office.joblib", "garbage.ply", "wall", cwd=work)
    assert_clean_error(res, 1, "garbage.ply", "header")
    # a model file that is not ours: a scan, and a joblib file of something else
    res = run("label", "test_office_000.ply", "test_office_000.ply", cwd=work)
    assert_clean_error(res, 1, "not a sklearn-scenecrf model file")
    import joblib

    joblib.dump({"weights": [1, 2]}, work / "other.joblib")
    res = run("find", "other.joblib", "test_office_000.ply", "wall", cwd=work)
    assert_clean_error(res, 1, "other.joblib", "not a sklearn-scenecrf model file")
    res = run("train", "truncated.ply", "--out", "x.joblib", "-q", cwd=work)
    assert_clean_error(res, 1, "truncated.ply")
    assert not (work / "x.joblib").exists()
    # missing files (in this process)
    monkeypatch.chdir(work)
    assert_clean_error(call(capsys, "label", "office.joblib", "missing.ply", "-q"), 1,
                       "missing.ply")
    assert_clean_error(call(capsys, "find", "absent.joblib", "test_office_000.ply", "wall"), 1,
                       "no such model file")
    assert_clean_error(call(capsys, "train", "nowhere/", "-q"), 1, "no such file or directory")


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
    assert_clean_error(call(capsys, "train", "--simulate", 1, "--out", "nodir/m.joblib"), 1,
                       "directory nodir does not exist")
    assert_clean_error(call(capsys, "label", "office.joblib", "test_office_000.ply",
                            "--out-dir", "office.joblib"), 1, "is a file")
    assert_clean_error(call(capsys, "find", "office.joblib", "test_office_000.ply", "wall",
                            "--max-gap", "0"), 2, "--max-gap")
    assert_clean_error(call(capsys, "find", "office.joblib", "test_office_000.ply", "wall",
                            "--json", "nodir/x.json"), 1, "nodir")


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
    assert_clean_error(res, 1, "Cornell data directory", "does not exist")
    res = call(capsys, "reproduce", "--data", tmp_path, "--rows", "chance,everything")
    assert_clean_error(res, 2, "unknown rows", "everything")
    res = call(capsys, "reproduce", "--data", tmp_path, "--rows", "chance")
    assert_clean_error(res, 1, "holds neither home/datas_*.txt nor home_data_nodefeats.txt")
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


def test_a_model_file_of_another_release_or_damaged_is_one_line(work, capsys, monkeypatch,
                                                               tmp_path):
    import joblib

    from sklearn_scenecrf import __version__

    record = joblib.load(work / "office.joblib")  # the record; the model stays pickled
    record["version"] = "9.0.0"
    joblib.dump(record, tmp_path / "future.joblib")
    good = (work / "office.joblib").read_bytes()
    (tmp_path / "cut.joblib").write_bytes(good[: len(good) // 2])
    monkeypatch.chdir(work)
    res = call(capsys, "label", tmp_path / "future.joblib", "test_office_000.ply", "-q")
    assert_clean_error(res, 1, "future.joblib", "sklearn-scenecrf 9.0.0",
                       f"this is sklearn-scenecrf {__version__}")
    res = call(capsys, "find", tmp_path / "cut.joblib", "test_office_000.ply", "wall")
    assert_clean_error(res, 1, "cut.joblib", "not a sklearn-scenecrf model file", "truncated")
