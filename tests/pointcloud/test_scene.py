"""Scene: Open3D with labels, pandas tables, the multi-label ``attributes`` field."""

import dataclasses
import sys

import numpy as np
import pytest

from sklearn_scenecrf.pointcloud import (
    UNLABELLED_COLOR,
    Scene,
    class_colors,
    read_scene,
    segment_labels,
    write_labelled_scene,
)

o3d = pytest.importorskip("open3d")


def _scene(rng, n=60, labels=("wall", "floor", "", "table top")):
    return Scene(rng.normal(size=(n, 3)), colors=rng.random((n, 3)),
                 normals=rng.normal(size=(n, 3)), camera_index=rng.integers(-1, 3, n),
                 segments=rng.integers(-1, 7, n), labels=rng.choice(labels, n))


# -- Open3D -------------------------------------------------------------------------
def test_tensor_cloud_round_trip_keeps_labels_and_segments(rng):
    s = _scene(rng)
    cloud = s.to_open3d(tensor=True)
    assert isinstance(cloud, o3d.t.geometry.PointCloud)
    for key in ("labels", "segments", "camera_index"):
        v = cloud.point[key]
        assert v.dtype == o3d.core.int32 and tuple(v.shape) == (s.n_points, 1), key
    codes = cloud.point["labels"].numpy().ravel()
    assert [s.classes[c] if c >= 0 else "" for c in codes] == s.labels.tolist()
    t = Scene.from_open3d(cloud, classes=s.classes)
    for key in ("points", "colors", "normals", "camera_index", "segments", "labels"):
        assert np.array_equal(getattr(t, key), getattr(s, key)), key  # exact: float64
    # without the class names the codes come back as int labels
    u = Scene.from_open3d(cloud)
    np.testing.assert_array_equal(u.labels, codes)


def test_tensor_cloud_round_trip_of_int_labels(rng):
    s = Scene(rng.random((8, 3)), labels=[-1, 0, 3, 3, 7, -1, 0, 1])
    cloud = s.to_open3d(tensor=True)
    assert "segments" not in cloud.point and "colors" not in cloud.point
    t = Scene.from_open3d(cloud)
    np.testing.assert_array_equal(t.labels, s.labels)
    np.testing.assert_array_equal(t.points, s.points)
    assert s.classes == [0, 1, 3, 7]


def test_legacy_cloud_is_unchanged_by_default(rng):
    s = _scene(rng)
    cloud = s.to_open3d()
    assert isinstance(cloud, o3d.geometry.PointCloud)
    np.testing.assert_array_equal(np.asarray(cloud.colors), s.colors)
    np.testing.assert_array_equal(np.asarray(cloud.normals), s.normals)


@pytest.mark.parametrize("tensor", [False, True])
def test_label_colors_match_write_labelled_scene(tmp_path, rng, tensor):
    s = _scene(rng).replace(metadata={"classes": ["table top", "wall", "floor"]})
    cloud = s.to_open3d(tensor=tensor, label_colors=True)
    got = cloud.point.colors.numpy() if tensor else np.asarray(cloud.colors)
    palette = class_colors(s.classes)
    want = np.array([palette[s.classes.index(lab)] if lab else UNLABELLED_COLOR
                     for lab in s.labels])
    np.testing.assert_array_equal(got, want)
    assert s.classes == ["table top", "wall", "floor"]  # metadata order kept
    # the same colours as the labelled file written for viewers
    written = read_scene(write_labelled_scene(s, tmp_path / "p.ply"))
    np.testing.assert_allclose(got, written.colors)


def test_to_open3d_errors(rng):
    s = _scene(rng)
    with pytest.raises(ValueError, match="pass colors or label_colors=True, not both"):
        s.to_open3d(colors=s.colors, label_colors=True)
    with pytest.raises(ValueError, match="label_colors=True needs a scene with labels"):
        Scene(np.zeros((2, 3))).to_open3d(label_colors=True)
    with pytest.raises(TypeError, match="tensor must be True or False"):
        s.to_open3d(tensor="yes")
    with pytest.raises(ValueError, match="segments do not fit the int32"):
        Scene(np.zeros((2, 3)), segments=[0, 2**40]).to_open3d(tensor=True)


