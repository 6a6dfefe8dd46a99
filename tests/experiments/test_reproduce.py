"""The inner search of the Table 1 run (sklearn_scenecrf.reproduce), on synthetic scenes."""

import pytest

from sklearn_scenecrf import ParsimoniousMRFClassifier
from sklearn_scenecrf.experiments import choose_setting, run_row, setting_label
from sklearn_scenecrf.metrics import fold_average, labelling_scores


def _make(parts):
    return lambda s: ParsimoniousMRFClassifier(object_parts=parts, max_iter=200, tol=0.01,
                                               train_inference="qpbo", **s)


def test_the_inner_search_picks_the_setting_that_sees_context(context_graphs):
    graphs, parts = context_graphs
    grid = [{"C": 1.0, "potentials": "node_only"}, {"C": 1.0, "potentials": "parsimonious"}]
    best, scores = choose_setting(_make(parts), lambda s: graphs[:12], grid)
    assert best == grid[1]
    assert list(scores) == ["C=1, potentials=node_only", "C=1, potentials=parsimonious"]
    assert scores["C=1, potentials=parsimonious"] > scores["C=1, potentials=node_only"] + 0.1
    # the fits in parallel: the same scores
    again = choose_setting(_make(parts), lambda s: graphs[:12], grid, n_jobs=2)
    assert again == (best, scores)


def test_the_inner_search_gives_each_setting_its_own_scenes(context_graphs):
    # data(setting) may change the features (the edge-feature sets): without edges
    # the MRF is node-only, and the search must see that
    graphs, parts = context_graphs
    bare = [g.__class__(g.node_features, labels=g.labels, scene_id=g.scene_id)
            for g in graphs[:12]]
    grid = [{"C": 1.0, "edges": "none"}, {"C": 1.0, "edges": "all"}]
    make = lambda s: ParsimoniousMRFClassifier(  # noqa: E731
        C=s["C"], object_parts=parts, max_iter=200, tol=0.01,
        train_inference="qpbo")
    best, scores = choose_setting(make, lambda s: bare if s["edges"] == "none" else graphs[:12],
                                  grid)
    assert best == grid[1]
    assert scores["C=1, edges=all"] > scores["C=1, edges=none"]
    # one candidate: no search
    assert choose_setting(make, lambda s: graphs, grid[:1]) == (grid[0], {})


def test_repeated_inner_folds_partition_the_scenes_each_time():
    import numpy as np
    from sklearn.model_selection import GroupKFold

    from sklearn_scenecrf.experiments._table1 import _inner_splits

    one = _inner_splits(14, 3, 1, 0)
    first = list(GroupKFold(3).split(np.zeros(14), groups=np.arange(14)))
    assert [list(te) for _, te in one] == [list(te) for _, te in first]
    three = _inner_splits(14, 3, 3, 0)
    assert len(three) == 9
    assert [list(te) for _, te in three[:3]] == [list(te) for _, te in one]
    for r in range(3):  # every repeat: three folds that hold each scene once
        tests = np.concatenate([te for _, te in three[3 * r:3 * r + 3]])
        assert sorted(tests) == list(range(14))
        assert all(set(tr).isdisjoint(te) for tr, te in three[3 * r:3 * r + 3])
    # the repeats differ from the first folds and from each other, and are seeded
    folds = [{frozenset(te) for _, te in three[3 * r:3 * r + 3]} for r in range(3)]
    assert folds[0] != folds[1] != folds[2] != folds[0]
    assert [list(te) for _, te in _inner_splits(14, 3, 3, 0)] == [list(te) for _, te in three]
    other = _inner_splits(14, 3, 3, 5)
    assert [list(te) for _, te in other[3:]] != [list(te) for _, te in three[3:]]


