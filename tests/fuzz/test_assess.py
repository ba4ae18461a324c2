"""Fuzz target of :meth:`TaskStatusEstimator.assess`: random frames (camera names, shapes,
dtypes, values) and random network outputs (NaN boxes, scores out of range, unknown
classes). Bad frames raise InputError; any network output gives a valid TaskStatus."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from taskverify.models.detector import class_roles
from taskverify.status import TaskStatusEstimator
from taskverify.tasks import load_task
from taskverify.types import Detection, Status, TaskStatus
from tests.untrained import CAMS

from .strategies import check_documented, fuzz_settings

SPECS = {t: load_task(t) for t in ("insertion", "toolbox")}
CLASSES = [f"{t}/{c}" for t, s in SPECS.items() for c in s.detector_classes]
ROLES = dict(zip(CLASSES, class_roles(CLASSES, SPECS.values()), strict=True))
W, H = 40, 32

numbers = st.floats(allow_nan=True, allow_infinity=True, width=32) | st.floats(-50, 90)
detection = st.fixed_dictionaries(
    {
        "class_name": st.sampled_from([*CLASSES, "other/thing", "insertion", ""]),
        "box": st.lists(numbers, min_size=4, max_size=4),
        "score": numbers,
    }
)
frame = st.one_of(
    # the right size, random content
    hnp.arrays(np.uint8, (H, W, 3), elements=st.integers(0, 255)),
    # random shapes and dtypes
    hnp.arrays(
        hnp.scalar_dtypes(),
        hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=6),
    ),
    st.sampled_from([None, "image.png", [[1, 2, 3]], np.zeros((H, W, 3), np.float32)]),
    st.just(np.zeros((H, W, 3), np.uint8)[:, ::-1]),  # a non-contiguous view
)


good_frame = hnp.arrays(np.uint8, (H, W, 3), elements=st.integers(0, 255))
frames_of = st.one_of(
    # valid frames of one or both calibrated cameras: the network outputs are fuzzed
    st.dictionaries(st.sampled_from(["base", "side"]), good_frame, min_size=1, max_size=2),
    st.dictionaries(st.sampled_from(["base", "side"]), good_frame, min_size=2, max_size=2),
    # anything
    st.dictionaries(st.sampled_from(["base", "side", "top", "", "BASE"]), frame, max_size=3),
)


@fuzz_settings
@given(
    frames=frames_of,
    outputs=st.lists(st.lists(detection, max_size=6), min_size=0, max_size=3),
    poses=st.lists(numbers, min_size=3, max_size=3),
    task=st.sampled_from([None, None, "insertion", "toolbox", "plier_strip"]),
    as_dict=st.sampled_from([True, True, True, False]),
)
def test_assess(frames, outputs, poses, task, as_dict):
    def detector(images):
        # one list per image (a short answer is padded with nothing seen), typed as the
        # detector types its own (typed_detections): the score clipped to [0, 1], a class
        # it does not have none it reports
        found = [outputs[i] if i < len(outputs) else [] for i in range(len(images))]
        return [
            [
                Detection(*ROLES[d["class_name"]], d["box"], float(np.clip(d["score"], 0, 1)))
                for d in ds
                if d["class_name"] in ROLES
            ]
            for ds in found
        ]

    def regressor(frames, index, boxes, labels):
        return np.tile(np.asarray(poses, float), (len(boxes), 1))

    est = TaskStatusEstimator(
        detector,
        regressor,
        SPECS,
        {t: CAMS for t in SPECS},
        success_threshold=0.7,
        detection_threshold=0.5,
    )
    arg = frames if as_dict else list(frames.values())
    status = check_documented("assess", est.assess, arg, task)
    if status is None:
        return
    assert isinstance(status, TaskStatus)
    assert status.status in (Status.SUCCESS, Status.IN_PROGRESS, Status.UNKNOWN)
    assert 0.0 <= status.confidence <= 1.0
    if status.relative_position is not None:
        assert np.all(np.isfinite(status.relative_position))
    if status.phase is not None:
        assert 0.0 <= status.phase <= 1.0
    for poses_of in (status.object_pose, status.target_pose):
        for p in (poses_of or {}).values():
            assert np.all(np.isfinite([p.x, p.y, p.theta]))
    status.to_dict()  # serialisable
