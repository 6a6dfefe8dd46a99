import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sklearn_scenecrf.experiments import COMPARED_INFERENCE

ROOT = Path(__file__).resolve().parents[1]


def _speed_benchmark(cwd, *args, timeout=120):
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / "inference_speed.py"),
                           *args], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


def test_inference_speed_benchmark_on_synthetic_graphs(tmp_path):
    # no data directory: the synthetic scene graphs, every backend on the same energies
    res = _speed_benchmark(tmp_path, "--repeat", "1", "--n-jobs", "1", "--json", "speed.json",
                           timeout=300)
    assert res.returncode == 0, res.stderr
    rows = {r["inference"]: r for r in json.loads((tmp_path / "speed.json").read_text())["rows"]}
    assert list(rows) == list(COMPARED_INFERENCE)
    assert all(m in res.stdout for m in rows)
    for m, r in rows.items():
        assert 0 < r["median_ms"] <= r["p90_ms"] <= r["max_ms"]
        assert r["correct"] <= r["labelled"] <= r["segments"]
        if m not in ("lp", "qpbo"):
            assert r["labelled"] == r["segments"]  # complete labellings
    # the exact MIP proves every scene and reaches the best score on each
    assert rows["mip"]["scenes_optimal"] == rows["mip"]["scenes_at_best"] == rows["mip"]["scenes"]
    assert rows["qpbo"]["scenes_at_best"] is None and rows["lp"]["scenes_optimal"] is None


def test_inference_speed_benchmark_refuses_bad_options(tmp_path):
    res = _speed_benchmark(tmp_path, "--methods", "mip,annealing")
    assert res.returncode == 2 and "annealing" in res.stderr
    res = _speed_benchmark(tmp_path, "--pairwise-scale", "-1")
    assert res.returncode == 2 and "--pairwise-scale" in res.stderr


def test_pystruct_comparison_exports_the_same_graphs(tmp_path, benchmark_module):
    import numpy as np

    from sklearn_scenecrf import make_scene_graphs

    bench = benchmark_module("pystruct_comparison")
    graphs = make_scene_graphs(n_scenes=3, random_state=0)
    names = sorted({str(c) for g in graphs for c in g.labels})
    bench._export(tmp_path / "g.npz", graphs[:2], graphs[2:], names)
    d = np.load(tmp_path / "g.npz")
    assert int(d["K"]) == len(names) and int(d["train_n"]) == 2 and int(d["test_n"]) == 1
    g = graphs[2]
    x, e, f, y = (d[f"test_{k}0"] for k in "xefy")
    # node and edge features with the constant both sides append, edges and labels as given
    np.testing.assert_array_equal(x, np.hstack([g.node_features, np.ones((g.n_nodes, 1))]))
    np.testing.assert_array_equal(e, g.edges)
    types = sorted(g.edge_features)
    np.testing.assert_array_equal(f[:, :-1], np.hstack([g.edge_features[t] for t in types]))
    assert np.all(f[:, -1] == 1)
    assert [names[k] for k in y] == [str(c) for c in g.labels]


def _pystruct_benchmark(cwd, *args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / "pystruct_comparison.py"),
                           *args], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _stand_in_pystruct(tmp_path, check=""):
    # pystruct builds only on Python 3.6: a stand-in "interpreter" checks what it is
    # handed (``check``: more asserts on ``cfg`` and the graphs ``d``) and answers as the
    # runner would, so the plumbing and the table are tested
    fake = tmp_path / "fake-python"
    fake.write_text(
        f"#!{sys.executable}\n"
        "import json, sys\n"
        "import numpy as np\n"
        "runner, npz, cfg = sys.argv[1:]\n"
        "assert 'OneSlackSSVM' in open(runner).read()\n"
        "cfg = json.loads(cfg)\n"
        "d = np.load(npz)\n"
        "assert cfg['inference'] == 'qpbo' and cfg['time_limit'] is None\n"
        "assert cfg['max_iter'] is None and cfg['inference_cache'] is None\n"
        + check +
        "print(json.dumps({'fit_seconds': 100.0, 'iterations': 7, 'converged': True,"
        " 'oracle_ms': 7.5, 'train_micro': 50.0, 'test_micro': 40.0}))\n")
    fake.chmod(0o755)
    return fake


