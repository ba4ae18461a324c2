"""The guidance loop of the paper (II-B, III-C): observe, plan with the ProMP, step, re-plan.

:meth:`GuidanceController.run` reads as the paper's loop::

    status = observe()                            # both cameras -> the estimator
    plan   = ProMP | start (k = 0) | goal (k = 1)  # object relative to target
    until success is verified or N steps:
        if k < 1:  step dk along the plan through inverse kinematics
        else:      a small random motion near the goal (lift, shift, descend)
        status = observe();  k = phase on the plan;  plan = plan | (k, observed)

The ProMP models the position of the object's centre relative to the target's centre (world
frame, metres), as the estimator's ``relative_position`` measures it. A step commands the
tool pose ``current + (desired relative position - observed relative position)``: the
observation closes the loop, so the robot need not know where the target is. What the
cameras cannot tell, the robot takes from its own prior of the goal tool pose
(``goal_prior``, off by the calibration error): the tool's orientation, and, weighed against
the cameras per axis, the goal position (:meth:`GuidanceController._goal_pose`). The rules
of each step are in the methods' docstrings; how the loop departs from the paper (where the
held object is seen from, doubted success claims, a search by touch before the random
motions) and how to connect an arm: ``docs/guide-your-arm.md``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from taskverify.config import GuideConfig
from taskverify.control.recalibration import CameraCheck, image_xy, triangulated_target
from taskverify.control.safety import SafeRobot, SafetyLimits
from taskverify.errors import InputError, SafetyError
from taskverify.motion import ProMP
from taskverify.types import Pose3D, Status, TaskStatus
from taskverify.world.protocols import Estimator, MoveResult, Robot, missing_members

OBJECT_SOURCES = ("vision", "robot")  # where the held object's position comes from
SEARCH_JAM_M = 0.01  # an object stopped this far above the goal estimate has jammed
SEARCH_WIGGLE_M = 0.002  # the sideways test of an object gone in (the peg's clearance: 1 mm)

# ------------------------------------------------------------------------------ maths


def clip_step(current: Pose3D, target: Pose3D, max_m: float, max_rad: float) -> Pose3D:
    """``target``, or the pose that far along the way from ``current`` that neither the
    translation exceeds ``max_m`` (metres) nor the rotation ``max_rad`` (radians)."""
    d = target.position - current.position
    dist = float(np.linalg.norm(d))
    r0, r1 = Rotation.from_quat(current.quaternion), Rotation.from_quat(target.quaternion)
    turn = float((r0.inv() * r1).magnitude())
    s = 1.0
    if dist > max_m:
        s = min(s, max_m / dist)
    if turn > max_rad:
        s = min(s, max_rad / turn)
    if s >= 1.0:
        return target
    q = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([current.quaternion, target.quaternion])))
    return Pose3D(current.position + s * d, q([s]).as_quat()[0])


def fuse_goal(
    prior: np.ndarray, prior_cov: np.ndarray, visual: np.ndarray, visual_cov: np.ndarray
) -> np.ndarray:
    """Product of two Gaussian estimates of the goal position, its mean, shape (3,) metres.

    ``(P^-1 + V^-1)^-1 (P^-1 p + V^-1 v)``, computed as ``p + P (P + V)^-1 (v - p)``.

    Parameters
    ----------
    prior, visual : array, shape (3,), metres
    prior_cov, visual_cov : array, shape (3, 3), m^2
    """
    p, v = np.asarray(prior, float), np.asarray(visual, float)
    P, V = np.asarray(prior_cov, float), np.asarray(visual_cov, float)
    return p + P @ np.linalg.solve(P + V, v - p)


def symmetric_turns(goal: Rotation, current: Rotation, order: int, n_round: int = 12):
    """The orientations equivalent to ``goal`` under the held object's symmetry about its own
    z axis, nearest to ``current`` first.

    Parameters
    ----------
    goal, current : Rotation
    order : int
        Symmetry order about the tool's z axis: ``n`` turns of ``2 pi / n`` look and fit
        alike (a square peg: 4); 0 for any turn (a round peg: the nearest turn, then
        ``n_round`` evenly spaced ones); 1 for none.

    Returns
    -------
    list of Rotation
    """
    if order == 1:
        return [goal]
    if order == 0:
        # the nearest: maximise trace(current^T goal Rz(psi)) over psi, in closed form
        m = goal.as_matrix().T @ current.as_matrix()
        psi = math.atan2(m[1, 0] - m[0, 1], m[0, 0] + m[1, 1])
        angles = psi + 2.0 * math.pi * np.arange(n_round) / n_round
    else:
        angles = 2.0 * math.pi * np.arange(order) / order
    turns = [goal * Rotation.from_rotvec([0.0, 0.0, a]) for a in angles]
    return sorted(turns, key=lambda r: (r.inv() * current).magnitude())


def nearest_symmetric(goal: Rotation, current: Rotation, order: int) -> Rotation:
    """The orientation equivalent to ``goal`` (see :func:`symmetric_turns`) nearest to
    ``current``: the least turn of the wrist."""
    return symmetric_turns(goal, current, order)[0]


def search_offsets(radius: float, pitch: float) -> np.ndarray:
    """Lateral offsets (n, 2) metres of a search by touch: the points of a square grid of
    spacing ``pitch`` within ``radius`` of the centre, nearest first (ring by ring, each ring
    by angle), so the probes spiral outwards from where the hole is most likely.

    Parameters
    ----------
    radius, pitch : float, metres; ``radius <= 0`` gives only the centre.
    """
    if radius <= 0:
        return np.zeros((1, 2))
    if not (pitch > 0 and math.isfinite(pitch)):
        raise InputError(None, f"must be a positive length, got {pitch}", "guide.search_pitch_m")
    n = int(math.floor(radius / pitch + 1e-9))
    ij = np.arange(-n, n + 1) * pitch
    grid = np.stack(np.meshgrid(ij, ij, indexing="ij"), -1).reshape(-1, 2)
    r = np.linalg.norm(grid, axis=1)
    grid, r = grid[r <= radius + 1e-12], r[r <= radius + 1e-12]
    order = np.lexsort((np.arctan2(grid[:, 1], grid[:, 0]), np.round(r / pitch, 6)))
    return grid[order]


def relative_of(
    status: TaskStatus, success_too: bool = False, held=None, target=None
) -> np.ndarray | None:
    """The status's relative position (3,) metres when it is usable, else None.

    Usable: the status is ``Status.IN_PROGRESS`` (or, with ``success_too``,
    ``Status.SUCCESS``), and it has a relative position. With ``held`` (the object's centre
    (3,) as the robot knows it from its joints) the answer is ``held - target_position``
    instead: the cameras place only the target (``object_source = "robot"``), so a
    ``Status.UNKNOWN`` status whose target position is known is usable too (the held object
    alone was not seen); one without a target position is not. ``target`` (3,), when
    given, replaces the status's target position (the controller's own triangulation with
    corrected cameras); it and ``held`` must be three finite numbers to count.
    """
    usable = (Status.IN_PROGRESS, Status.SUCCESS) if success_too else (Status.IN_PROGRESS,)
    if held is not None:  # the object's own image may be missing: the arm knows where it is
        usable += (Status.UNKNOWN,)
    if status.status not in usable:
        return None
    if held is None:
        return _finite3(status.relative_position)
    target = _finite3(target if target is not None else status.target_position)
    held = _finite3(held)
    return None if target is None or held is None else held - target


def _best_target_centre(detections) -> np.ndarray | None:
    """The centre (2,) of the highest-scoring finite ``target`` box among ``detections``
    (:class:`~taskverify.types.Detection`, or objects with its ``label``, ``score`` and
    ``box`` (x0, y0, x1, y1)); None when there is none. Malformed entries are skipped:
    :class:`~taskverify.types.TaskStatus` does not check what its ``detections`` hold."""
    best, best_score = None, -np.inf
    try:
        items = list(detections)
    except TypeError:
        return None
    for d in items:
        try:
            if d.label != "target":
                continue
            score = float(d.score)
            b = np.asarray(d.box, dtype=float).reshape(-1)
        except (AttributeError, TypeError, ValueError, OverflowError):
            continue
        if b.shape != (4,) or not np.all(np.isfinite(b)) or not np.isfinite(score):
            continue
        if score > best_score:
            best, best_score = np.array([0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])]), score
    return best


def _finite3(value) -> np.ndarray | None:
    """``value`` as three finite floats, else None."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        return None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        return None
    return arr


