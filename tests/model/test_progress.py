"""``verbose``: progress bars on stderr and log lines, nothing at 0, the same model either way."""

import logging
import re

import numpy as np
import pytest

from sklearn_scenecrf import (
    ParsimoniousMRFClassifier,
    make_indoor_scenes,
    make_scene_graphs,
    make_scene_pipeline,
)


@pytest.fixture(scope="module")
def scenes():
    return make_indoor_scenes(20, kind="office", image_size=(48, 36), n_views=2,
                              random_state=0)


def _pipeline(verbose):
    return make_scene_pipeline(verbose=verbose, segment__min_size=20,
                               edges__context_range=0.3, bins__n_bins=3, mrf__tol=0.05)


def test_the_pipeline_shows_progress_at_1_and_nothing_at_0(scenes, capfd):
    quiet = _pipeline(0).fit(scenes)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    loud = _pipeline(1).fit(scenes)
    out, err = capfd.readouterr()
    for desc in ("segmenting scenes", "featurising scenes", "building context edges"):
        assert re.search(f"{desc}: 100%.*20/20", err), desc  # every scene counted
    # the bar's states, redrawn after carriage returns; the last is the closed bar
    rounds = [m.groups() for line in re.split(r"[\r\n]", err) if (m := re.search(
        r"learning \(multi-plane BCFW\): (\d+) rounds.*gap=([-+.e\d]+).*target=0\.05", line))]
    assert rounds, err[-2000:]
    mrf = loud.named_steps["mrf"]
    n_iter, gap = rounds[-1]  # the last round's certified gap
    assert int(n_iter) == mrf.n_iter_
    assert float(gap) == pytest.approx(mrf.training_history_[-1]["certified_gap"], rel=1e-2)
    assert "[Pipeline]" in out  # the pipeline's own step times, as verbose=True gave
    # the same model either way
    assert np.array_equal(quiet.named_steps["mrf"].coef_, mrf.coef_)
    # predicting shows the front end and inference, and predicts the same
    pred = loud.predict(scenes[:3])
    _, err = capfd.readouterr()
    assert re.search(r"inference on scenes: 100%.*3/3", err)
    assert all(np.array_equal(a, b) for a, b in zip(pred, quiet.predict(scenes[:3])))
    assert capfd.readouterr() == ("", "")


def test_verbose_reaches_the_recipe_steps_only():
    pipe = make_scene_pipeline(verbose=2, mrf=ParsimoniousMRFClassifier(verbose=0),
                               nodes__verbose=0)
    steps = pipe.named_steps
    assert steps["segment"].verbose == steps["edges"].verbose == 2
    assert steps["nodes"].verbose == 0  # set by step__verbose
    assert steps["mrf"].verbose == 0  # a given estimator is used as it is
    assert pipe.verbose is True
    assert make_scene_pipeline(verbose=True).named_steps["mrf"].verbose == 1
    with pytest.raises(ValueError, match="verbose must be an integer >= 0"):
        make_scene_pipeline(verbose=-1)
    with pytest.raises(ValueError, match="verbose must be an integer >= 0"):
        make_scene_pipeline(verbose="high")


@pytest.fixture(scope="module")
def graphs():
    return make_scene_graphs(8, random_state=0)


def _records(caplog):
    return [r for r in caplog.records if r.name.startswith("sklearn_scenecrf")]


def test_log_lines_per_level(graphs, caplog, capfd):
    caplog.set_level(logging.DEBUG, logger="sklearn_scenecrf")
    ParsimoniousMRFClassifier(C=1.0, verbose=0).fit(graphs)
    assert _records(caplog) == [] and capfd.readouterr() == ("", "")
    clf = ParsimoniousMRFClassifier(C=1.0, verbose=1).fit(graphs)
    [end] = _records(caplog)
    assert end.name == "sklearn_scenecrf.model._classifier" and end.levelno == logging.INFO
    msg = end.getMessage()
    assert f"{clf.n_iter_} rounds" in msg and "converged=True" in msg and "duality gap" in msg
    caplog.clear()
    ParsimoniousMRFClassifier(C=1.0, verbose=2).fit(graphs)
    rounds = [r for r in _records(caplog) if re.match(r"multi-plane round \d+: oracle",
                                                      r.getMessage())]
    assert len(rounds) == clf.n_iter_  # one line a round
    assert [int(r.getMessage().split()[2].rstrip(":")) for r in rounds] == \
        list(range(1, clf.n_iter_ + 1))


def test_the_log_lines_follow_the_logging_configuration(graphs, capfd):
    # nothing configured: INFO lines are dropped (only warnings reach stderr unasked)
    ParsimoniousMRFClassifier(C=1.0, verbose=1).fit(graphs)
    assert "ParsimoniousMRFClassifier:" not in capfd.readouterr().err
    logger = logging.getLogger("sklearn_scenecrf")
    handler = logging.StreamHandler()  # the current sys.stderr: captured
    logger.addHandler(handler)
    level = logger.level
    logger.setLevel(logging.INFO)
    try:
        ParsimoniousMRFClassifier(C=1.0, verbose=1).fit(graphs)
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    assert "ParsimoniousMRFClassifier: 8 scenes" in capfd.readouterr().err