def test_pystruct_comparison_converts_C_and_tol(benchmark_module):
    import numpy as np
    import pytest

    bench = benchmark_module("pystruct_comparison")
    # the frozen graphs: 30 training scenes of 47.9 segments on average
    C, tol = bench.pystruct_to_ours(0.1, 0.01, 30, 47.9)
    assert C == pytest.approx(0.1 * 30 / 47.9) and round(C, 4) == 0.0626
    assert tol == pytest.approx(0.01 / 47.9) and f"{tol:.3g}" == "0.000209"
    assert bench.ours_to_pystruct(C, tol, 30, 47.9) == pytest.approx((0.1, 0.01))
    # the same problem: with N segments in every scene, pystruct's weights v = N w and
    # slack (mean wrong segments) N xi give N^2 times our objective (mean share wrong)
    rng = np.random.default_rng(0)
    n, N, C_p = 7, 12, 0.3
    C = bench.pystruct_to_ours(C_p, 0.0, n, N)[0]
    w, xi = rng.normal(size=5), 0.25
    ours = 0.5 * w @ w + C * xi
    theirs = 0.5 * (N * w) @ (N * w) + C_p * n * (N * xi)
    assert theirs == pytest.approx(N ** 2 * ours)


def test_pystruct_comparison_runs_with_a_stand_in_interpreter(tmp_path, benchmark_module):
    # C and tol given in pystruct's units by default (0.1, 0.01): ours gets C n / N, tol / N
    fake = _stand_in_pystruct(
        tmp_path, "assert int(d['train_n']) == 30\n"
                  "assert (cfg['C'], cfg['tol']) == (0.1, 0.01)\n")
    res = _pystruct_benchmark(tmp_path, "--synthetic", "--pystruct-python", str(fake),
                              "--json", "cmp.json")
    assert res.returncode == 0, res.stderr
    (row,) = json.loads((tmp_path / "cmp.json").read_text())["rows"]
    assert row["split"] == "synthetic" and row["pystruct"]["qpbo"]["fit_seconds"] == 100.0
    assert (row["pystruct_C"], row["pystruct_tol"]) == (0.1, 0.01)
    bench = benchmark_module("pystruct_comparison")
    from sklearn_scenecrf import make_scene_graphs

    N = sum(g.n_nodes for g in make_scene_graphs(n_scenes=40, random_state=0)[:30]) / 30
    assert (row["C"], row["tol"]) == bench.pystruct_to_ours(0.1, 0.01, 30, N)
    ours = row["ours"]["defaults"]  # the package's own learner settings
    assert 0 < ours["fit_seconds"] and ours["iterations"] >= 1
    assert "duality_gap" in ours
    assert ours["train_micro"] > 90  # the synthetic graphs are learnable
    svc = row["linearsvc"]
    assert 0 < svc["fit_seconds"] and len(svc["fit_seconds_each"]) == 3
    assert f"{100.0 / ours['fit_seconds']:.2f}" in res.stdout
    # every learner's time as a multiple of LinearSVC's in the same run
    assert f"| {100.0 / svc['fit_seconds']:.1f} |" in res.stdout
    assert "reference figures" not in res.stdout


