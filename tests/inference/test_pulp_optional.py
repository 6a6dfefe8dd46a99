"""PuLP is an optional extra: without it the "pulp" backends say how to install it."""

import sys

import pytest

from sklearn_scenecrf import Energy, ParsimoniousMRFClassifier, get_inference
from sklearn_scenecrf.datasets import make_scene_graphs
from sklearn_scenecrf.inference import solve_pulp

INSTALL = 'pip install "sklearn-scenecrf[pulp]"'


@pytest.fixture
def no_pulp(monkeypatch):
    monkeypatch.setitem(sys.modules, "pulp", None)  # ``import pulp`` raises ImportError


def small_energy():
    return Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]], [[[0.0, 2.0], [0.0, 0.0]]])


@pytest.mark.parametrize("method", ["pulp", "pulp:GUROBI_CMD", "pulp:NOSUCH"])
def test_get_inference_without_pulp_names_the_extra(no_pulp, method):
    with pytest.raises(ImportError, match="optional dependency") as info:
        get_inference(method)
    assert INSTALL in str(info.value) and info.value.name == "pulp"
    assert isinstance(info.value, ValueError)  # the caller's error: no fallback hides it


def test_solve_pulp_without_pulp_names_the_extra(no_pulp):
    with pytest.raises(ImportError, match=r"sklearn-scenecrf\[pulp\]"):
        solve_pulp(small_energy())


def test_fit_without_pulp_fails_early_naming_the_extra(no_pulp):
    graphs = make_scene_graphs(n_scenes=2, random_state=0)
    clf = ParsimoniousMRFClassifier(inference="pulp")
    with pytest.raises(ImportError, match=r"^inference: .*sklearn-scenecrf\[pulp\]"):
        clf.fit(graphs)


def test_other_backends_need_no_pulp(no_pulp):
    assert get_inference("mip")(small_energy()).labels.tolist() == [0, 1]