def test_repeated_inner_search_scores_the_mean_over_every_split(context_graphs, monkeypatch):
    from sklearn_scenecrf.experiments import _table1 as reproduce

    graphs, parts = context_graphs
    grid = [{"C": 1.0, "potentials": "node_only"}, {"C": 1.0, "potentials": "parsimonious"}]
    seen = []
    real = reproduce._fit_score

    def spy(make, setting, train, test, one_job, prepare=None):
        score = real(make, setting, train, test, one_job, prepare)
        seen.append((setting_label(setting), len(test), score))
        return score

    monkeypatch.setattr(reproduce, "_fit_score", spy)
    best, scores = choose_setting(_make(parts), lambda s: graphs[:12], grid, n_repeats=2)
    assert best == grid[1]
    assert len(seen) == 2 * 6 and all(n == 4 for _, n, _ in seen)
    for name, mean in scores.items():
        got = [sc for lab, _, sc in seen if lab == name]
        assert len(got) == 6 and mean == pytest.approx(sum(got) / 6)


def test_run_row_reports_the_chosen_setting_per_fold(context_graphs):
    graphs, parts = context_graphs
    folds = [(list(range(12)), list(range(12, 18))), (list(range(6, 18)), list(range(6)))]
    grid = [{"C": 1.0, "potentials": "node_only"}, {"C": 1.0, "potentials": "parsimonious"}]
    lines = []
    [(inf, avg, sec, chosen, labels)] = run_row("row", _make(parts), lambda s: graphs, folds,
                                                grid, lines.append)
    assert chosen == [grid[1], grid[1]]
    assert avg["micro_recall"] > 0.9
    # the labels of every fold's test scenes, which the figures were computed from
    assert [len(t) for t, _ in labels] == [6, 6]
    assert [list(t[0]) for t, _ in labels] == [list(graphs[12].labels), list(graphs[0].labels)]
    again = fold_average([labelling_scores(t, p) for t, p in labels])
    assert again == avg
    assert len(lines) == 2 and all("potentials=parsimonious" in ln for ln in lines)
    assert setting_label({"C": 0.3, "loss": "macro"}) == "C=0.3, loss=macro"


def test_run_table1_checks_its_candidates(tmp_path):
    from sklearn_scenecrf.experiments import run_table1

    for kw, msg in [({"loss": ["micro", "hamming"]}, "loss must be one or more of micro, macro"),
                    ({"edge_features": "E1-E8"}, "edge_features must be one or more of"),
                    ({"loss": []}, "loss must be"),
                    ({"node_stacking": ["none", "svm"]}, "node_stacking must be one or more of"),
                    ({"tol": [0.005, 0.0]}, "tol must be one or more positive numbers"),
                    ({"tol": []}, "tol must be one or more positive numbers"),
                    ({"tol": float("nan")}, "tol must be one or more positive numbers"),
                    ({"bootstrap": -1}, "bootstrap must be an integer >= 0"),
                    ({"bootstrap": 2.5}, "bootstrap must be an integer >= 0"),
                    ({"inner_repeats": 0}, "inner_repeats must be an integer >= 1"),
                    ({"outer_shuffle": -1}, "outer_shuffle must be an integer >= 0"),
                    ({"outer_shuffle": [3, -1]}, "outer_shuffle must be an integer >= 0"),
                    ({"outer_shuffle": 2.5}, "outer_shuffle must be an integer >= 0 or a"),
                    ({"outer_shuffle": [3, 3]}, "one or more distinct seeds"),
                    ({"outer_shuffle": []}, "one or more distinct seeds"),
                    ({"outer_shuffle": [3, 4], "bootstrap": 10},
                     "bootstrap intervals are per outer split")]:
        with pytest.raises(ValueError, match=msg):
            run_table1(tmp_path, rows=["chance"], **kw)
    with pytest.raises(TypeError, match="tol must be a number or a sequence"):
        run_table1(tmp_path, rows=["chance"], tol=["loose"])


