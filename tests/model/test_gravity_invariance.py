"""A rotated copy of a scan, with up="auto", is labelled as the original is (issue 34)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline, predict_points


def _rotated(scene, R):
    cams = scene.cameras.copy()
    cams[:, :3, :] = np.einsum("ij,vjk->vik", R, cams[:, :3, :])
    return scene.replace(points=scene.points @ R.T, cameras=cams)


def _agreement(pipe, scene, R):
    """Shares of the original's points, and of its segments (by majority), whose label
    the rotated copy keeps."""
    (base,) = predict_points(pipe, [scene])
    (turned,) = predict_points(pipe, [_rotated(scene, R)])
    segments = pipe[:1].transform([scene])[0].segments
    ids = np.unique(segments[segments >= 0])
    same = [np.mean(turned[segments == i] == base[segments == i][0]) > 0.5 for i in ids]
    return np.mean(base == turned), np.mean(same)


@pytest.mark.slow
def test_a_rotated_scan_gets_the_same_labels_with_up_auto():
    scenes = make_indoor_scenes(7, n_views=4, image_size=(120, 90), random_state=11)
    pipe = make_scene_pipeline().fit(scenes[:5])  # the MRF, trained upright with up="z"
    pipe.set_params(segment__up="auto")
    rng = np.random.default_rng(3)
    for scene in scenes[5:]:
        points, segments = _agreement(pipe, scene, Rotation.random(random_state=rng).as_matrix())
        assert points >= 0.95 and segments >= 0.95
    # the control: without the alignment a scan on its side is labelled differently
    # (the measurement can fail), and up="z" says it is probably tilted
    pipe.set_params(segment__up="z")
    side = Rotation.from_euler("xz", [90, 35], degrees=True).as_matrix()
    for scene in scenes[5:]:
        with pytest.warns(UserWarning, match="probably tilted"):
            _, segments = _agreement(pipe, scene, side)
        assert segments < 0.95
