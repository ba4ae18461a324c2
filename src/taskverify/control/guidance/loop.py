"""The guidance loop of the paper (II-B, III-C): observe, estimate the status, decide, move.

:meth:`GuidanceController.run` reads as the paper's loop::

    status = observe()                            # both cameras -> the estimator
    plan   = ProMP | start (k = 0) | goal (k = 1)  # object relative to target
    until success is verified or N steps:
        if k < 1:  step dk along the plan through inverse kinematics
        else:      attempts near the goal (settle, a search by touch, random motions)
        status = observe();  k = phase on the plan;  plan = plan | (k, observed)

The ProMP models the position of the object's centre relative to the target's centre (world
frame, metres), as the estimator's ``relative_position`` measures it. A step commands the
tool pose ``current + (desired relative position - observed relative position)``: the
observation closes the loop, so the robot need not know where the target is. What the
cameras cannot tell, the robot takes from its own prior of the goal tool pose
(``goal_prior``, off by the calibration error): the tool's orientation, and, weighed against
the cameras per axis, the goal position (:class:`~.goal.GoalFusion`).

The controller composes injected parts, each built from the settings when none is given:
the claim gate (:class:`~.claims.ClaimGate`), goal fusion (:class:`~.goal.GoalFusion`), the
planner (:class:`~.plan.Planner`), the target's placement and memory
(:class:`~.target.TargetLocator`), the search by touch (:class:`~.search.TouchSearch`) and
the step records (:class:`~.records.StepRecorder`). A trial's state is one
:class:`~.state.TrialState`, handed to every part. How the loop departs from the paper
(where the held object is seen from, doubted success claims, a search by touch before the
random motions) and how to connect an arm: ``docs/guide-your-arm.md``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from functools import partial
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.config import GuideConfig
from taskverify.control.guidance.arm import Arm
from taskverify.control.guidance.claims import Claim, ClaimGate
from taskverify.control.guidance.goal import GoalFusion
from taskverify.control.guidance.plan import Planner
from taskverify.control.guidance.records import GuidanceResult, StepRecord, StepRecorder
from taskverify.control.guidance.search import TouchSearch
from taskverify.control.guidance.state import TrialState
from taskverify.control.guidance.target import TargetLocator, relative_of
from taskverify.control.safety import SafeRobot, SafetyLimits
from taskverify.errors import InputError
from taskverify.motion import ProMP
from taskverify.types import Pose3D, Status, TaskStatus
from taskverify.world.protocols import Estimator, MoveResult, Robot, missing_members

OBJECT_SOURCES = ("vision", "robot")  # where the held object's position comes from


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
        (:func:`~.goal.symmetric_turns`) whose inverse-kinematics preview at the prior goal
        leaves the joints the most room, the nearest to the start among equals: moving
        across the table turns the base joint, and the wrist must not run out of range on
        the way.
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
    claims : ClaimGate, optional
        When a success claim is believed. Default: ``ClaimGate(cfg)``.
    goal : GoalFusion, optional
        The goal tool pose. Default: ``GoalFusion(cfg, goal_prior, yaw_symmetry)``.
    planner : Planner, optional
        The ProMP's conditioning and the jump gate. Default: ``Planner(cfg)``.
    target : TargetLocator, optional
        Where the target is (``object_source = "robot"``). Default:
        ``TargetLocator(cfg, cameras, reference_views)``.
    search : TouchSearch, optional
        The attempts after the plan's end. Default: ``TouchSearch(cfg, yaw_symmetry, rng)``.
    recorder : StepRecorder, optional
        The step records and the result. Default: ``StepRecorder()``.

    Attributes
    ----------
    state : TrialState or None
        The last trial's state (None before the first).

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
        claims: ClaimGate | None = None,
        goal: GoalFusion | None = None,
        planner: Planner | None = None,
        target: TargetLocator | None = None,
        search: TouchSearch | None = None,
        recorder: StepRecorder | None = None,
    ):
        self.cfg = cfg = cfg or GuideConfig()
        check_guide_config(cfg, limits=limits is None)
        if promp.n_dims != 3 or not promp.is_fitted:
            raise InputError(None, f"needs a fitted 3-D ProMP, got {promp!r}", "promp")
        if estimator is not None and not isinstance(estimator, Estimator):
            raise TypeError(
                f"{type(estimator).__name__} is not a taskverify.world.protocols.Estimator: "
                f"it lacks {', '.join(missing_members(estimator, Estimator))}"
            )
        limits = limits or SafetyLimits.from_config(cfg)
        self.robot = robot if isinstance(robot, SafeRobot) else SafeRobot(robot, limits)
        self.arm = Arm(self.robot, centre_in_tool)
        self.estimator = estimator
        self.promp = promp
        self.frames = frames
        self.task = task
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.claims = ClaimGate(cfg) if claims is None else claims
        self.goal = GoalFusion(cfg, goal_prior, yaw_symmetry) if goal is None else goal
        self.planner = Planner(cfg) if planner is None else planner
        self.target = TargetLocator(cfg, cameras, reference_views) if target is None else target
        self.search = TouchSearch(cfg, yaw_symmetry, self.rng) if search is None else search
        self.recorder = StepRecorder() if recorder is None else recorder
        self.state: TrialState | None = None

    # ------------------------------------------------------------------ the loop
    def run(self) -> GuidanceResult:
        """Guide the robot until success is verified or ``max_steps`` steps have passed.

        Each control step is one command (or a hold), then one observation: the cameras'
        frames, the estimator's status and what the loop makes of it (:meth:`_observe`);
        every command is clipped to 0.9 of the safety limits' step length and rotation and
        passes :class:`~taskverify.control.safety.SafeRobot` first, and a refused command
        is a hold. Before the plan's end (k < 1) a step goes dk along the re-planned ProMP
        (:meth:`_step_along`, :meth:`_plan`); after it, attempts at the goal
        (:meth:`.search.TouchSearch.end_attempt`). The loop gives up after ``max_steps``
        steps, or after ``max_holds`` unusable observations in a row (the cameras have lost
        the task).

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
        state = self._start_trial()
        plan = self._first_observation(state)
        while not state.verified and not self._given_up(state):
            action, res = self._move(state, plan)  # decide and move
            self._observe(state, action, res)  # observe, estimate the status, gate it
            if state.fresh:
                plan = self._plan(state)  # re-plan on what was seen
        outcome = Status.SUCCESS if state.verified else Status.FAILURE
        return self.recorder.result(state, outcome, self.robot.counts())

    def run_open_loop(self) -> GuidanceResult:
        """Execute the plan from the goal prior alone, without looking (the baseline).

        The ProMP is conditioned on the relative position the robot *believes* it starts at
        (its tool pose against ``goal_prior``) and on the learned goal; the robot steps dk
        along it, then makes one straight attempt at the prior goal (lift, across, descend
        to ``press_m`` below). Nothing is observed, so nothing is verified: the status is
        ``UNKNOWN`` and only the world knows the outcome. With ``open_loop_search`` (an
        ablation, off by default) the straight attempt is followed by the closed loop's
        search by touch around the prior goal (:meth:`.search.TouchSearch.search`), which
        stops where the object goes in: what the search achieves without the cameras.
        """
        if self.goal.prior is None:
            raise InputError(None, "the open loop needs the robot's goal prior", "goal_prior")
        cfg, arm = self.cfg, self.arm
        state = self._start_trial()
        t0 = time.perf_counter()
        start = arm.pose()
        state.start_rotation = Rotation.from_quat(start.quaternion)
        goal = self.goal.prior_pose(state, arm)
        goal_centre = arm.centre(goal)
        rel0 = arm.centre(start) - goal_centre + state.r_goal  # what it believes it sees
        plan = self.promp.condition(0.0, rel0, cfg.observation_variance).condition(
            1.0, state.r_goal, cfg.goal_variance
        )
        state.records.append(StepRecord(0, "start", str(Status.UNKNOWN), 0.0, "none", 0.0))
        k = 0.0
        while k < 1.0 - 1e-9 and state.step < cfg.max_steps:
            k = min(1.0, k + cfg.dk)
            centre = goal_centre - state.r_goal + plan.mean(k)[0]
            rot = self.goal.rotation_at(state, arm, k)
            res = arm.command(state, arm.tool_at(centre, rot))
            self.recorder.blind(state, "plan", k, res)
        for _ in range(3):  # clipped steps may leave it short of the prior goal
            if state.step >= cfg.max_steps:
                break
            if float(np.linalg.norm(arm.pose().position - goal.position)) < 1e-3:
                break
            res = arm.command(state, goal)
            self.recorder.blind(state, "plan", 1.0, res)
            if res is not None and res.stopped_by_contact:
                break
        if state.step < cfg.max_steps:
            res = self.search.attempt(state, arm, self.goal, goal.position, 0.0)
            self.recorder.blind(state, "settle", 1.0, res)
            if res is not None and res.stopped_by_contact:
                state.surface_z = float(res.pose.position[2])
        # the ablation: the same search by touch around the prior goal, no camera to verify
        while cfg.open_loop_search and not state.search_over and not state.entered:
            if state.step >= cfg.max_steps:
                break
            res = self.search.search(state, arm, self.goal, goal.position)
            self.recorder.blind(state, "search", 1.0, res)
            state.records[-1].probes, state.probes = state.probes, 0
        state.goal_estimate = goal.position.copy()
        return self.recorder.result(state, Status.UNKNOWN, self.robot.counts(), t0)

    # ------------------------------------------------------------------ steps
    def _start_trial(self) -> TrialState:
        """A new trial's state (also kept as ``self.state``)."""
        self.state = TrialState.start(
            self.promp, self.cfg.goal_window, self.cfg.search_radius_m, self.target.camera_check()
        )
        return self.state

    def _first_observation(self, state: TrialState) -> ProMP | None:
        """Observe until the object and target are seen (holding in place); k = 0 there.
        Returns the first plan, or None when the loop gave up first."""
        state.begin_step(count=False)
        state.start_rotation = Rotation.from_quat(self.arm.pose().quaternion)
        self._observe(state, "observe", None)
        while not state.fresh and not state.verified and not self._given_up(state):
            state.begin_step()
            self._observe(state, "hold", None)
        return self._plan(state) if state.fresh else None

    def _given_up(self, state: TrialState) -> bool:
        """``max_steps`` steps, or ``max_holds`` observations in a row it could not use."""
        return state.step >= self.cfg.max_steps or state.blind >= self.cfg.max_holds

    def _move(self, state: TrialState, plan: ProMP) -> tuple[str, MoveResult | None]:
        """Decide the step and make it: a hold when nothing usable was seen since the last
        move (look again), a step along the plan before its end, attempts at the goal after
        it (:meth:`.search.TouchSearch.end_attempt`)."""
        state.begin_step()
        if not state.fresh:
            return "hold", None
        if state.k < 1.0:
            return "plan", self._step_along(state, plan)
        return self.search.end_attempt(state, self.arm, self.goal)

    def _step_along(self, state: TrialState, plan: ProMP) -> MoveResult | None:
        """Step dk along the plan: current tool + (desired - observed) relative position."""
        k_next = min(1.0, state.k + self.cfg.dk)
        desired = plan.mean(k_next)[0]
        tool = self.arm.pose()
        centre = self.arm.centre(tool) + (desired - (state.rel + state.offset))
        rot = self.goal.rotation_at(state, self.arm, k_next)
        return self.arm.command(state, self.arm.tool_at(centre, rot))

    def _plan(self, state: TrialState) -> ProMP:
        """The plan: the ProMP conditioned on what was seen and on the current goal."""
        return self.planner.plan(state, self.arm, self.goal.pose(state, self.arm))

    # ------------------------------------------------------------------ observing
    def _assess(self, state: TrialState) -> TaskStatus:
        """Grab one frame per camera and ask the estimator; refuse an answer that is not a
        :class:`~taskverify.types.TaskStatus` (TypeError), whose constructor is what
        guarantees the numbers the loop reads (finite, of the right shapes, in range)."""
        frames = self.frames()
        self.target.register(state, frames)
        status = self.estimator.assess(frames, task=self.task)
        if not isinstance(status, TaskStatus):
            raise TypeError(
                f"{type(self.estimator).__name__}.assess returned {type(status).__name__}, "
                "not a taskverify.types.TaskStatus"
            )
        return status

    def _observe(self, state: TrialState, action: str, res: MoveResult | None) -> None:
        """Observe after a step: verify success, gate the observation, update the phase.

        Sets ``state.verified`` and ``state.fresh`` (a new observation was accepted since
        the last move) and records the step.

        * **Success claims** (:class:`~.claims.ClaimGate`). A claim not believed is used as
          an in-progress observation and the plan goes on.
        * **Where the object is** (``object_source``). ``"vision"`` (the paper's): the
          estimator's relative position, object and target both from the cameras, so a
          camera's calibration error shifts both alike and largely cancels. ``"robot"``: the
          object's centre as the arm knows it (its joints and the grasp, ``centre_in_tool``)
          minus the target's position (:class:`~.target.TargetLocator`): exact where the
          cameras' calibration is, and blind to the estimator's error on the held object,
          which the gripper partly hides (``docs/guide-your-arm.md``). An ``unknown`` status
          whose target is placed is then usable (:func:`~.target.relative_of`).
        * **Bad observations.** ``unknown``, a missing or non-finite relative position, or
          one that jumps more than ``jump_gate_m`` from what the robot's own motion
          predicts (:meth:`.plan.Planner.jumped`): the robot holds and observes again;
          after ``max_rejections`` consecutive jumps the new value is accepted and the
          earlier observations are forgotten. It never moves on a guess.
        * **Phase.** An accepted observation's phase is where it lies on the current plan
          (:meth:`.plan.Planner.phase_of`); the estimator's own ``phase``, measured on the
          unconditioned demonstrations, is not used. A move along the plan stopped by
          contact ends the approach (k = 1: the object sits on the target).
        """
        status = self._assess(state)
        believed = partial(self.goal.believed, state, self.arm)
        claim = self.claims.judge(state, status, self.arm, believed)
        rel = self._relative(state, status, claim)
        # An early claim without poses is no reason to stop: the plan stands (the robot
        # moves on along the plan it already has, from earlier observations).
        usable = rel is not None or claim.ok or (claim.early and state.rel is not None)
        state.blind = 0 if usable else state.blind + 1
        state.fresh = False
        contact = action == "plan" and res is not None and res.stopped_by_contact
        if contact and state.rel is not None:
            state.k = 1.0  # it sits on the target: the approach is over, whatever is seen
        anchor = state.rel is None  # the first usable observation: k = 0 there
        if rel is not None and not anchor and self.planner.jumped(state, rel, self.arm):
            state.rejections += 1
            if state.rejections < self.cfg.max_rejections:
                self._record(state, action, status, rel, res, "jump")
                return
            self.planner.forget(state)  # it keeps seeing something else: believe it
            anchor = True
        if rel is not None:
            state.rejections = 0
            if not anchor and state.k < 1.0:
                state.k = self.planner.phase_of(state, rel, self._plan(state))
            self._accept(state, rel)
        if claim.early and rel is None and state.rel is not None:
            state.fresh = True  # nothing new to learn, nothing wrong either: go on
        seen = "used" if rel is not None else ("success" if claim.ok else "unusable")
        if claim.early and rel is None:
            seen = "early_success"
        self._record(state, action, status, rel, res, seen)

    def _relative(self, state: TrialState, status: TaskStatus, claim: Claim) -> np.ndarray | None:
        """The relative position (3,) metres the loop steers by, or None when the status
        gives none it can use: the estimator's, or with ``object_source = "robot"`` the
        arm's own object centre less the target as :class:`~.target.TargetLocator` places
        it."""
        held = None
        if self.cfg.object_source == "robot":
            held = self.arm.centre(self.arm.pose())
        height = partial(self.goal.prior_target_height, state, self.arm)
        target = self.target.locate(state, status, held, claim.early, height)
        return relative_of(status, success_too=claim.early, held=held, target=target)

    def _accept(self, state: TrialState, rel: np.ndarray) -> None:
        """Accept ``rel`` at the current phase: the plan and the goal learn from it."""
        tool = self.arm.pose()
        self.planner.accept(state, rel, state.k, tool)
        self.goal.add_sample(state, self.arm, tool, rel)
        state.fresh = True

    def _record(self, state, action, status, rel, res, seen: str) -> None:
        self.recorder.step(state, action, status, rel, res, seen, partial(self._plan, state))
