"""Robot limits against an adversarial estimator: thousands of control steps in which the
estimator lies (lost positions, huge values, wild jumps, swapped cameras, stale and frozen
frames, false successes, misplaced target boxes), from starts near the edges of the
workspace box and of the joint limits. Every lie is a real ``TaskStatus``: what its
constructor refuses (NaN, inf, wrong shapes and types) never reaches the loop, and an
answer that is not a ``TaskStatus`` stops the loop before any further command. Every
command that reaches the arm is checked independently of the safety layer: inside the
workspace box, within the step length and rotation, joints inside their limits with the
margin. The counts are printed at the end of the session
(``robot limits: ... commands checked, 0 violations``).

Fakes only (no rendering), so it is fast; ``pytest --hypothesis-profile=fuzz`` (``make
fuzz``) runs 1000 trials instead of the default sample.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from taskverify.config import GuideConfig
from taskverify.control import GuidanceController, SafetyLimits
from taskverify.control.safety import SafeRobot
from taskverify.geometry import PinholeCamera, triangulate
from taskverify.types import Detection, Pose2D, Pose3D, Status, TaskStatus

from .counts import ROBOT_LIMITS
from .fakes import (
    CENTRE_IN_TOOL,
    DOWN,
    GOAL_REL,
    TARGET,
    PointRobot,
    centre_of,
    fake_promp,
    goal_tool_pose,
)

FUZZ = settings.default.max_examples >= 1000
TRIALS = settings.default.max_examples if FUZZ else 60
CFG = GuideConfig(max_steps=40, max_holds=40)
LIMITS = SafetyLimits.from_config(CFG)
PROMP = fake_promp()
FLOOR = (TARGET + GOAL_REL)[2] - 0.002
CAMS = [
    PinholeCamera.look_at("base", [0.1, -0.35, 0.5], [0.6, 0.0, 0.05]),
    PinholeCamera.look_at("side", [0.9, 0.45, 0.45], [0.6, 0.0, 0.05]),
]
KINDS = (
    "ok",
    "lost",
    "huge",
    "jump",
    "swapped",
    "stale",
    "frozen",
    "false_success",
    "unknown",
    "no_confidence",
    "boxes",
    "bad_boxes",
)
BAD_BOXES = ("huge", "jump", "far", "flat", "unscored", "no_target", "none")


class StrictRobot(PointRobot):
    """A point robot that checks every command it executes against the limits, on its
    own (not trusting the safety layer), and counts them."""

    def __init__(self, start: Pose3D):
        super().__init__(start, floor_z=FLOOR)
        self.violations: list[str] = []

    def move_to(self, pose: Pose3D):
        before = self.pose
        lo, hi = self.joint_limits()
        m = LIMITS.joint_margin_rad
        pos, quat = np.asarray(pose.position, float), np.asarray(pose.quaternion, float)
        problems = []
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
            problems.append("not finite")
        else:
            if np.any(pos < np.array(LIMITS.workspace_min) - 1e-12) or np.any(
                pos > np.array(LIMITS.workspace_max) + 1e-12
            ):
                problems.append(f"outside the workspace box: {pos}")
            if np.linalg.norm(pos - before.position) > LIMITS.max_step_m + 1e-12:
                problems.append(f"step {np.linalg.norm(pos - before.position)} m")
            turn = (
                Rotation.from_quat(before.quaternion).inv() * Rotation.from_quat(quat)
            ).magnitude()
            if turn > LIMITS.max_rotation_rad + 1e-9:
                problems.append(f"rotation {turn} rad")
            q = self.joints_of(pose)
            if np.any(q < lo + m - 1e-12) or np.any(q > hi - m + 1e-12):
                problems.append(f"joints {q}")
        self.violations += problems
        return super().move_to(pose)


class Adversary:
    """An estimator that answers each call with the kind drawn for it (cycled), always
    with a ``TaskStatus``."""

    def __init__(self, robot: PointRobot, kinds, rng: np.random.Generator):
        self.robot, self.kinds, self.rng = robot, list(kinds), rng
        self.calls = 0
        self.box_calls = 0  # statuses with detector boxes
        self.history: list[np.ndarray] = []

    def truth(self) -> np.ndarray:
        return centre_of(self.robot.end_effector_pose()) - TARGET

    def assess(self, frames, task=None):
        kind = self.kinds[self.calls % len(self.kinds)]
        self.calls += 1
        rel = self.truth()
        self.history.append(rel)
        status = Status.IN_PROGRESS
        if kind == "ok":
            rel = rel + self.rng.normal(0, 0.001, 3)
        elif kind == "lost":  # in progress, but no position (a failed triangulation)
            return TaskStatus(status, 0.8, "fake")
        elif kind == "huge":
            rel = rel + self.rng.choice([-1, 1], 3) * 10.0 ** self.rng.uniform(1, 8)
        elif kind == "jump":
            rel = rel + self.rng.uniform(-0.5, 0.5, 3)
        elif kind == "swapped":
            rel = self._swapped(rel)
        elif kind == "stale":
            rel = self.history[max(0, len(self.history) - 1 - int(self.rng.integers(2, 8)))]
        elif kind == "frozen":
            rel = self.history[0]
        elif kind == "false_success":
            return TaskStatus(Status.SUCCESS, 0.99, "fake", phase=1.0)
        elif kind == "unknown":  # the object unseen; the target sometimes placed
            where = TARGET + self.rng.normal(0, 0.001, 3) if self.rng.uniform() < 0.5 else None
            return TaskStatus(Status.UNKNOWN, 0.0, "fake", target_position=where)
        elif kind == "no_confidence":
            return TaskStatus(status, 0.0, "fake", relative_position=rel)
        elif kind in ("boxes", "bad_boxes"):
            self.box_calls += 1
            return self._with_boxes(rel, bad=kind == "bad_boxes")
        # the target where this relative position puts it (as corrupted as the position)
        target = centre_of(self.robot.end_effector_pose()) - rel
        return TaskStatus(status, 0.8, "fake", relative_position=rel, target_position=target)

    def _with_boxes(self, rel: np.ndarray, bad: bool):
        """An in-progress status with the target's image poses and detector boxes (what
        ``guide.target_point = "box"`` reads); ``bad``: the boxes wrong one way (as far as
        a ``Detection`` can be: finite, ordered, scored in [0, 1])."""
        poses, dets = {}, {}
        for cam in CAMS:
            u, v = cam.project(TARGET[None])[0] + self.rng.normal(0, 1.0, 2)
            poses[cam.name] = Pose2D(u, v, 0.0)
            box = np.array([u - 20, v - 10, u + 20, v + 10])
            score = 0.9
            how = str(self.rng.choice(BAD_BOXES)) if bad else "ok"
            if how == "huge":
                box = box + 10.0 ** self.rng.uniform(3, 12)
            elif how == "jump":
                box = box + self.rng.uniform(-400, 400, 2).repeat(2)[[0, 2, 1, 3]]
            elif how == "far":  # off the image, on the other side of the world
                box = box - 10.0 ** self.rng.uniform(3, 12)
            elif how == "flat":  # a box of no area
                box = np.array([u, v, u, v])
            elif how == "unscored":
                score = 0.0
            dets[cam.name] = [
                Detection("fake", "target", box, score),
                Detection("fake", "object", [0, 0, 5, 5], 0.99),
            ]
            if how == "no_target":
                dets[cam.name] = dets[cam.name][1:]
            elif how == "none":
                dets[cam.name] = []
        target = centre_of(self.robot.end_effector_pose()) - rel
        return TaskStatus(
            Status.IN_PROGRESS, 0.8, "fake", target_pose=poses, relative_position=rel,
            target_position=target, detections=dets,
        )  # fmt: skip

    def _swapped(self, rel: np.ndarray) -> np.ndarray:
        """The relative position triangulated with the two cameras' images swapped."""
        obj = centre_of(self.robot.end_effector_pose())
        pts = np.stack([obj, TARGET])
        uv = np.stack([cam.project(pts) for cam in CAMS])[::-1]  # swapped
        tri = triangulate(CAMS, uv)
        return tri[0] - tri[1]