def test_from_open3d_checks_codes_and_shapes(rng):
    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(rng.random((3, 3))))
    cloud.point["labels"] = o3d.core.Tensor(np.array([[0], [1], [5]], np.int32))
    with pytest.raises(ValueError, match=r"label codes must lie in -1\.\.1 for the 2 classes"):
        Scene.from_open3d(cloud, classes=["a", "b"])
    assert Scene.from_open3d(cloud).labels.tolist() == [0, 1, 5]
    cloud.point["segments"] = o3d.core.Tensor(np.zeros((3, 2), np.int32))
    with pytest.raises(ValueError, match=r"'segments' has shape \(3, 2\)"):
        Scene.from_open3d(cloud)


# -- pandas -------------------------------------------------------------------------
def test_to_frame_holds_every_field(rng):
    pd = pytest.importorskip("pandas")
    s = _scene(rng).replace(attributes=rng.integers(0, 2, (60, 2)),
                            attribute_names=["heavy", "soft"])
    f = s.to_frame()
    assert isinstance(f, pd.DataFrame) and len(f) == s.n_points
    assert f.columns.tolist() == ["x", "y", "z", "r", "g", "b", "nx", "ny", "nz",
                                  "camera_index", "segment", "label", "attr_heavy", "attr_soft"]
    np.testing.assert_array_equal(f[["x", "y", "z"]].to_numpy(), s.points)
    np.testing.assert_array_equal(f[["r", "g", "b"]].to_numpy(), s.colors)
    np.testing.assert_array_equal(f[["nx", "ny", "nz"]].to_numpy(), s.normals)
    np.testing.assert_array_equal(f["segment"].to_numpy(), s.segments)
    assert f["label"].tolist() == s.labels.tolist()
    np.testing.assert_array_equal(f[["attr_heavy", "attr_soft"]].to_numpy(), s.attributes)
    assert Scene(np.zeros((1, 3))).to_frame().columns.tolist() == ["x", "y", "z"]


@pytest.mark.parametrize("labels", [("wall", "floor", "", "table top"), (-1, 0, 1, 2, 5)])
def test_segments_frame_against_numpy(rng, labels):
    pytest.importorskip("pandas")
    s = _scene(rng, n=300, labels=labels)
    s = s.replace(segments=np.where(s.segments == 3, 9, s.segments))  # ids need not be dense
    f = s.segments_frame()
    ids = sorted(set(s.segments.tolist()) - {-1})
    assert f["segment"].tolist() == ids
    lab, pur = segment_labels(s, return_purity=True)  # indexed 0..max id
    for row in f.itertuples():
        m = s.segments == row.segment
        assert row.n_points == m.sum()
        np.testing.assert_allclose([row.cx, row.cy, row.cz], s.points[m].mean(axis=0))
        np.testing.assert_allclose([row.dx, row.dy, row.dz],
                                   np.ptp(s.points[m], axis=0))
        np.testing.assert_allclose([row.r, row.g, row.b], s.colors[m].mean(axis=0))
        assert row.label == lab[row.segment]
        assert row.n_labelled == s.labelled[m].sum()
        if np.isnan(pur[row.segment]):
            assert np.isnan(row.purity)
        else:
            assert row.purity == pytest.approx(pur[row.segment])


def test_segments_frame_ties_and_unlabelled_segments():
    pytest.importorskip("pandas")
    s = Scene(np.arange(18.0).reshape(6, 3), segments=[0, 0, 1, 1, 2, -1],
              labels=["wall", "floor", "", "", "sofa", "wall"])
    f = s.segments_frame()
    assert f["label"].tolist() == ["floor", "", "sofa"]  # a tie goes to the first sorted
    assert f["purity"].tolist()[0] == 0.5 and np.isnan(f["purity"][1])
    assert f["n_points"].tolist() == [2, 2, 1]
    assert "r" not in f.columns  # no colours, no mean colour
    with pytest.raises(ValueError, match="the scene has no segments"):
        Scene(np.zeros((2, 3))).segments_frame()
    with pytest.raises(ValueError, match="no point is in a segment"):
        Scene(np.zeros((2, 3)), segments=[-1, -1]).segments_frame()


