import json
import os
import subprocess
import sys
from pathlib import Path

from sklearn_scenecrf.reproduce import COMPARED_INFERENCE

ROOT = Path(__file__).resolve().parents[1]


def test_inference_speed_benchmark_on_synthetic_graphs(tmp_path):
    # no data directory: the synthetic scene graphs, every backend on the same energies
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "inference_speed.py"),
                          "--repeat", "1", "--n-jobs", "1", "--json", "speed.json"],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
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


def test_inference_speed_benchmark_refuses_unknown_methods(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "inference_speed.py"),
                          "--methods", "mip,annealing"], capture_output=True, text=True,
                         cwd=tmp_path, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert res.returncode == 2 and "annealing" in res.stderr