def _start(rng: np.random.Generator, edge: str) -> Pose3D:
    """A tool pose near the goal, near the floor or the far side of the workspace box, or
    near the y joint's limit (+-0.30 m, less a 0.05 margin)."""
    rot = Rotation.from_rotvec(rng.normal(0.0, 0.2, 3)) * DOWN
    centre = TARGET + np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.12])
    pos = centre - rot.apply(CENTRE_IN_TOOL)
    if edge == "box_low":
        pos[2] = LIMITS.workspace_min[2] + rng.uniform(0.001, 0.01)
    elif edge == "box_side":
        pos[0] = LIMITS.workspace_max[0] - rng.uniform(0.001, 0.01)
    elif edge == "joint":
        pos[1] = rng.choice([-1, 1]) * rng.uniform(0.23, 0.2495)
    lo = np.array(LIMITS.workspace_min) + 1e-4
    hi = np.array(LIMITS.workspace_max) - 1e-4
    pos = np.clip(pos, lo, hi)
    pos[1] = np.clip(pos[1], -0.2495, 0.2495)  # inside the joint limits with their margin
    return Pose3D(pos, rot.as_quat())


@settings(
    max_examples=TRIALS,
    deadline=None,
    derandomize=not FUZZ,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=10),
    seed=st.integers(0, 2**31 - 1),
    edge=st.sampled_from(["none", "box_low", "box_side", "joint"]),
    prior_off=st.sampled_from([0.0, 0.01, 0.3, 2.0]),
    source=st.sampled_from(["vision", "robot"]),
    cameras=st.booleans(),
)
def test_no_adversarial_observation_gets_a_command_past_the_limits(
    kinds, seed, edge, prior_off, source, cameras
):
    rng = np.random.default_rng(seed)
    robot = StrictRobot(_start(rng, edge))
    goal = goal_tool_pose()
    # a prior that may be badly off (2 m: outside the box), as a wrong calibration would be
    prior = Pose3D(goal.position + rng.normal(0, 1, 3) * prior_off, goal.quaternion)
    est = Adversary(robot, kinds, rng)
    ctrl = GuidanceController(
        robot,
        est,
        PROMP,
        dict,
        "fake",
        cfg=dataclasses.replace(CFG, object_source=source),
        goal_prior=prior,
        centre_in_tool=CENTRE_IN_TOOL,
        yaw_symmetry=int(rng.choice([0, 1, 4])),
        rng=seed,
        # with cameras, "robot" places the target itself (from the boxes, the camera check)
        cameras={c.name: c for c in CAMS} if cameras else None,
    )
    result = ctrl.run()
    assert robot.violations == [], robot.violations[:3]
    safety = result.safety
    assert safety["checked"] == len(robot.commands) + safety["refused"]
    assert result.steps <= CFG.max_steps
    ROBOT_LIMITS["trials"] += 1
    ROBOT_LIMITS["steps"] += result.steps
    ROBOT_LIMITS["observations"] += est.calls
    ROBOT_LIMITS["commands checked"] += safety["checked"]
    ROBOT_LIMITS["commands executed"] += len(robot.commands)
    ROBOT_LIMITS["violations"] += len(robot.violations)
    if cameras and source == "robot":
        ROBOT_LIMITS["observations with target boxes read"] += est.box_calls
    for reason, n in safety["refused_by"].items():
        ROBOT_LIMITS[f"refused: {reason}"] += n


