import json

import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.types import (
    Detection,
    Pose2D,
    Pose3D,
    Status,
    TaskStatus,
    check_image,
    check_quaternion,
)


def test_check_image_reports_shape_and_dtype():
    check_image(np.zeros((320, 400, 3), np.uint8), size=(400, 320))
    with pytest.raises(InputError, match=r"cam.png.*\(320, 400\)"):
        check_image(np.zeros((320, 400), np.uint8), "cam.png")
    with pytest.raises(InputError, match="float32"):
        check_image(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(InputError, match="400 x 320"):
        check_image(np.zeros((10, 10, 3), np.uint8), size=(400, 320))


def test_poses_validate():
    with pytest.raises(InputError, match="NaN"):
        Pose2D(1.0, float("nan"), 0.0)
    with pytest.raises(InputError, match="unit norm"):
        check_quaternion([0, 0, 0, 2.0])
    with pytest.raises(InputError, match=r"shape \(3\)"):
        Pose3D(np.zeros(2))
    p = Pose3D([0.1, 0.2, 0.3], [0, 0, np.sin(0.25), np.cos(0.25)])
    assert p.yaw() == pytest.approx(0.5)
    np.testing.assert_allclose(p.matrix()[:3, 3], [0.1, 0.2, 0.3])
    assert Pose3D.from_dict(p.to_dict()) == p


def test_detection_box_and_label():
    d = Detection("insertion", "object", [10, 20, 30, 60], 0.9)
    np.testing.assert_allclose(d.center, [20, 40])
    with pytest.raises(InputError, match="xyxy"):
        Detection("insertion", "object", [30, 20, 10, 60], 0.9)
    with pytest.raises(InputError, match="label"):
        Detection("insertion", "hand", [0, 0, 1, 1], 0.5)
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        Detection("insertion", "target", [0, 0, 1, 1], 1.5)


def test_task_status_json():
    s = TaskStatus(
        "in_progress",
        0.8,
        "insertion",
        object_pose={"base": Pose2D(1, 2, 0.1)},
        relative_position=[0.01, 0.0, 0.02],
        phase=0.4,
    )
    d = json.loads(json.dumps(s.to_dict()))
    assert d["status"] == "in_progress" and d["object_pose"]["base"]["x"] == 1
    assert s.status is Status.IN_PROGRESS
    with pytest.raises(ValueError):
        TaskStatus("finished", 0.5, "insertion")
    with pytest.raises(InputError, match="phase"):
        TaskStatus("success", 0.5, "insertion", phase=1.5)


def test_input_error_survives_pickling_with_its_parts():
    """Worker processes (synthesis, extraction) hand their errors back pickled."""
    import pickle

    from taskverify.errors import InputError

    err = InputError("/w/recordings/x/episode.json", "no mask\nfor camera 'base'", "frames[0]")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is InputError and str(back) == str(err)
    assert (back.path, back.problem, back.field) == (err.path, err.problem, err.field)
    assert "\n" not in str(back)
