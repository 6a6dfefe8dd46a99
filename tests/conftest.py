from pathlib import Path

import numpy as np
import pytest
from sklearn.utils.estimator_checks import (
    check_get_params_invariance,
    check_no_attributes_set_in_init,
    check_parameters_default_constructible,
    check_set_params,
)

from sklearn_scenecrf import make_scene_graphs
from sklearn_scenecrf.datasets import default_data_dir


@pytest.fixture(scope="session")
def context_graphs():
    """Synthetic scenes whose top parts can only be labelled with context."""
    return make_scene_graphs(n_scenes=24, random_state=0, return_object_parts=True)


@pytest.fixture(scope="session")
def cornell_dir():
    """The real Cornell features, or skip (they are not shipped with the package)."""
    d = default_data_dir()
    if d is None or not (Path(d) / "home").is_dir():
        pytest.skip("Cornell data not found: set SCENECRF_CORNELL_DIR or put it in "
                    "../shared/data/cornell")
    return Path(d)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def sklearn_api_checks():
    """scikit-learn's data-free API checks, for estimators whose X is not a 2-D array."""
    def run(est):
        name = type(est).__name__
        check_no_attributes_set_in_init(name, est)
        check_get_params_invariance(name, est)
        check_set_params(name, est)
        check_parameters_default_constructible(name, est)
    return run
