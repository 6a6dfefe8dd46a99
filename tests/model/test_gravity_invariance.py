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


def test_a_rotated_scan_gets_the_same_segments_and_features_with_up_auto():
    # segments: the original's nearly pure in the copy's and the other way round;
    # node features of the segments that match one to one (IoU >= 0.9, most points):
    # heights within 1 cm, normals' z within 0.02, extents within the link radius
    from sklearn_scenecrf.pointcloud import segment_purity

    (scene,) = make_indoor_scenes(1, n_views=4, image_size=(120, 90), random_state=5)
    pipe = make_scene_pipeline(segment__up="auto")
    names = list(pipe.named_steps["nodes"].get_feature_names_out())
    rng = np.random.default_rng(7)
    for _ in range(2):
        R = Rotation.random(random_state=rng).as_matrix()
        (a,) = pipe[:1].transform([scene])
        (b,) = pipe[:1].transform([_rotated(scene, R)])
        # the same points in some segment (the recipe drops segments under 200 points)
        assert np.mean((a.segments >= 0) != (b.segments >= 0)) < 0.02
        assert segment_purity(a.replace(labels=b.segments.astype(str))) > 0.97
        assert segment_purity(b.replace(labels=a.segments.astype(str))) > 0.97
        # b = a @ M.T with M = Gb R Ga^T: both upright, M only turns about z
        M = b.metadata["gravity_rotation"] @ R @ a.metadata["gravity_rotation"].T
        np.testing.assert_allclose(b.points, a.points @ M.T, atol=1e-9)
        assert np.degrees(np.arccos(min(M[2, 2], 1.0))) < 0.05
        (ga,) = pipe[1:2].fit_transform([a])
        (gb,) = pipe[1:2].transform([b])
        matched = 0
        for i, sid in enumerate(ga.segment_ids):
            mine = a.segments == sid
            other = np.bincount(b.segments[mine & (b.segments >= 0)],
                                minlength=1).argmax()
            theirs = b.segments == other
            if np.sum(mine & theirs) < 0.9 * np.sum(mine | theirs):
                continue  # no one-to-one counterpart (merged, split or dropped)
            matched += mine.sum()
            j = list(gb.segment_ids).index(other)
            # extents hang on a segment's outermost points, which the two segmentations
            # may assign differently within one link radius of a boundary
            reach = pipe.named_steps["segment"].radius
            for name, tol in (("centroid_z", 0.01), ("normal_z", 0.02),
                              ("vertical_extent", reach), ("horizontal_extent", reach)):
                k = names.index(name)
                assert abs(ga.node_features[i, k] - gb.node_features[j, k]) < tol, (name, sid)
        assert matched >= 0.9 * np.sum(a.segments >= 0)  # most segments have one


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
