"""benchmarks/learning_speed.py on a tiny bench file: every section runs, no timings asserted."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "learning_speed.py"


@pytest.fixture(scope="module")
def ls():
    spec = importlib.util.spec_from_file_location("learning_speed", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _write_bench(path, n=6, K=3, seed=0):
    """``n`` graphs in ssvm_graphs.npz's format: constant last columns, a train/test split."""
    rng = np.random.default_rng(seed)
    out = {"n": n}
    for k in range(n):
        m = int(rng.integers(5, 8))
        y = np.arange(m) % K if k == 0 else rng.integers(0, K, m)  # scene 0 has every class
        nf = np.hstack([2.0 * np.eye(K)[y] + rng.standard_normal((m, K)),
                        rng.standard_normal((m, 1)), np.ones((m, 1))])
        i, j = np.triu_indices(m, 1)
        sel = rng.choice(len(i), size=min(len(i), 2 * m), replace=False)
        e = np.stack([i[sel], j[sel]], axis=1)
        ef = np.hstack([(y[e[:, 0]] == y[e[:, 1]])[:, None] + 0.3 * rng.standard_normal(
            (len(e), 1)), np.ones((len(e), 1))])
        out.update({f"nf_{k}": nf, f"e_{k}": e, f"ef_{k}": ef, f"y_{k}": y})
    out["train_idx"] = np.arange(4)
    out["test_idx"] = np.arange(4, n)
    np.savez(path, **out)
    return path


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    return _write_bench(tmp_path_factory.mktemp("bench") / "tiny.npz")


@pytest.fixture(scope="module")
def graphs(ls, bench):
    return ls.load_bench(bench)


def test_c_conversions(ls):
    # the README's figures: pystruct C=0.1, tol=0.01 on 30 scenes of 47.9 segments
    C, tol = ls.pystruct_to_ours(0.1, 0.01, 30, 47.9)
    assert C == pytest.approx(0.0626, abs=5e-5) and tol == pytest.approx(2.09e-4, abs=5e-7)
    # ours back to pystruct's: C_ours N / n is C_pystruct, liblinear's C for the node-only SVM
    assert ls.ours_to_liblinear(C, 30, 47.9) == pytest.approx(0.1)
    assert ls.ours_to_liblinear(0.0626, 30, 47.9) == pytest.approx(0.0626 * 47.9 / 30)


def test_liblinear_c_matches_the_exact_rescaling_for_equal_scenes(ls):
    # scenes of one size: the exact problem's sample weights are all C_liblinear times the
    # row scaling 1/m_j = N of liblinear_problem
    from sklearn_scenecrf import SceneGraph
    from sklearn_scenecrf.learning._crammer_singer import liblinear_problem

    rng = np.random.default_rng(1)
    graphs = [SceneGraph(rng.standard_normal((5, 3)), labels=np.arange(5) % 3)
              for _ in range(4)]
    X, y, margin, weight = ls.node_problem(graphs, np.arange(3), 0.3)
    Xs, ys, sw = liblinear_problem(X, y, margin, weight)
    # LinearSVC's per-row bound C_l * sw, on rows scaled by N: the same as sw on rows x/m
    assert np.allclose(sw, 0.3 / 4 / 5)
    assert np.allclose(Xs.toarray(), X * 5)
    # plain rows, liblinear C: C_l x_j per row with the weights N times ours
    assert ls.ours_to_liblinear(0.3, 4, 5.0) == pytest.approx(0.3 * 5 / 4)


def test_load_bench_drops_the_constant_columns(ls, graphs):
    train, test = graphs
    assert len(train) == 4 and len(test) == 2
    assert train[0].node_features.shape[1] == 4  # 3 + 1 of the file's 5 columns
    assert train[0].edge_features["f"].shape[1] == 1


def test_shared_section(ls, graphs):
    train, test = graphs
    res = ls.run_shared(train, test, ["auto", "bcfw"], max_iter=4, repeat=1, oracle_repeat=2,
                        warmup=False)
    assert {"problem", "linearsvc", "linearsvc_after", "rows", "reference"} <= set(res)
    assert res["problem"]["C"] == pytest.approx(0.1 * 4 / np.mean([g.n_nodes for g in train]))
    assert [r["learner"] for r in res["rows"]] == ["auto", "bcfw"]
    for r in res["rows"]:
        assert "error" not in r, r.get("error")
        for key in ("fit_seconds", "fit_cpu_seconds", "n_iter", "converged", "duality_gap",
                    "test_accuracy", "oracle_ms", "x_linearsvc", "history", "oracles",
                    "expansion_oracle"):
            assert key in r, key
        assert 0.0 <= r["test_accuracy"] <= 1.0
        exp = r["expansion_oracle"]
        assert "error" not in exp, exp
        assert exp["first_ms"] > 0 and exp["median_ms"] > 0 and exp["scenes"] == 4
    text = ls.format_shared(res)
    assert "LinearSVC" in text and "pystruct" in text and "5.8" in text