def test_tol_is_a_searchable_setting():
    import argparse

    from sklearn_scenecrf.experiments import add_arguments

    parser = add_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["--data", "d", "--tol", "0.005,0.02,0.005"])
    assert args.tol == [0.005, 0.02]  # duplicates dropped, order kept
    assert parser.parse_args(["--data", "d", "--tol", "0.01"]).tol == 0.01
    with pytest.raises(SystemExit):
        parser.parse_args(["--data", "d", "--tol", "0.01,-1"])
    assert parser.parse_args(["--data", "d"]).inner_repeats == 1
    assert parser.parse_args(["--data", "d", "--inner-repeats", "3"]).inner_repeats == 3
    with pytest.raises(SystemExit):
        parser.parse_args(["--data", "d", "--inner-repeats", "0"])
    assert parser.parse_args(["--data", "d"]).outer_shuffle is None
    assert parser.parse_args(["--data", "d", "--outer-shuffle", "1001"]).outer_shuffle == 1001
    with pytest.raises(SystemExit):
        parser.parse_args(["--data", "d", "--outer-shuffle", "-1"])
    args = parser.parse_args(["--data", "d", "--outer-shuffle", "1001,1002"])
    assert args.outer_shuffle == [1001, 1002]
    for bad in ["3,3", "3,-1", "3,x", ","]:
        with pytest.raises(SystemExit):
            parser.parse_args(["--data", "d", "--outer-shuffle", bad])


def test_the_table_header_names_the_candidates():
    from sklearn_scenecrf.experiments import format_table

    head = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [],
                         "edge_features": ["paper", "paper+occupancy"], "loss": "micro",
                         "node_stacking": ["none", "forest"], "tol": [0.005, 0.02]})
    assert ("edge features: paper or paper+occupancy, loss: micro, "
            "node stacking: none or forest, tol: 0.005 or 0.02):") in head
    head = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [],
                         "inner_repeats": 3})
    assert "tol: 0.005, inner CV repeated 3 times):" in head
    head = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [],
                         "outer_shuffle": 1001})
    assert "tol: 0.005, shuffled outer folds (seed 1001)):" in head
    head = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [],
                         "outer_shuffle": [1001, 1002]})
    assert "tol: 0.005, mean over 2 shuffled outer splits (seeds 1001, 1002)):" in head
    head = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [],
                         "pairwise_scale": 1.5})
    assert "tol: 0.005, pairwise scale 1.5):" in head
    head = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [],
                         "pairwise_scale": 1.0})
    assert "pairwise scale" not in head


def test_pairwise_scale_reaches_the_mrf_rows_models(cornell_dir, monkeypatch):
    import argparse

    from sklearn_scenecrf.experiments import _table1 as reproduce

    parser = reproduce.add_arguments(argparse.ArgumentParser())
    assert parser.parse_args(["--data", "d"]).pairwise_scale == 1.0
    assert parser.parse_args(["--data", "d", "--pairwise-scale", "1.5"]).pairwise_scale == 1.5
    made = []

    class Stop(Exception):
        pass

    def record(name, make, *a, **kw):
        made.append(make({"C": 1.0, "loss": "micro", "tol": 0.005}))
        raise Stop

    monkeypatch.setattr(reproduce, "run_row", record)
    for scale in (1.0, 1.5):
        with pytest.raises(Stop):
            reproduce.run_table1(cornell_dir, rows=["svm_mrf_parsimon"], C=1,
                                 pairwise_scale=scale)
    assert [m.pairwise_scale for m in made] == [1.0, 1.5]


def _row(algorithm, micro, macro_p, macro_r, settings):
    return {"features": "image+shape & context", "algorithm": algorithm, "inference": "mip",
            "micro_precision": micro, "micro_recall": micro, "macro_precision": macro_p,
            "macro_recall": macro_r, "seconds_per_scene": 0.01, "settings": settings}


def test_mean_table_averages_the_splits_row_by_row():
    import numpy as np

    from sklearn_scenecrf.experiments import format_table, mean_table

    one = {"kind": "home", "n_folds": 4, "C_grid": [1.0], "outer_shuffle": 5,
           "rows": [_row("svm_mrf_assoc", 64.0, 40.0, 41.0, [{"C": 1}]),
                    _row("svm_mrf_parsimon", 74.0, 58.0, 57.0, [{"C": 1}])]}
    two = {**one, "outer_shuffle": 6,
           "rows": [_row("svm_mrf_assoc", 66.0, 44.0, 42.0, [{"C": 3}]),
                    _row("svm_mrf_parsimon", 72.0, 56.0, 59.0, [{"C": 3}])]}
    mean = mean_table([one, two])
    assert mean["outer_shuffle"] == [5, 6]
    par = mean["rows"][1]
    assert (par["algorithm"], par["micro_precision"], par["macro_precision"],
            par["macro_recall"]) == ("svm_mrf_parsimon", 73.0, 57.0, 58.0)
    assert par["per_split"]["micro_precision"] == [74.0, 72.0]
    assert par["settings"] == [{"C": 1}, {"C": 3}]
    text = format_table(mean)
    sd = np.std([74.0, 72.0], ddof=1)
    assert (f"sd over 2 splits: micro P {sd:.2f}, micro R {sd:.2f}, macro P {sd:.2f}, "
            f"macro R {sd:.2f}; micro P per split: 74.00, 72.00") in text
    two["rows"] = two["rows"][:1]
    with pytest.raises(ValueError, match="different rows"):
        mean_table([one, two])