def test_frames_without_pandas_say_so(rng, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    s = _scene(rng)
    with pytest.raises(ImportError, match="Scene.to_frame needs pandas.*pip install pandas"):
        s.to_frame()
    with pytest.raises(ImportError, match="Scene.segments_frame needs pandas"):
        s.segments_frame()


# -- attributes ---------------------------------------------------------------------
def test_attributes_are_validated_and_stored_as_int8(rng):
    s = Scene(np.zeros((3, 3)), attributes=[[True, False], [False, False], [True, True]],
              attribute_names=["heavy", "soft"])
    assert s.attributes.dtype == np.int8 and s.attribute_names == ("heavy", "soft")
    assert Scene(np.zeros((1, 3)), attributes=[[1.0, 0.0]],
                 attribute_names=("a", "b")).attributes.tolist() == [[1, 0]]


@pytest.mark.parametrize("kwargs, error, message", [
    ({"attributes": [[0, 2]] * 3, "attribute_names": ["a", "b"]}, ValueError,
     "0/1 indicator matrix: row 0, column 1 holds 2"),
    ({"attributes": [[0, np.nan]] * 3, "attribute_names": ["a", "b"]}, ValueError,
     "0/1 indicator matrix"),
    ({"attributes": [[0, 1]] * 2, "attribute_names": ["a", "b"]}, ValueError,
     r"attributes must have shape \(3, n_attributes\), got \(2, 2\)"),
    ({"attributes": [0, 1, 1], "attribute_names": ["a"]}, ValueError,
     r"attributes must have shape \(3, n_attributes\)"),
    ({"attributes": [[0, 1]] * 3, "attribute_names": ["a"]}, ValueError,
     "1 attribute_names for the 2 columns"),
    ({"attributes": [[0, 1]] * 3, "attribute_names": ["a", "a"]}, ValueError,
     r"attribute_names repeat \['a'\]"),
    ({"attributes": [[0, 1]] * 3}, ValueError, "attributes need attribute_names"),
    ({"attribute_names": ["a"]}, ValueError, "attribute_names given without attributes"),
    ({"attributes": [[0, 1]] * 3, "attribute_names": "ab"}, TypeError,
     "attribute_names must be a sequence of str"),
    ({"attributes": [[0, 1]] * 3, "attribute_names": ["a", ""]}, TypeError,
     "non-empty strings"),
    ({"attributes": [["0", "1"]] * 3, "attribute_names": ["a", "b"]}, TypeError,
     "0/1 matrix of bools or numbers"),
])
def test_bad_attributes(kwargs, error, message):
    with pytest.raises(error, match=message):
        Scene(np.zeros((3, 3)), **kwargs)


def test_attributes_kept_by_subset_replace_and_drop_nonfinite(rng):
    att = rng.integers(0, 2, (5, 3))
    names = ("a", "b", "c")
    s = Scene(rng.random((5, 3)), attributes=att, attribute_names=names)
    t = s.subset([True, False, True, True, False])
    np.testing.assert_array_equal(t.attributes, att[[0, 2, 3]])
    assert t.attribute_names == names
    u = s.replace(name="x")
    np.testing.assert_array_equal(u.attributes, att)
    assert u.attribute_names == names
    pts = s.points.copy()
    pts[1, 0] = np.nan
    v = Scene.drop_nonfinite(pts, attributes=att, attribute_names=names)
    np.testing.assert_array_equal(v.attributes, att[[0, 2, 3, 4]])
    with pytest.raises(ValueError, match="1 attribute_names for the 3 columns"):
        s.replace(attribute_names=["a"])
    s.attributes[0, 0] = 5  # changed in place: validate() catches it
    with pytest.raises(ValueError, match="0/1 indicator matrix"):
        s.validate()


def test_attributes_and_the_grid_come_after_the_old_fields():
    # positional construction is unchanged: attributes, then the grid, are the last fields
    names = [f.name for f in dataclasses.fields(Scene)]
    assert names[-6:] == ["name", "metadata", "attributes", "attribute_names", "grid_shape",
                          "grid_index"]
    s = Scene(np.zeros((1, 3)), None, None, None, None, None, None, None, [0], [1], "n", {"k": 1})
    assert s.segments.tolist() == [0] and s.labels.tolist() == [1] and s.name == "n"
    assert s.attributes is None and s.attribute_names is None