def test_node_only_section(ls, graphs):
    train, test = graphs
    res = ls.run_node_only(train, test, [0.01, 1.0], max_iter=20)
    (d,) = res["datasets"]
    assert [r["C"] for r in d["rows"]] == [0.01, 1.0]
    for r in d["rows"]:
        for key in ("ours_seconds", "ours_converged", "ours_n_iter", "ours_test_accuracy",
                    "liblinear_seconds", "liblinear_test_accuracy", "ratio",
                    "ours_objective", "liblinear_objective", "predictions_agree"):
            assert key in r, key
        # the same problem: objectives close (both solvers near its optimum)
        assert r["ours_objective"] == pytest.approx(r["liblinear_objective"], rel=0.05)
    assert set(d["predictions_differ_across_C"]) == {"ours", "liblinear"}
    assert "same predictions" in ls.format_node_only(res)


def test_scaling_section(ls, graphs):
    train, test = graphs
    gen = ls.generate_graphs(train, 7, noise=0.05, random_state=3)
    assert len(gen) == 7
    again = ls.generate_graphs(train, 7, noise=0.05, random_state=3)
    assert all(np.array_equal(a.node_features, b.node_features) for a, b in zip(gen, again))
    res = ls.run_scaling(train, test, [3, 6], max_iter=3, warmup=False)
    assert [r["n_scenes"] for r in res["rows"]] == [3, 6]
    assert res["ratio_last_to_first"] > 0 and "fit_seconds" in res["rows"][0]
    assert "time ratio" in ls.format_scaling(res)


def test_gap_curve_and_plot(ls, tmp_path):
    shared = {"problem": {"C": 0.1, "tol": 1e-3},
              "rows": [{"learner": "a", "fit_seconds": 1.0, "converged": True,
                        "history": [{"seconds": 0.05, "gap": np.inf, "certified": False},
                                    {"seconds": 0.1, "gap": np.inf, "certified_gap": 0.7,
                                     "certified": False},
                                    {"seconds": 0.2, "gap": 0.5, "certified": False},
                                    {"seconds": 0.3, "gap": 0.4, "certified_gap": 1e-4,
                                     "certified": True}]},
                       {"learner": "b", "fit_seconds": 1.0, "converged": False,
                        "history": [{"seconds": 0.1, "objective": 2.0, "dual": 1.0},
                                    {"seconds": 0.2, "objective": 1.5, "dual": 0.5}]}]}
    t, g, c = ls.gap_curve(shared["rows"][0]["history"])
    assert t == [0.1, 0.2, 0.3] and g == [0.7, 0.5, 1e-4] and c == [False, False, True]
    assert ls.gap_curve(shared["rows"][1]["history"])[1] == [1.0, 0.5]  # best dual so far
    out = ls.run_plot(shared, tmp_path / "sub" / "gap.png")
    png = tmp_path / "sub" / "gap.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out["points"] == {"a": 3, "b": 2}
    assert [p.name for p in png.parent.iterdir()] == ["gap.png"]  # no temporary left


def test_fit_timeout_stops_a_fit_and_keeps_its_progress(ls, graphs):
    train, test = graphs
    # long enough for a few passes over the 30 scenes, each of which logs a line
    row, clf = ls.fit_structured(train, test, 0.1, 0.0, "bcfw", max_iter=10 ** 6,
                                 fit_timeout=1.5)
    assert clf is None and row["timed_out"] and row["fit_seconds"] >= 1.5
    assert row["progress"] and "BCFW pass" in row["progress"][-1]
    text = ls.format_shared({"problem": {"C": 0.1, "tol": 0.0, "C_pystruct": 0.1,
                                         "tol_pystruct": 0.0, "n_scenes": 4,
                                         "mean_segments": 6.0},
                             "linearsvc": {"fit_seconds": 1.0, "n_iter": 1,
                                           "test_accuracy": 0.5, "fit_seconds_each": [1.0]},
                             "linearsvc_after": {"fit_seconds": 1.0},
                             "rows": [dict(row, x_linearsvc=row["fit_seconds"])],
                             "reference": ls.REFERENCE})
    assert "last progress lines" in text and "| >" in text


def _run(*args, cwd):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def test_missing_bench_file_exits_1_with_one_line(tmp_path):
    res = _run("--bench", str(tmp_path / "nope.npz"), "--sections", "shared", cwd=tmp_path)
    assert res.returncode == 1
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "nope.npz" in lines[0] and "not found" in lines[0]


def test_help_and_bad_sections(tmp_path):
    res = _run("--help", cwd=tmp_path)
    assert res.returncode == 0 and "--sections" in res.stdout and "--node-C" in res.stdout
    res = _run("--sections", "shared,bogus", cwd=tmp_path)
    assert res.returncode == 2 and "bogus" in res.stderr


def test_main_writes_json_and_plot(ls, tmp_path, bench, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = ls.main(["--bench", str(bench), "--sections", "node_only,plot", "--learners", "bcfw",
                    "--max-iter", "3", "--node-C", "1", "--repeat", "1", "--oracle-repeat",
                    "1", "--no-warmup", "--json", "out.json"])
    assert code == 0
    out = json.loads((tmp_path / "out.json").read_text())
    assert {"shared", "node_only", "plot"} <= set(out)
    assert (tmp_path / "learning_gap.png").is_file()  # the default: the current directory
    stdout = capsys.readouterr().out
    assert "## node_only" in stdout and "## plot" in stdout
    assert "## shared" not in stdout  # fitted for the plot, not printed