@pytest.mark.slow
def test_several_outer_seeds_give_the_mean_of_their_tables(cornell_dir):
    import numpy as np

    from sklearn_scenecrf.experiments._table1 import FIGURES, run_table1

    single = [run_table1(cornell_dir, rows=["chance"], outer_shuffle=s) for s in (3, 4)]
    both = run_table1(cornell_dir, rows=["chance"], outer_shuffle=[3, 4])
    assert both["outer_shuffle"] == [3, 4]
    row = both["rows"][0]
    for k in FIGURES:
        vals = [t["rows"][0][k] for t in single]
        assert row["per_split"][k] == vals
        assert row[k] == pytest.approx(np.mean(vals))
    assert single[0]["rows"][0]["micro_precision"] != single[1]["rows"][0]["micro_precision"]


def test_the_table_prints_the_intervals_it_has():
    from sklearn_scenecrf.experiments import format_table

    row = {"features": "none", "algorithm": "chance", "inference": None,
           "micro_precision": 29.4, "micro_recall": 29.4, "macro_precision": 1.8,
           "macro_recall": 6.2, "seconds_per_scene": 0.0}
    text = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [row]})
    assert "interval" not in text
    row["intervals"] = {"micro_precision": [25.0, 33.5], "micro_recall": [25.0, 33.5],
                        "macro_precision": [1.5, 2.1], "macro_recall": [5.9, 6.6]}
    text = format_table({"kind": "home", "n_folds": 4, "C_grid": [1.0], "rows": [row],
                         "bootstrap": 500})
    assert ("95 % interval, 500 scene resamples: micro P 25.00-33.50, micro R 25.00-33.50, "
            "macro P 1.50-2.10, macro R 5.90-6.60") in text


@pytest.mark.slow
def test_outer_shuffle_replaces_the_authors_split(cornell_dir, monkeypatch):
    import numpy as np

    from sklearn_scenecrf.datasets import load_cornell
    from sklearn_scenecrf.experiments import _table1 as reproduce

    seen = []

    class Stop(Exception):
        pass

    def record(name, make, data, folds, *a, **kw):
        seen.append([(np.asarray(tr), np.asarray(te)) for tr, te in folds])
        raise Stop

    monkeypatch.setattr(reproduce, "run_row", record)
    for shuffle in [None, 5, 5, 6]:
        with pytest.raises(Stop):
            reproduce.run_table1(cornell_dir, rows=["svm_mrf_parsimon"], C=1,
                                 outer_shuffle=shuffle)
    bunch = load_cornell(cornell_dir)
    n = len(bunch.graphs)
    assert all(np.array_equal(a[1], np.asarray(b[1])) for a, b in zip(seen[0], bunch.folds))
    for folds in seen[1:]:  # a partition of the scenes into 4 test folds, train the rest
        tests = np.concatenate([te for _, te in folds])
        assert sorted(tests) == list(range(n))
        assert all(sorted(np.concatenate([tr, te])) == list(range(n)) for tr, te in folds)
        assert {len(te) for _, te in folds} <= {n // 4, n // 4 + 1}
    as_sets = [[frozenset(te.tolist()) for _, te in f] for f in seen]
    assert as_sets[1] == as_sets[2]  # seeded
    assert as_sets[1] != as_sets[3] and set(as_sets[1]) != set(as_sets[0])