# ------------------------------------------------------------------------------ records
PLAN_PHASES = np.linspace(0.0, 1.0, 21)  # where StepRecord.plan samples the plan


@dataclass
class StepRecord:
    """One control step: what was commanded and what was seen afterwards.

    Attributes
    ----------
    step : int
        0 for the first observation, then 1, 2, ...
    action : str
        What the robot did: ``"observe"`` (the first observation), ``"plan"`` (a step along
        the plan), ``"settle"`` / ``"search"`` / ``"random"`` (end attempts), ``"hold"``
        (nothing, after an observation it could not use, or while an object that went in
        waits for its success to be verified), ``"refused"`` (the safety layer refused the command;
        the arm stayed), ``"start"`` (the open loop's start).
    status : str
        The estimator's status after the step.
    observation : str
        What the loop made of it: ``"used"``, ``"success"``, ``"unusable"`` (unknown, or no
        finite relative position), ``"jump"`` (rejected: too far from the prediction),
        ``"early_success"`` (a success claimed before ``min_success_phase``, without poses:
        the plan goes on; a claim with poses that is not believed, early or with the arm
        farther than ``success_gate_m`` from its goal estimate, is ``"used"`` as an
        observation), ``"none"`` (the open loop looks at nothing).
    confidence : float
    phase : float or None
        The controller's phase after the step.
    command : list of 3 floats or None
        The last commanded tool position, metres.
    move : str or None
        How the last move ended: ``"reached"``, ``"contact"``, ``"unreachable"``.
    relative_position : list of 3 floats or None
        The observed relative position, metres.
    seconds : float
        Wall time of the step (command, render, assessment).
    plan : list of lists of 3 floats or None
        The plan after the step: the mean relative position of the ProMP conditioned on
        every accepted observation and the goal, at the phases :data:`PLAN_PHASES`, metres
        (None before the first usable observation). How the plan changed during a trial,
        as the paper's Fig. 5.
    probes : int
        Touches of a ``"search"`` step (see :meth:`GuidanceController._search`), else 0.
    """

    step: int
    action: str
    status: str
    confidence: float
    observation: str = "used"
    phase: float | None = None
    command: list[float] | None = None
    move: str | None = None
    relative_position: list[float] | None = None
    seconds: float = 0.0
    plan: list[list[float]] | None = None
    probes: int = 0


@dataclass
class GuidanceResult:
    """What a guided (or open-loop) execution ended with.

    Attributes
    ----------
    status : Status
        ``SUCCESS`` when the estimator verified success, ``FAILURE`` after ``max_steps``;
        ``UNKNOWN`` for the open loop, which has no way to know.
    steps : int
        Control steps used (commands and holds).
    records : list of StepRecord
    safety : dict
        ``checked``, ``refused`` and ``refused_by`` of the safety layer.
    goal_estimate : list of 3 floats or None
        The final goal tool position the controller believed in, metres.
    seconds : float
    cameras : dict
        With the camera check (``object_source = "robot"`` and cameras given):
        ``turn_deg`` per judged camera (its estimated turn from the calibration),
        ``shift_px`` (how far that turn moves the held object's pixels, or for a
        registered camera its image, median), ``corrected`` (the cameras taken as bumped)
        and ``registered`` (camera -> agreeing features, for those judged by their view of
        the scene).
    """

    status: Status
    steps: int
    records: list[StepRecord] = field(default_factory=list)
    safety: dict[str, Any] = field(default_factory=dict)
    goal_estimate: list[float] | None = None
    seconds: float = 0.0
    cameras: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": str(self.status),
            "steps": self.steps,
            "safety": self.safety,
            "goal_estimate": self.goal_estimate,
            "seconds": self.seconds,
            "cameras": self.cameras,
            "records": [asdict(r) for r in self.records],
        }


# ------------------------------------------------------------------------------ controller


def check_guide_config(cfg: GuideConfig, source: str | None = None, limits: bool = True) -> None:
    """Refuse loop settings the loop could not run with: the phase step, the object source
    and, with ``limits``, the safety limits, named as ``guide.<field>`` (``source``: what
    gave them, e.g. ``"--set"``).

    Raises
    ------
    InputError
    """
    if not (0.0 < cfg.dk <= 1.0):
        raise InputError(source, f"must be in (0, 1], got {cfg.dk}", "guide.dk")
    if cfg.object_source not in OBJECT_SOURCES:
        raise InputError(
            source,
            f"must be one of {OBJECT_SOURCES}, got {cfg.object_source!r}",
            "guide.object_source",
        )
    if limits:
        try:
            SafetyLimits.from_config(cfg)
        except InputError as exc:
            raise InputError(source, exc.problem, f"guide.{exc.field or 'workspace_min'}") from exc


