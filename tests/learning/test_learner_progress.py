"""The learners' ``verbose``: a bar over the rounds with the gap, log lines, the same weights."""

import logging
import re

import numpy as np
import pytest

from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
from sklearn_scenecrf.learning import crammer_singer, one_slack_cutting_plane

pytestmark = pytest.mark.filterwarnings("ignore:the learner:UserWarning")


@pytest.fixture(scope="module")
def graphs():
    return make_scene_graphs(8, random_state=0)


#: learner -> (classifier parameters, the bar's description, the postfix names)
LEARNERS = {
    "multi_plane": ({}, "learning (multi-plane BCFW)", ("gap", "found", "target")),
    "one_slack": ({"learner": "one_slack", "tol": 0.01}, "learning (1-slack cutting plane)",
                  ("violation", "gap", "target")),
    "bcfw": ({"learner": "bcfw", "tol": 0.01}, "learning (BCFW)", ("gap", "target")),
    "crammer_singer": ({"potentials": "node_only"}, "learning (Crammer-Singer)",
                       ("gap", "target")),
}


@pytest.mark.parametrize("learner", LEARNERS)
def test_verbose_shows_the_rounds_and_changes_nothing(graphs, capfd, learner):
    params, desc, postfix = LEARNERS[learner]
    quiet = ParsimoniousMRFClassifier(C=1.0, max_iter=40, **params).fit(graphs)
    assert capfd.readouterr() == ("", "")
    loud = ParsimoniousMRFClassifier(C=1.0, max_iter=40, verbose=1, **params).fit(graphs)
    out, err = capfd.readouterr()
    assert out == ""
    assert np.array_equal(quiet.coef_, loud.coef_)  # exactly the same weights
    assert quiet.n_iter_ == loud.n_iter_ and quiet.duality_gap_ == loud.duality_gap_
    last = [line for line in re.split(r"[\r\n]", err) if line.startswith(desc + ":")][-1]
    names = re.findall(r"(\w+)=", last.partition("[")[2])
    assert tuple(names) == postfix, last
    target = float(re.search(r"target=([-+.e\d]+)", last).group(1))
    assert target == pytest.approx(loud.C * loud.tol, rel=1e-2)


def test_the_gap_shown_is_the_round_s(capfd):
    # the 1-slack function on its own: one bar state a round, with that round's numbers
    rng = np.random.default_rng(0)
    psi_true = rng.normal(size=(5, 4))

    def oracle(w):  # the truth and one rival labelling per sample
        rival = psi_true + 0.5
        return rival, np.full(5, 0.3)

    res = one_slack_cutting_plane(psi_true, oracle, 1.0, tol=1e-3, max_iter=8, verbose=1)
    err = capfd.readouterr().err
    states = [line for line in re.split(r"[\r\n]", err)
              if line.startswith("learning (1-slack cutting plane):")]
    last = states[-1]
    assert f"{res.n_iter} rounds" in last
    h = res.history[-1]
    assert f"violation={h['violation']:.3g}" in last and "target=0.001" in last


def test_round_log_lines_at_2_only(caplog):
    caplog.set_level(logging.INFO, logger="sklearn_scenecrf")
    rng = np.random.default_rng(1)
    X = rng.normal(size=(60, 3))
    y = rng.integers(0, 3, 60)
    for verbose, some in ((1, False), (2, True)):
        caplog.clear()
        res = crammer_singer(X, y, 1.0, 0.1, n_classes=3, tol=1e-6, verbose=verbose)
        lines = [r.getMessage() for r in caplog.records
                 if r.getMessage().startswith("Crammer-Singer epoch")]
        assert bool(lines) == some
        if some:  # one per evaluation after the start, the last with the result's gap
            assert len(lines) == len(res.history) - 1
            assert f"gap {res.gap:.3g}" in lines[-1]