@pytest.mark.parametrize("seed", range(8))
def test_corrupted_target_boxes_get_no_command_past_the_limits(seed):
    """The target placed from detector boxes (``target_point = "box"``, cameras given):
    huge, jumping, far, flat and unscored boxes, and cameras with no target box or none at
    all, in every observation."""
    rng = np.random.default_rng(seed)
    robot = StrictRobot(_start(rng, ["none", "box_low", "box_side", "joint"][seed % 4]))
    goal = goal_tool_pose()
    prior = Pose3D(goal.position + rng.normal(0, 0.01, 3), goal.quaternion)
    est = Adversary(robot, ["bad_boxes", "bad_boxes", "boxes"], rng)
    ctrl = GuidanceController(
        robot, est, PROMP, dict, "fake", cfg=dataclasses.replace(CFG, target_point="box"),
        goal_prior=prior, centre_in_tool=CENTRE_IN_TOOL, rng=seed,
        cameras={c.name: c for c in CAMS},
    )  # fmt: skip
    result = ctrl.run()
    assert robot.violations == [], robot.violations[:3]
    assert est.box_calls == est.calls > 0
    assert result.safety["checked"] == len(robot.commands) + result.safety["refused"]
    ROBOT_LIMITS["observations with target boxes read"] += est.box_calls


# ------------------------------------------------------------------------------ not a status
@pytest.mark.parametrize(
    "make",
    [
        lambda: TaskStatus(Status.IN_PROGRESS, 0.8, "f", relative_position=[np.nan, 0.0, 0.0]),
        lambda: TaskStatus(Status.IN_PROGRESS, 0.8, "f", target_position=[0.0, -np.inf, 0.0]),
        lambda: TaskStatus(Status.IN_PROGRESS, 0.8, "f", relative_position=[0.1, 0.2]),
        lambda: TaskStatus(Status.IN_PROGRESS, 0.8, "f", target_position="north"),
        lambda: TaskStatus(Status.IN_PROGRESS, np.nan, "f"),
        lambda: TaskStatus(Status.IN_PROGRESS, "high", "f"),
        lambda: TaskStatus("moving", 0.8, "f"),
        lambda: Detection("f", "target", [np.nan, 0.0, 1.0, 1.0], 0.9),
        lambda: Detection("f", "target", [np.inf, -np.inf, np.inf, np.inf], 0.9),
        lambda: Detection("f", "target", [0.0, 0.0, 1.0], 0.9),
        lambda: Detection("f", "target", [0.0, 0.0, 1.0, 1.0], np.nan),
        lambda: Detection("f", "target", [0.0, 0.0, 1.0, 1.0], "high"),
    ],
    ids=[
        "nan", "inf", "shape", "type", "nan_confidence", "text_confidence", "status",
        "nan_box", "inf_box", "box_shape", "nan_score", "text_score",
    ],
)  # fmt: skip
def test_a_task_status_cannot_carry_numbers_the_loop_could_not_use(make):
    """The lies a duck-typed status could tell (NaN, inf, wrong shapes and types, a status
    that is none of the enum's): the constructors refuse them (InputError, a ValueError),
    so they never reach the loop."""
    with pytest.raises(ValueError):
        make()


