import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.geometry.camera import Camera
from lanegraph.viz.example_scene import nuscenes_like_camera


def test_resize_keeps_rays_of_the_same_image_points():
    cam = nuscenes_like_camera(1600, 900)
    small = cam.resized(800, 448)
    pts = np.array([[1.0, 0.5, 10.0], [-3.0, 1.2, 25.0], [0.0, 0.0, 5.0]])
    uv, _ = cam.project(pts)
    uv_small, _ = small.project(pts)
    # The image corner (−0.5, −0.5) is fixed and pixel areas scale.
    np.testing.assert_allclose((uv_small + 0.5), (uv + 0.5) * np.array([800 / 1600, 448 / 900]), atol=1e-9)


def test_crop_shifts_the_principal_point():
    cam = nuscenes_like_camera(800, 448)
    crop = cam.cropped(100, 40, 600, 400)
    pts = np.array([[1.0, 0.5, 10.0]])
    np.testing.assert_allclose(crop.project(pts)[0], cam.project(pts)[0] - [100, 40], atol=1e-9)
    assert (crop.width, crop.height) == (600, 400)


def test_rays_invert_projection():
    cam = nuscenes_like_camera()
    uv = np.array([[10.0, 20.0], [400.0, 300.0]])
    rays = cam.rays(uv)
    np.testing.assert_allclose(cam.project(rays * 7.0)[0], uv, atol=1e-9)


def test_horizontal_fov_of_nuscenes_front_camera():
    assert np.degrees(nuscenes_like_camera(1600, 900).horizontal_fov_rad) == pytest.approx(64.5, abs=1.0)


def test_dict_round_trip():
    cam = nuscenes_like_camera()
    back = Camera.from_dict(cam.to_dict())
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.ego_from_cam, cam.ego_from_cam)
    assert (back.width, back.height) == (cam.width, cam.height)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"K": [[0, 0, 400], [0, 0, 224], [0, 0, 1]]}, "K: focal lengths"),
        ({"K": [[500, 0, 400], [0, 500, 224]]}, "K: expected a 3x3"),
        ({"K": [[500, 0, 400], [0, float("nan"), 224], [0, 0, 1]]}, "K: contains NaN"),
        ({"ego_from_cam": np.diag([2.0, 2.0, 2.0, 1.0]).tolist()}, "ego_from_cam: not a rigid"),
        ({"width": 0}, "width"),
        ({"height": 44.5}, "height"),
    ],
)
def test_bad_cameras_are_refused_naming_the_field(change, message):
    data = {**nuscenes_like_camera().to_dict(), **change}
    with pytest.raises(InputError, match=message):
        Camera.from_dict(data, "seq/camera.json")


def test_missing_fields_named():
    with pytest.raises(InputError, match="seq/camera.json: missing field"):
        Camera.from_dict({"K": np.eye(3).tolist()}, "seq/camera.json")


# ----------------------------------------------------------------- property-based
from hypothesis import given, settings
from hypothesis import strategies as st

_number = st.integers(-3, 3) | st.floats(allow_nan=True, allow_infinity=True, width=32)
_matrix = st.lists(st.lists(_number, min_size=2, max_size=5), min_size=2, max_size=5)


@settings(max_examples=300, deadline=None)
@given(st.fixed_dictionaries({}, optional={"K": _matrix | _number, "width": _number | st.text(max_size=3),
                                           "height": _number, "ego_from_cam": _matrix, "distortion": _matrix}))
def test_camera_reader_never_fails_other_than_with_a_clear_error(obj):
    try:
        cam = Camera.from_dict(obj, "camera.json")
    except InputError as e:
        assert str(e).startswith("camera.json") and "\n" not in str(e)
        return
    assert np.isfinite(cam.K).all() and abs(np.linalg.det(cam.K)) > 0 and cam.width > 0