class GuidanceController:
    """Closed-loop guidance of a robot by the task status estimator and a ProMP.

    Parameters
    ----------
    robot : Robot
        The arm; its tool is the held object's part frame. Wrapped in a
        :class:`~taskverify.control.safety.SafeRobot` unless it is one.
    estimator : Estimator or None
        Anything with the :class:`~taskverify.world.protocols.Estimator` protocol's
        ``assess(frames, task=...) -> TaskStatus``, e.g.
        :class:`~taskverify.status.TaskStatusEstimator`. Each answer must be a
        :class:`~taskverify.types.TaskStatus`: the loop reads its fields by name. None
        only for :meth:`run_open_loop`, which looks at nothing; :meth:`run` needs one.
    promp : ProMP
        The task's ProMP of the object's centre relative to the target's (3-D, metres).
    frames : callable () -> dict camera name -> (H, W, 3) uint8
        Grabs one frame per camera (``world.render`` in the simulator).
    task : str
        The task the estimator assesses.
    cfg : GuideConfig, optional
    goal_prior : Pose3D, optional
        The robot's prior of the tool pose that completes the task (its calibration). Gives
        the goal orientation and is fused with the cameras' goal; without it the orientation
        is kept and the goal comes from the cameras alone. Required by :meth:`run_open_loop`.
    centre_in_tool : array (3,), metres
        The object's labelled centre in the tool frame (the grasp is known to the robot);
        lets a rotation of the tool keep the centre where the plan wants it.
    yaw_symmetry : int
        The object's symmetry order about the tool's z axis (0 round, 1 none). When that axis
        is vertical at the goal (a peg), the goal orientation is the equivalent one
        (:func:`symmetric_turns`) whose inverse-kinematics preview at the prior goal leaves
        the joints the most room, the nearest to the start among equals: moving across the
        table turns the base joint, and the wrist must not run out of range on the way.
    limits : SafetyLimits, optional
        Default: from ``cfg``.
    rng : numpy Generator or int, optional
        Draws the random end motions.
    cameras : mapping camera name -> PinholeCamera, optional
        The calibration the robot has; with ``object_source = "robot"`` it places the target
        and the camera check (:class:`~taskverify.control.recalibration.CameraCheck`) may
        correct it.
    reference_views : mapping camera name -> list of images or ViewFeatures, optional
        Views the cameras took with that calibration (the demonstrations' first frames):
        the loop's first view is registered against them (:meth:`CameraCheck.register`).

    Raises
    ------
    InputError
        ``cfg.dk`` outside (0, 1], an unknown ``cfg.object_source``, or a ProMP that is not
        fitted or not 3-D.
    TypeError
        ``robot`` is not a :class:`~taskverify.world.protocols.Robot` or ``estimator`` not
        an :class:`~taskverify.world.protocols.Estimator` (the message names what each
        lacks); while running, an answer of the estimator that is not a ``TaskStatus``
        (the loop stops there, before any further command).
    """

    def __init__(
        self,
        robot: Robot,
        estimator: Estimator | None,
        promp: ProMP,
        frames: Callable[[], Mapping[str, np.ndarray]],
        task: str,
        *,
        cfg: GuideConfig | None = None,
        goal_prior: Pose3D | None = None,
        centre_in_tool=(0.0, 0.0, 0.0),
        yaw_symmetry: int = 1,
        limits: SafetyLimits | None = None,
        rng: np.random.Generator | int | None = None,
        cameras: Mapping[str, Any] | None = None,
        reference_views: Mapping[str, Any] | None = None,
    ):
        self.cfg = cfg or GuideConfig()
        check_guide_config(self.cfg, limits=limits is None)
        if promp.n_dims != 3 or not promp.is_fitted:
            raise InputError(None, f"needs a fitted 3-D ProMP, got {promp!r}", "promp")
        if estimator is not None and not isinstance(estimator, Estimator):
            raise TypeError(
                f"{type(estimator).__name__} is not a taskverify.world.protocols.Estimator: "
                f"it lacks {', '.join(missing_members(estimator, Estimator))}"
            )
        limits = limits or SafetyLimits.from_config(self.cfg)
        self.robot = robot if isinstance(robot, SafeRobot) else SafeRobot(robot, limits)
        self.estimator = estimator
        self.promp = promp
        self.frames = frames
        self.task = task
        self.goal_prior = goal_prior
        self.centre_in_tool = np.asarray(centre_in_tool, float).reshape(3)
        self.yaw_symmetry = int(yaw_symmetry)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.r_goal = promp.mean(1.0)[0]  # the learned goal, relative position (3,)
        self.cameras = dict(cameras) if cameras else None
        self.reference_views = {k: list(v) for k, v in (reference_views or {}).items()}
        self._reset()

    # ------------------------------------------------------------------ the loop
    def run(self) -> GuidanceResult:
        """Guide the robot until success is verified or ``max_steps`` steps have passed.

        Each control step is one command (or a hold) and one observation
        (:meth:`_observe`); every command is clipped to 0.9 of the safety limits' step
        length and rotation and passes :class:`~taskverify.control.safety.SafeRobot` first,
        and a refused command is a hold. Before the plan's end (k < 1) a step goes dk along
        the re-planned ProMP (:meth:`_step_along`, :meth:`_plan`); after it, attempts at the
        goal (:meth:`_end_attempt`). The loop gives up after ``max_steps`` steps, or after
        ``max_holds`` unusable observations in a row (the cameras have lost the task).

        Returns
        -------
        GuidanceResult
            ``SUCCESS`` when the estimator verified success, else ``FAILURE``.

        Raises
        ------
        InputError
            The controller was made without an estimator.
        """
        if self.estimator is None:
            raise InputError(None, "the closed loop needs an estimator", "estimator")
        self._reset()
        self._first_observation()
        plan = self._plan() if self.fresh else None
        while not self.verified and not self._given_up():
            if not self.fresh:
                action, res = self._hold()
            elif self.k < 1.0:
                action, res = self._step_along(plan)
            else:
                action, res = self._end_attempt()
            self._observe(action, res)
            if self.fresh:
                plan = self._plan()
        return self._finish(Status.SUCCESS if self.verified else Status.FAILURE)

    def run_open_loop(self) -> GuidanceResult:
        """Execute the plan from the goal prior alone, without looking (the baseline).

        The ProMP is conditioned on the relative position the robot *believes* it starts at
        (its tool pose against ``goal_prior``) and on the learned goal; the robot steps dk
        along it, then makes one straight attempt at the prior goal (lift, across, descend
        to ``press_m`` below). Nothing is observed, so nothing is verified: the status is
        ``UNKNOWN`` and only the world knows the outcome. With ``open_loop_search`` (an
        ablation, off by default) the straight attempt is followed by the closed loop's
        search by touch around the prior goal (:meth:`_search`), which stops where the
        object goes in: what the search achieves without the cameras.
        """
        if self.goal_prior is None:
            raise InputError(None, "the open loop needs the robot's goal prior", "goal_prior")
        self._reset()
        t0 = time.perf_counter()
        start = self.robot.end_effector_pose()
        self.start_rotation = Rotation.from_quat(start.quaternion)
        goal = Pose3D(self.goal_prior.position, self._goal_rotation().as_quat())
        goal_centre = self._centre(goal)
        rel0 = self._centre(start) - goal_centre + self.r_goal  # what it believes it sees
        plan = self.promp.condition(0.0, rel0, self.cfg.observation_variance).condition(
            1.0, self.r_goal, self.cfg.goal_variance
        )
        self.records.append(StepRecord(0, "start", str(Status.UNKNOWN), 0.0, "none", 0.0))
        k = 0.0
        while k < 1.0 - 1e-9 and self.step < self.cfg.max_steps:
            k = min(1.0, k + self.cfg.dk)
            centre = goal_centre - self.r_goal + plan.mean(k)[0]
            rot = self._rotation_at(k)
            res = self._command(self._tool_at(centre, rot))
            self._record_blind("plan", k, res)
        for _ in range(3):  # clipped steps may leave it short of the prior goal
            if self.step >= self.cfg.max_steps:
                break
            if (
                float(np.linalg.norm(self.robot.end_effector_pose().position - goal.position))
                < 1e-3
            ):
                break
            res = self._command(goal)
            self._record_blind("plan", 1.0, res)
            if res is not None and res.stopped_by_contact:
                break
        if self.step < self.cfg.max_steps:
            res = self._attempt(goal.position, 0.0)
            self._record_blind("settle", 1.0, res)
            if res is not None and res.stopped_by_contact:
                self.surface_z = float(res.pose.position[2])
        # the ablation: the same search by touch around the prior goal, no camera to verify
        while self.cfg.open_loop_search and not self.search_over and not self.entered:
            if self.step >= self.cfg.max_steps:
                break
            res = self._search(goal.position)
            self._record_blind("search", 1.0, res)
            self.records[-1].probes, self.probes = self.probes, 0
        self.goal_estimate = goal.position.copy()
        return self._finish(Status.UNKNOWN, t0)

    # ------------------------------------------------------------------ state
    def _reset(self) -> None:
        self.step = 0
        self.k = 0.0
        self.records: list[StepRecord] = []
        self.seen = self.promp  # the ProMP conditioned on every accepted observation
        self.goal_samples: deque[np.ndarray] = deque(maxlen=max(1, self.cfg.goal_window))
        self.rel: np.ndarray | None = None  # the last accepted observation
        self.observed: list[tuple[float, np.ndarray]] = []  # accepted (phase, relative)
        self.offset = np.zeros(3)  # added to observations for planning (_set_offset)
        self.tool_at_rel: Pose3D | None = None  # the tool pose when it was seen
        self.rejections = 0
        self.blind = 0  # observations in a row without a usable relative position
        self.fresh = False
        self.verified = False
        self.end_attempts = 0
        self.surface_z: float | None = None  # height where an end descent touched, metres
        self.search_points: np.ndarray | None = None  # the probes' (x, y), in order
        self.search_next = 0  # the next probe of the search by touch
        self.search_over = self.cfg.search_radius_m <= 0
        self.entered = 0  # observations since a probe went in without verified success
        self.probes = 0
        use = self.cameras and self.cfg.object_source == "robot" and self.cfg.recalibrate_px > 0
        self.check = CameraCheck(self.cameras, gate_px=self.cfg.recalibrate_px) if use else None
        self.registered = False  # the first view was registered against reference_views
        self.target_boxes: dict[str, list[np.ndarray]] = {}  # target_point = "box"
        self.confirmations = 0
        self.goal_estimate: np.ndarray | None = None
        self.start_rotation: Rotation | None = None
        self._goal_rot: Rotation | None = None
        self.last_command: list[float] | None = None
        self._t0 = self._step_t0 = time.perf_counter()

    # ------------------------------------------------------------------ observing
    def _assess(self) -> TaskStatus:
        """Grab one frame per camera and ask the estimator; refuse an answer that is not a
        :class:`~taskverify.types.TaskStatus` (TypeError), whose constructor is what
        guarantees the numbers the loop reads (finite, of the right shapes, in range)."""
        frames = self.frames()
        if self.check is not None and self.reference_views and not self.registered:
            # The first view: is a camera turned from its calibration? (CameraCheck.register)
            self.check.register(frames, self.reference_views)
            self.registered = True
        status = self.estimator.assess(frames, task=self.task)
        if not isinstance(status, TaskStatus):
            raise TypeError(
                f"{type(self.estimator).__name__}.assess returned {type(status).__name__}, "
                "not a taskverify.types.TaskStatus"
            )
        return status

    def _first_observation(self) -> None:
        """Observe until the object and target are seen (holding in place); k = 0 there."""
        self._begin_step(count=False)
        self.start_rotation = Rotation.from_quat(self.robot.end_effector_pose().quaternion)
        self._observe("observe", None)
        while not self.fresh and not self.verified and not self._given_up():
            self._observe(*self._hold())

    def _given_up(self) -> bool:
        """``max_steps`` steps, or ``max_holds`` observations in a row it could not use."""
        return self.step >= self.cfg.max_steps or self.blind >= self.cfg.max_holds

    def _observe(self, action: str, res: MoveResult | None) -> None:
        """Observe after a step: verify success, gate the observation, update the phase.

        Sets ``verified`` and ``fresh`` (a new observation was accepted since the last
        move) and appends the step's :class:`StepRecord`.

        * **Where the object is** (``object_source``). ``"vision"`` (the paper's): the
          estimator's relative position, object and target both from the cameras, so a
          camera's calibration error shifts both alike and largely cancels. ``"robot"``: the
          object's centre as the arm knows it (its joints and the grasp, ``centre_in_tool``)
          minus the target's position from the cameras: exact where the cameras'
          calibration is, and blind to the estimator's error on the held object, which the
          gripper partly hides (``docs/guide-your-arm.md``). An ``unknown`` status whose
          target is placed is then usable (:func:`relative_of`). The target is placed by
          the camera check's corrected cameras where one is corrected
          (:class:`~taskverify.control.recalibration.CameraCheck`), from the detector's
          target boxes with ``target_point = "box"`` (:meth:`_box_centres`), and, where
          one camera sees it, on that camera's ray at the height the prior implies
          (``one_camera_target``, :meth:`_target_at_prior_height`).
        * **Success claims.** A claim ends the loop after ``success_confirmations`` in a
          row, unless it is made before phase ``min_success_phase`` or with the arm far from
          its own goal estimate (:meth:`_far_claim`): the success class may take an object
          hovering over its target for the finished task, so such a claim is used as an
          in-progress observation and the plan goes on. A claim right after a probe of the
          search went in is believed wherever the goal estimate is: the robot felt the
          object go below the surface, which a hovering object cannot.
        * **Bad observations.** ``unknown``, a missing or non-finite relative position, or
          one that jumps more than ``jump_gate_m`` from what the robot's own motion
          predicts: the robot holds and observes again; after ``max_rejections``
          consecutive jumps the new value is accepted and the earlier observations are
          forgotten. It never moves on a guess.
        * **Phase.** An accepted observation's phase is where it lies on the current plan
          (:meth:`_phase_of`); the estimator's own ``phase``, measured on the unconditioned
          demonstrations, is not used. A move along the plan stopped by contact ends the
          approach (k = 1: the object sits on the target).
        """
        status = self._assess()
        claimed = status.status == Status.SUCCESS
        # A success claimed before the plan has brought the object to its goal, or while the
        # arm is still far from where it believes the goal is, is not believed (the hovering
        # object looks much like the finished task); its poses, if any, are used as an
        # in-progress observation.
        # A claim right after a probe of the search went in is believed at any distance: the
        # robot felt the object go below the surface, which a hovering object cannot.
        far = not self.entered and self._far_claim(status)
        early = claimed and (self.k < self.cfg.min_success_phase or far)
        ok = claimed and not early
        self.confirmations = self.confirmations + 1 if ok else 0
        self.verified = self.confirmations >= max(1, self.cfg.success_confirmations)
        held = (
            self._centre(self.robot.end_effector_pose())
            if self.cfg.object_source == "robot"
            else None
        )
        target = None
        tpose = status.target_pose
        boxes = held is not None and self.cfg.target_point == "box" and bool(self.cameras)
        if boxes:
            tpose = self._box_centres(status, tpose)
        if self.check is not None and held is not None:
            # On the approach only; a claim not believed carries the object's poses too.
            if self.k < 1.0 and (early or status.status == Status.IN_PROGRESS):
                self.check.add(held, status.object_pose)
            target = self.check.target_position(tpose)  # None while no camera is corrected
        if boxes and (self.check is None or not self.check.corrected):
            target = triangulated_target(self.cameras, {}, tpose)
        if held is not None and target is None and self.cfg.one_camera_target:
            if boxes or status.target_position is None:
                target = self._target_at_prior_height(tpose)
        rel = relative_of(status, success_too=early, held=held, target=target)
        # An early claim without poses is no reason to stop: the plan stands (the robot
        # moves on along the plan it already has, from earlier observations).
        self.blind = (
            0 if (rel is not None or ok or (early and self.rel is not None)) else (self.blind + 1)
        )
        self.fresh = False
        if action == "plan" and res is not None and res.stopped_by_contact and self.rel is not None:
            self.k = 1.0  # it sits on the target: the approach is over, whatever is seen
        anchor = self.rel is None  # the first usable observation: k = 0 there
        if rel is not None and not anchor:
            tool = self.robot.end_effector_pose()
            predicted = self.rel + self._centre(tool) - self._centre(self.tool_at_rel)
            if np.linalg.norm(rel - predicted) > self.cfg.jump_gate_m:
                self.rejections += 1
                if self.rejections < self.cfg.max_rejections:
                    self.records.append(self._record(action, status, rel, res, "jump"))
                    return
                # it keeps seeing something else: believe it, forget the past observations
                self.seen = self.promp
                self.goal_samples.clear()
                self.observed.clear()
                self.offset = np.zeros(3)
                anchor = True
        if rel is not None:
            self.rejections = 0
            if not anchor and self.k < 1.0:
                self.k = self._phase_of(rel)
            self._accept(rel, self.k)
        if early and rel is None and self.rel is not None:
            self.fresh = True  # nothing new to learn, nothing wrong either: go on
        seen = "used" if rel is not None else ("success" if ok else "unusable")
        if early and rel is None:
            seen = "early_success"
        self.records.append(self._record(action, status, rel, res, seen))

    def _box_centres(self, status: TaskStatus, regressed=None) -> dict[str, Any]:
        """``target_point = "box"``: the target's image position per camera from the
        detector's best target box (its centre), remembered over the trial (median): the
        target rests, and the arm hides it near the end. Camera -> object with ``x``, ``y``
        (pixels). The default, as the box centres place the resting target better than the
        regressed poses (``docs/guide-your-arm.md``).

        A camera that has never had a target box keeps its ``regressed`` pose (the status's
        ``target_pose``), so an estimator without detections is steered as with
        ``"regression"``."""
        for cam, dets in status.detections.items():
            centre = _best_target_centre(dets)
            if centre is not None and cam in self.cameras:
                self.target_boxes.setdefault(cam, []).append(centre)
        out = {
            cam: pose
            for cam, pose in dict(regressed or {}).items()
            if cam not in self.target_boxes and image_xy(pose) is not None
        }
        for cam, seen in self.target_boxes.items():
            x, y = np.median(seen, axis=0)
            out[cam] = SimpleNamespace(x=float(x), y=float(y))
        return out

    def _target_at_prior_height(self, target_pose) -> np.ndarray | None:
        """The target's centre (3,) from the cameras that see it when too few do to
        triangulate it: each one's ray through the target's pixel meets the height the prior
        implies for the target's centre (its goal's object centre less the learned goal's
        height), and the points are averaged. None without cameras, a prior or a finite
        image pose. The target rests on the table: its height is what the calibration knows
        best, and a single view then places it across the table."""
        if not self.cameras or self.goal_prior is None or not target_pose:
            return None
        goal = Pose3D(self.goal_prior.position, self._goal_rotation().as_quat())
        height = float(self._centre(goal)[2] - self.r_goal[2])
        corrected = self.check.corrected if self.check is not None else {}
        points = []
        for name, pose in dict(target_pose).items():
            cam = corrected.get(name) or self.cameras.get(name)
            uv = image_xy(pose)
            if cam is None or uv is None:
                continue
            p = cam.point_at_height(uv[None], height)[0]
            if np.all(np.isfinite(p)):
                points.append(p)
        return np.mean(points, axis=0) if points else None

    def _far_claim(self, status) -> bool:
        """Whether a success claim comes with the arm away from its goal.

        The arm is farther than ``success_gate_m`` from where it believes the goal is, or
        higher than ``success_gate_above_m`` above it: its goal estimate, or before it has
        seen anything its prior (False without either, or with the check off). The height
        gate holds back claims for an object held just above its target: the prior knows
        the goal's height better than the cameras do.

        The robot's own position against its own goal estimate, not the claim's relative
        position against the learned goal: the estimator and the learned goal may place the
        object's centre differently (the extracted insertion goal sits above the true
        centre, where only the peg's top is seen), and a true success must not be doubted
        for that."""
        gate = self.cfg.success_gate_m
        if gate <= 0:
            return False
        if self.goal_samples:
            goal = self._goal_pose().position
        elif self.goal_prior is not None:  # nothing seen yet: the calibration's goal
            goal = self.goal_prior.position
        else:
            return False
        tool = self.robot.end_effector_pose().position
        above = self.cfg.success_gate_above_m
        high = above > 0 and tool[2] - goal[2] > above
        return bool(np.linalg.norm(tool - goal) > gate or high)

    def _accept(self, rel: np.ndarray, phase: float) -> None:
        tool = self.robot.end_effector_pose()
        self.rel, self.tool_at_rel = rel, tool
        self.observed.append((float(phase), np.asarray(rel, float).copy()))
        self.seen = self.seen.condition(phase, rel + self.offset, self.cfg.observation_variance)
        self.goal_samples.append(
            self._centre(tool)
            + (self.r_goal - rel)
            - self._goal_rotation().apply(self.centre_in_tool)
        )
        self.fresh = True

    def _phase_of(self, rel: np.ndarray) -> float:
        """The phase of ``rel`` on the current plan (:meth:`ProMP.estimate_phase`), searched
        between the last phase and two steps beyond it; it never decreases, and snaps to 1
        at the end."""
        plan = self._plan()
        hi = min(1.0, self.k + 2.0 * self.cfg.dk)
        grid = np.linspace(self.k, hi, 41) if hi > self.k else np.array([self.k])
        k = plan.estimate_phase(rel + self.offset, grid=grid, cov=self.cfg.observation_variance)
        k = max(self.k, float(k))
        return 1.0 if k > 1.0 - 1e-6 else k

    # ------------------------------------------------------------------ planning
    def _plan(self) -> ProMP:
        """The ProMP conditioned on every accepted observation and on the current goal.

        Conditioning is exact and order-free, so the observations accumulate in ``seen``
        (each at its phase, variance ``observation_variance``) and the goal, which changes
        as the estimate improves, is added last (``goal_variance``).
        """
        goal = self._goal_pose()  # first: it may move the offset (and rebuild ``seen``)
        rel = self.rel + self.offset
        goal_rel = rel + self._centre(goal) - self._centre(self.tool_at_rel)
        return self.seen.condition(1.0, goal_rel, self.cfg.goal_variance)

    def _goal_rotation(self) -> Rotation:
        """The orientation the tool ends in: the prior's, else the start's.

        For an object symmetric about its own axis (``yaw_symmetry``) whose axis is vertical
        at the goal (a peg), the equivalent turn that leaves the arm's joints the most room
        at the goal (:meth:`_roomiest`, :func:`symmetric_turns`). The tool turns from the
        start's orientation to this one by phase ``align_phase`` (:meth:`_rotation_at`)."""
        start = self.start_rotation or Rotation.identity()
        if self.goal_prior is None:
            return start
        if self._goal_rot is None:
            goal = Rotation.from_quat(self.goal_prior.quaternion)
            vertical = abs(goal.apply([0.0, 0.0, 1.0])[2]) > 0.9
            turns = symmetric_turns(goal, start, self.yaw_symmetry if vertical else 1)
            self._goal_rot = self._roomiest(turns) if len(turns) > 1 else turns[0]
        return self._goal_rot

    def _roomiest(self, turns: list[Rotation]) -> Rotation:
        """Of equivalent goal orientations (nearest first), the one whose IK preview at the
        prior goal position keeps the joints furthest inside their limits (to 0.05 rad)."""
        robot = self.robot.robot
        lo, hi = (np.asarray(a, float) for a in robot.joint_limits())
        best, best_room = turns[0], -np.inf
        for rot in turns:
            q = robot.preview_ik(Pose3D(self.goal_prior.position, rot.as_quat()))
            room = -np.inf if q is None else float(np.min(np.minimum(q - lo, hi - q)))
            if np.floor(room / 0.05) > np.floor(best_room / 0.05):  # clearly roomier
                best, best_room = rot, room
        return best

    def _goal_pose(self) -> Pose3D:
        """The goal tool pose: the cameras' goal fused with the prior's, per axis.

        Each accepted observation ``i`` gives a visual estimate of the goal tool position,
        ``g_i = c(tool_i) + (r_goal - r_i) - R_goal c_tool``: where the tool must go so that
        the observed relative position ``r_i`` becomes the learned goal ``r_goal`` (the
        ProMP's mean at k = 1). The mean of the last ``goal_window`` of them, with
        covariance ``diag(goal_std_m^2 + vision_std_m^2 / n)``, is fused with the prior
        (covariance ``diag(prior_std_m^2)``, :func:`fuse_goal`). ``goal_std_m`` is how far
        the learned goal may be from this instance's: small across the table (the object is
        centred on its target), larger in height (instances differ in size). So the cameras
        decide across the table and the prior, whose calibration error is mostly
        horizontal, decides the height. A visual goal more than ``vision_gate_sigma`` prior
        spreads away across the table is set aside for the prior (the calibration is off by
        millimetres, a misplaced target by centimetres), and the observations are shifted by
        as much for planning (:meth:`_set_offset`). The ProMP's own spread at k = 1 is not
        used: with a handful of extracted demonstrations it measures the extraction's noise
        more than the task.

        Returns
        -------
        Pose3D
            Position (3,) metres, world frame; also kept in ``goal_estimate``.
        """
        samples = np.stack(self.goal_samples)
        visual = samples.mean(axis=0)
        if self.goal_prior is None:
            pos = visual
        else:
            goal_var = np.asarray(self.cfg.goal_std_m, float) ** 2
            vis_cov = np.diag(goal_var + self.cfg.vision_std_m**2 / len(samples))
            prior_std = np.asarray(self.cfg.prior_std_m, float)
            prior_cov = np.diag(prior_std**2)
            d = (visual - self.goal_prior.position)[:2] / prior_std[:2]
            gate = self.cfg.vision_gate_sigma
            if gate > 0 and float(np.hypot(*d)) > gate:
                pos = self.goal_prior.position.copy()  # the cameras are off, not the prior
                self._set_offset(visual - pos)
            else:
                pos = fuse_goal(self.goal_prior.position, prior_cov, visual, vis_cov)
                self._set_offset(np.zeros(3))
        self.goal_estimate = pos
        return Pose3D(pos, self._goal_rotation().as_quat())

    def _set_offset(self, offset: np.ndarray) -> None:
        """Plan with the observations shifted by ``offset``: where the visual goal is set
        aside, the cameras' target is taken to be off by as much as their goal, so that the
        plan, in the frame of the demonstrations, ends at the learned goal: conditioned on
        unshifted observations and a goal far from them, the plan swings out of its way.
        ``seen`` is conditioned anew when the shift moves by over 1 mm."""
        offset = np.asarray(offset, float)
        if np.linalg.norm(offset - self.offset) <= 1e-3:
            return
        self.offset = offset
        seen = self.promp
        for phase, rel in self.observed:
            seen = seen.condition(phase, rel + offset, self.cfg.observation_variance)
        self.seen = seen

    def _rotation_at(self, k: float) -> Rotation:
        s = 1.0 if self.cfg.align_phase <= 0 else min(1.0, k / self.cfg.align_phase)
        pair = Rotation.from_quat(
            np.stack([self.start_rotation.as_quat(), self._goal_rotation().as_quat()])
        )
        return Slerp([0.0, 1.0], pair)([s])[0]

    def _centre(self, tool: Pose3D) -> np.ndarray:
        """The object's centre (3,) metres when the tool is at ``tool``."""
        return tool.position + Rotation.from_quat(tool.quaternion).apply(self.centre_in_tool)

    def _tool_at(self, centre: np.ndarray, rot: Rotation) -> Pose3D:
        """The tool pose that puts the object's centre at ``centre`` with orientation ``rot``."""
        return Pose3D(centre - rot.apply(self.centre_in_tool), rot.as_quat())

    # ------------------------------------------------------------------ acting
    def _step_along(self, plan: ProMP) -> tuple[str, MoveResult | None]:
        """Step dk along the plan: current tool + (desired - observed) relative position."""
        self._begin_step()
        k_next = min(1.0, self.k + self.cfg.dk)
        desired = plan.mean(k_next)[0]
        tool = self.robot.end_effector_pose()
        centre = self._centre(tool) + (desired - (self.rel + self.offset))
        return "plan", self._command(self._tool_at(centre, self._rotation_at(k_next)))

    def _hold(self) -> tuple[str, None]:
        """No usable observation since the last move: stay, and look again."""
        self._begin_step()
        return "hold", None

    def _end_attempt(self) -> tuple[str, MoveResult | None]:
        """One attempt at the goal, after the plan's end (k = 1) without verified success.

        First ``settle_attempts`` straight attempts at the goal estimate (:meth:`_attempt`),
        then a search by touch around it (:meth:`_search`), then random attempts: offset
        uniformly within a disc of radius ``random_motion_m`` and turned by up to
        ``random_yaw_rad`` about the vertical. An object that went in and waits for its
        success to be verified is held, never pulled out. The paper's random motions are
        +-0.1 mm; here the goal is known less well than a hole's clearance, hence the search
        (``docs/guide-your-arm.md``). The search is what a real arm does with its joint
        readings (or a wrist force sensor) when vision brings it near but not into a hole;
        only the cameras' verified success ends the trial. A search is one step, however
        many probes it makes.
        """
        self._begin_step()
        goal = self._goal_pose().position
        n = self.end_attempts
        self.end_attempts += 1
        if n < self.cfg.settle_attempts:
            res = self._attempt(goal, 0.0)
            if res is not None and res.stopped_by_contact:
                self.surface_z = float(res.pose.position[2])
            return "settle", res
        if self.entered:  # in, not verified yet: stay and look again, never pull it out
            return "hold", None
        if not self.search_over:
            return "search", self._search(goal)
        r = self.cfg.random_motion_m * math.sqrt(self.rng.uniform())
        a = self.rng.uniform(-math.pi, math.pi)
        offset = np.array([r * math.cos(a), r * math.sin(a), 0.0])
        yaw = self.rng.uniform(-1.0, 1.0) * self.cfg.random_yaw_rad
        return "random", self._attempt(goal + offset, yaw)

    def _search(self, goal: np.ndarray) -> MoveResult | None:
        """Touch around the goal estimate until the object goes in: a search by touch.

        Each probe lifts the tool ``search_lift_m`` above the surface the end descents
        touched, moves across to the next offset of :func:`search_offsets` around the goal
        estimate of the search's first step (turned by each of ``search_yaws_rad`` in turn,
        unless the object is round), and descends ``2 search_drop_m`` below the surface.
        Contact stops a probe that meets the surface; one that gets ``search_drop_m`` below
        it without contact has gone in, so the tool continues down to ``press_m`` below the
        goal (stopped more than ``SEARCH_JAM_M`` above the goal estimate, whose height the
        prior knows to a few mm, it has jammed; free to move ``SEARCH_WIGGLE_M`` across, it
        went down beside the target, not into it: in both cases out, and on to the next
        probe) and the loop observes: only the cameras' verified success ends the trial. The
        grid around the goal estimate done, one around the prior's goal follows where the
        first did not reach (``search_prior_radius_m``, :meth:`_search_points`). While
        the object is in and success is not verified, the tool stays and the loop looks
        again until ``max_steps``: it never pulls out an object it felt go in (a search that
        went on would lift inserted pegs back out). The robot's own joint readings tell it
        where the tool is; nothing here looks at the cameras. When the grid is done, or no
        surface was touched, the end goes on with random attempts. The grid's spacing and
        turns are as fine as the contact model needs to let a peg in (a peg farther off its
        hole's axis jams on the rim; ``docs/guide-your-arm.md``).

        Returns
        -------
        MoveResult or None
            The last move's result (None when a command was refused); ``probes`` counts
            the probes made.
        """
        cfg = self.cfg
        self.entered = 0
        tool = self.robot.end_effector_pose()
        if self.surface_z is None:  # find the surface below the tool first
            down = Pose3D(tool.position - np.array([0.0, 0.0, 0.02]), tool.quaternion)
            res = self._command(down)
            if res is None or not res.stopped_by_contact:
                self.search_over = True
                return res
            self.surface_z = float(res.pose.position[2])
        if self.search_points is None:
            self.search_points = self._search_points(goal)
        yaws = (0.0,) if self.yaw_symmetry == 0 else tuple(cfg.search_yaws_rad) or (0.0,)
        total = len(self.search_points) * len(yaws)
        res = None
        count = 0
        while self.search_next < total:
            i, j = divmod(self.search_next, len(yaws))
            self.search_next += 1
            count += 1
            xy = self.search_points[i]
            rot = Rotation.from_rotvec([0.0, 0.0, yaws[j]]) * self._goal_rotation()
            q = rot.as_quat()
            z = self.surface_z
            now = self.robot.end_effector_pose().position
            poses = (
                Pose3D(np.array([now[0], now[1], max(now[2], z + cfg.search_lift_m)]), q),
                Pose3D(np.array([xy[0], xy[1], z + cfg.search_lift_m]), q),
                Pose3D(np.array([xy[0], xy[1], z - 2.0 * cfg.search_drop_m]), q),
            )
            for pose in poses:
                res = self._command(pose)
                if res is None or res.stopped_by_contact:
                    break
            if res is None or pose is not poses[-1]:
                continue  # refused, or stopped on the way across: the next probe
            if res.pose.position[2] < z - cfg.search_drop_m:  # it went in: all the way down
                entry = res.pose.position[2]
                bottom = min(goal[2], entry) - cfg.press_m
                deeper = self._command(Pose3D(np.array([xy[0], xy[1], bottom]), q))
                res = deeper if deeper is not None else res
                jammed = res.stopped_by_contact and res.pose.position[2] > goal[2] + SEARCH_JAM_M
                if jammed or not self._held_in(res.pose):
                    # jammed part-way, far above where the goal should be, or free to move
                    # across (it went down beside the target, not into it): out, and go on
                    out = Pose3D(np.array([xy[0], xy[1], z + cfg.search_lift_m]), q)
                    res = self._command(Pose3D(np.array([xy[0], xy[1], entry]), q))
                    res = self._command(out) if res is not None else None
                    continue
                self.entered = 1
                break
        else:
            self.search_over = True
        self.probes = count
        return res

    def _search_points(self, goal: np.ndarray) -> np.ndarray:
        """The probes' (x, y): the grid around the goal estimate, then one of radius
        ``search_prior_radius_m`` around the prior's goal where the first did not reach (the
        cameras may have placed the target wrong, or the calibration may be off: the two
        hypotheses in turn; the prior's radius covers its calibration error, 2 of its
        ``prior_std_m``)."""
        cfg = self.cfg
        first = np.asarray(goal[:2], float) + search_offsets(
            cfg.search_radius_m, cfg.search_pitch_m
        )
        if cfg.search_prior_radius_m <= 0 or self.goal_prior is None:
            return first
        offsets = search_offsets(cfg.search_prior_radius_m, cfg.search_pitch_m)
        prior = np.asarray(self.goal_prior.position[:2], float) + offsets
        reached = np.linalg.norm(prior - np.asarray(goal[:2], float), axis=1)
        return np.concatenate([first, prior[reached > cfg.search_radius_m]])

    def _held_in(self, at: Pose3D) -> bool:
        """Whether the object, down at ``at``, is held across: a move of ``SEARCH_WIGGLE_M``
        along +x and along +y (each undone) is stopped by contact both times, as in a hole
        with less clearance than that; beside the target at least one of them is free."""
        for axis in (0, 1):
            step = np.zeros(3)
            step[axis] = SEARCH_WIGGLE_M
            res = self._command(Pose3D(at.position + step, at.quaternion))
            back = self._command(at)
            if res is None or back is None or not res.stopped_by_contact:
                return False
        return True

    def _attempt(self, position: np.ndarray, yaw: float) -> MoveResult | None:
        """Lift by ``lift_m``, move across to ``position`` (turned by ``yaw`` about the
        vertical), descend to ``press_m`` below it. Returns the last move's result (None if
        a command was refused).

        The lift is needed because the kinematic contact model stops a jammed peg instead of
        letting it slide into the hole."""
        rot = Rotation.from_rotvec([0.0, 0.0, yaw]) * self._goal_rotation()
        q = rot.as_quat()
        now = self.robot.end_effector_pose()
        up = Pose3D(now.position + np.array([0.0, 0.0, self.cfg.lift_m]), now.quaternion)
        high = max(up.position[2], position[2])
        across = Pose3D(np.array([position[0], position[1], high]), q)
        down = Pose3D(position - np.array([0.0, 0.0, self.cfg.press_m]), q)
        res = None
        for pose in (up, across, down):
            res = self._command(pose)
            if res is None:
                return None
        return res

    def _command(self, pose: Pose3D) -> MoveResult | None:
        """Send one command (clipped to 0.9 of the safety limits); None if refused."""
        lim = self.robot.limits
        now = self.robot.end_effector_pose()
        pose = clip_step(now, pose, 0.9 * lim.max_step_m, 0.9 * lim.max_rotation_rad)
        self.last_command = pose.position.tolist()
        try:
            return self.robot.move_to(pose)
        except SafetyError:
            return None

    def _begin_step(self, count: bool = True) -> None:
        self.step += int(count)
        self._step_t0 = time.perf_counter()
        self.last_command = None

    # ------------------------------------------------------------------ results
    def _record(
        self, action, status: TaskStatus, rel, res: MoveResult | None, seen: str
    ) -> StepRecord:
        moved = action in ("plan", "settle", "random") or (action == "search" and self.probes)
        probes, self.probes = (self.probes, 0) if action == "search" else (0, self.probes)
        return StepRecord(
            step=self.step,
            action="refused" if moved and res is None else action,
            status=str(status.status),
            confidence=float(status.confidence),
            observation=seen,
            phase=None if self.rel is None else float(self.k),
            command=self.last_command,
            move=None if res is None else res.reason,
            relative_position=None if rel is None else [float(v) for v in rel],
            seconds=time.perf_counter() - self._step_t0,
            plan=None if self.rel is None else self._plan().mean(PLAN_PHASES).round(5).tolist(),
            probes=probes,
        )

    def _record_blind(self, action: str, k: float, res: MoveResult | None) -> None:
        self.step += 1
        self.records.append(
            StepRecord(
                self.step,
                action if res is not None else "refused",
                str(Status.UNKNOWN),
                0.0,
                "none",
                k,
                self.last_command,
                None if res is None else res.reason,
            )
        )

    def _finish(self, status: Status, t0: float | None = None) -> GuidanceResult:
        return GuidanceResult(
            status=status,
            steps=self.step,
            records=self.records,
            safety=self.robot.counts(),
            goal_estimate=None
            if self.goal_estimate is None
            else np.asarray(self.goal_estimate).tolist(),
            seconds=time.perf_counter() - (self._t0 if t0 is None else t0),
            cameras={}
            if self.check is None
            else {
                "turn_deg": {c: round(math.degrees(v), 3) for c, v in self.check.turns.items()},
                "shift_px": {c: round(v, 2) for c, v in self.check.shifts.items()},
                "corrected": sorted(self.check.corrected),
                "registered": dict(self.check.registered),
            },
        )