@pytest.mark.slow
def test_pystruct_comparison_on_benchmark_graphs(tmp_path):
    # a small file in the frozen benchmark's format (constants last, integer classes)
    import numpy as np

    from sklearn_scenecrf import make_scene_graphs
    from sklearn_scenecrf.crf._potentials import _edge_block

    graphs = make_scene_graphs(n_scenes=8, random_state=1)
    names = sorted({str(c) for g in graphs for c in g.labels})
    out = {"n": 8, "train_idx": np.arange(2, 8), "test_idx": np.arange(2)}
    for k, g in enumerate(graphs):
        out[f"nf_{k}"] = np.hstack([g.node_features, np.ones((g.n_nodes, 1))])
        out[f"e_{k}"] = g.edges
        out[f"ef_{k}"] = _edge_block(g, sorted(g.edge_features))
        out[f"y_{k}"] = np.array([names.index(str(c)) for c in g.labels])
    np.savez(tmp_path / "bench.npz", **out)
    # pystruct is handed the file's own features, the constants included, and its split
    fake = _stand_in_pystruct(
        tmp_path, "assert int(d['train_n']) == 6 and int(d['test_n']) == 2\n"
                  f"ref = np.load({str(tmp_path / 'bench.npz')!r})\n"
                  "assert np.array_equal(d['train_x0'], ref['nf_2'])\n"
                  "assert np.array_equal(d['train_f0'], ref['ef_2'])\n"
                  "assert np.array_equal(d['test_y1'], ref['y_1'])\n"
                  "assert abs(cfg['C'] - 0.02 * 47.5 / 6) < 1e-12\n")
    N = float(np.mean([g.n_nodes for g in graphs[2:]]))
    C = 0.02 * 47.5 / N  # our C, so that pystruct's is 0.02 * 47.5 / 6
    res = _pystruct_benchmark(tmp_path, "--bench", "bench.npz", "--pystruct-python", str(fake),
                              "--C", repr(C), "--json", "cmp.json")
    assert res.returncode == 0, res.stderr
    (row,) = json.loads((tmp_path / "cmp.json").read_text())["rows"]
    assert row["split"] == "bench" and row["C"] == C
    assert row["ours"]["defaults"]["iterations"] >= 1
    # without pystruct: our side, LinearSVC and pystruct's reference figures
    res = _pystruct_benchmark(tmp_path, "--bench", "bench.npz")
    assert res.returncode == 0, res.stderr
    assert "LinearSVC(C=0.1, dual=True)" in res.stdout and "pystruct, qpbo" in res.stdout
    assert "reference figures" in res.stdout and "11.6" in res.stdout
    res = _pystruct_benchmark(tmp_path, "--bench", "bench.npz", "--C", "1", "--pystruct-C", "1")
    assert res.returncode == 2 and "--pystruct-C" in res.stderr


def test_pystruct_comparison_reports_a_failed_pystruct_run(tmp_path):
    fake = tmp_path / "fake-python"
    fake.write_text(f"#!{sys.executable}\nimport sys\n"
                    "sys.exit(\"ModuleNotFoundError: No module named 'pystruct'\")\n")
    fake.chmod(0o755)
    res = _pystruct_benchmark(tmp_path, "--synthetic", "--pystruct-python", str(fake),
                              timeout=120)
    assert res.returncode == 1
    assert "the pystruct run failed" in res.stderr and "No module named 'pystruct'" in res.stderr


def _table1_benchmark(data, *extra):
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / "cornell_table1.py"),
                           "--data", str(data), "--rows", "chance", *extra],
                          capture_output=True, text=True, cwd=data, timeout=120,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.mark.slow
def test_table1_benchmark_reports_bad_data_in_one_line(tmp_path):
    missing = f"error: {tmp_path} holds neither home/datas_*.txt nor home_data_nodefeats.txt"
    for extra, code in [([], 1), (["--outer-shuffle", "3"], 1), (["--outer-shuffle", "-2"], 2)]:
        res = _table1_benchmark(tmp_path, *extra)
        assert res.returncode == code
        if code == 1:
            assert res.stderr.strip().splitlines() == [missing]
        else:  # argparse refuses the seed
            assert "--outer-shuffle" in res.stderr


def test_table1_benchmark_needs_labels_for_raw_features_alone(tmp_path):
    # raw node features without the label map: a one-line error, not a traceback
    head = "#scene\n#segment\n#label\n#f1\n@DATA\n"
    (tmp_path / "home_data_nodefeats.txt").write_text(head + "1 1 3 0.5\n1 2 4 0.7\n")
    res = _table1_benchmark(tmp_path)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == [
        f"error: {tmp_path}: home_data_nodefeats.txt has no class labels without svm_struct "
        "scenes; it needs meta/home_labelmap.txt and meta/labels.txt"]
