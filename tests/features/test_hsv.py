"""The numpy RGB->HSV of the node features against OpenCV's and known values."""

import numpy as np
import pytest

from sklearn_scenecrf.features._featurizers import _hsv, _rgb_to_hsv

# (r, g, b) -> (H in degrees, S, V), as cv2.cvtColor(float32, COLOR_RGB2HSV) gives them
KNOWN = [
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ((1.0, 1.0, 1.0), (0.0, 0.0, 1.0)),
    ((0.5, 0.5, 0.5), (0.0, 0.0, 0.5)),
    ((1.0, 0.0, 0.0), (0.0, 1.0, 1.0)),
    ((0.0, 1.0, 0.0), (120.0, 1.0, 1.0)),
    ((0.0, 0.0, 1.0), (240.0, 1.0, 1.0)),
    ((1.0, 1.0, 0.0), (60.0, 1.0, 1.0)),
    ((0.0, 1.0, 1.0), (180.0, 1.0, 1.0)),
    ((1.0, 0.0, 1.0), (300.0, 1.0, 1.0)),
    ((0.5, 0.25, 0.0), (30.0, 1.0, 0.5)),
]


def test_known_values():
    rgb = np.array([c for c, _ in KNOWN])
    expected = np.array([h for _, h in KNOWN])
    np.testing.assert_allclose(_rgb_to_hsv(rgb), expected, rtol=0, atol=1e-4)
    # the features' scaling: H / 360, everything in [0, 1]
    np.testing.assert_allclose(_hsv(rgb), expected / [360.0, 1.0, 1.0], rtol=0, atol=1e-6)


def _colours(rng, n):
    return np.concatenate([
        rng.random((n, 3)),  # continuous
        rng.integers(0, 256, (n, 3)) / 255.0,  # 8-bit: many ties between channels
        rng.integers(0, 3, (n, 3)) / 2.0,  # greys, primaries, exact ties
        rng.random((n, 3)) * 1e-6,  # near black: the epsilons matter
    ])


def test_matches_opencv():
    cv2 = pytest.importorskip("cv2")
    colours = _colours(np.random.default_rng(0), 25_000)
    ref = cv2.cvtColor(colours.astype(np.float32).reshape(-1, 1, 3), cv2.COLOR_RGB2HSV)
    ours = _rgb_to_hsv(colours)
    assert ours.dtype == np.float32
    diff = np.abs(ours - ref.reshape(-1, 3))
    # bit-identical where OpenCV fuses the hue's multiply-add (x86-64 AVX2 builds);
    # one float32 ulp at 360 degrees otherwise
    assert diff[:, 1:].max() == 0
    assert diff[:, 0].max() <= np.spacing(np.float32(360))


def test_the_compiled_conversion_is_the_numpy_one(monkeypatch):
    from sklearn_scenecrf.features import _featurizers

    if _featurizers._hsv_kernel() is None:
        pytest.skip("numba does not import: only the numpy conversion exists")
    colours = _colours(np.random.default_rng(1), 50_000).astype(np.float32)
    compiled = _rgb_to_hsv(colours)
    monkeypatch.setattr(_featurizers, "_hsv_kernel", lambda: None)
    reference = _rgb_to_hsv(colours)
    assert compiled.dtype == reference.dtype == np.float32
    np.testing.assert_array_equal(compiled.view(np.uint32), reference.view(np.uint32))