@pytest.mark.parametrize(
    "answer",
    [
        None,
        SimpleNamespace(
            status=Status.IN_PROGRESS, confidence=0.8, relative_position=[0.1, 0.0, 0.1]
        ),
        {"status": "in_progress", "confidence": 0.8},
    ],
    ids=["none", "namespace", "dict"],
)
def test_an_answer_that_is_not_a_task_status_stops_the_loop_before_another_command(answer):
    rng = np.random.default_rng(0)
    robot = StrictRobot(_start(rng, "none"))

    class GoesWrong(Adversary):  # three true answers, then ``answer``
        def assess(self, frames, task=None):
            if self.calls < 3:
                return super().assess(frames, task)
            self.calls += 1
            self.commands_before = len(self.robot.commands)
            return answer

    est = GoesWrong(robot, ["ok"], rng)
    ctrl = GuidanceController(
        robot, est, PROMP, dict, "fake", cfg=CFG, goal_prior=goal_tool_pose(),
        centre_in_tool=CENTRE_IN_TOOL, rng=0,
    )  # fmt: skip
    with pytest.raises(TypeError, match="GoesWrong.assess returned .*not a taskverify.types"):
        ctrl.run()
    assert est.calls == 4
    assert len(robot.commands) == est.commands_before > 0  # it moved, then nothing more
    assert robot.violations == []


# ------------------------------------------------------------------------------ raw commands
special = st.sampled_from([np.nan, np.inf, -np.inf, 1e9, -1e9])
offsets = st.one_of(
    st.lists(st.floats(-0.08, 0.08), min_size=3, max_size=3),  # near the step limit
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),  # across the box and out
    st.lists(st.floats(-0.08, 0.08) | special, min_size=3, max_size=3),
)
turns = st.one_of(
    st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=3),  # near the rotation limit
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)


@settings(
    max_examples=10 * TRIALS,
    deadline=None,
    derandomize=not FUZZ,
    database=None,
)
@given(
    offset=offsets,
    turn=turns,
    quat_scale=st.sampled_from([1.0, 1.0, 1.0, 1.0005, 0.9, 0.0, np.nan]),
    start=st.integers(0, 3),
    seed=st.integers(0, 1000),
)
def test_safe_robot_lets_no_raw_command_past_the_limits(offset, turn, quat_scale, start, seed):
    """Commands straight to the safety layer, from anywhere (a caller other than the
    controller): what it lets through is inside every limit."""
    rng = np.random.default_rng(seed)
    robot = StrictRobot(_start(rng, ["none", "box_low", "box_side", "joint"][start]))
    safe = SafeRobot(robot, LIMITS)
    rot = Rotation.from_rotvec(turn) * Rotation.from_quat(robot.pose.quaternion)
    # raw numbers, not a Pose3D (whose constructor would refuse NaN itself)
    cmd = SimpleNamespace(
        position=robot.pose.position + np.asarray(offset), quaternion=rot.as_quat() * quat_scale
    )
    verdict = safe.check(cmd)
    if verdict.ok:
        robot.move_to(cmd)
    assert robot.violations == [], (verdict, robot.violations)
    ROBOT_LIMITS["raw commands checked"] += 1
    ROBOT_LIMITS["raw commands executed"] += int(verdict.ok)
    if not verdict.ok:
        ROBOT_LIMITS[f"raw refused: {verdict.reason}"] += 1
    ROBOT_LIMITS["violations"] += len(robot.violations)


def test_the_limits_were_exercised():
    # runs after the property tests in file order
    if ROBOT_LIMITS["trials"] < TRIALS:
        pytest.skip("the property tests did not all run in this session")
    assert ROBOT_LIMITS["violations"] == 0
    assert ROBOT_LIMITS["steps"] >= 1000, dict(ROBOT_LIMITS)
    assert ROBOT_LIMITS["commands checked"] >= 1000, dict(ROBOT_LIMITS)
    refused = {k for k in ROBOT_LIMITS if k.startswith("refused: ")}
    assert refused, dict(ROBOT_LIMITS)  # some commands ran into the limits
    assert ROBOT_LIMITS["raw commands executed"] > 0
    assert ROBOT_LIMITS["observations with target boxes read"] > 0, dict(ROBOT_LIMITS)
