"""What the loop writes down: one record per control step, and the trial's result."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from taskverify.control.guidance.state import TrialState
from taskverify.motion import ProMP
from taskverify.types import Status, TaskStatus
from taskverify.world.protocols import MoveResult

PLAN_PHASES = np.linspace(0.0, 1.0, 21)  # where StepRecord.plan samples the plan
MOVES = ("plan", "settle", "random")  # actions that command the arm (a search, if it probed)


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
        Touches of a ``"search"`` step (see :meth:`.search.TouchSearch.search`), else 0.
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


class StepRecorder:
    """Writes each step's :class:`StepRecord` into ``state.records`` and the trial's
    :class:`GuidanceResult` at its end."""

    def step(
        self,
        state: TrialState,
        action: str,
        status: TaskStatus,
        rel: np.ndarray | None,
        res: MoveResult | None,
        seen: str,
        plan: Callable[[], ProMP],
    ) -> None:
        """Record a closed-loop step: ``action`` (refused, if it was to move and
        the move's result ``res`` is None), the ``status`` that followed, the relative
        position ``rel`` (3,) metres it gave and what the loop made of it (``seen``), and
        the plan after the step (``plan()``, sampled at :data:`PLAN_PHASES`, once anything
        was accepted). A search's probes go into its own record."""
        moved = action in MOVES or (action == "search" and state.probes)
        probes, state.probes = (state.probes, 0) if action == "search" else (0, state.probes)
        state.records.append(
            StepRecord(
                step=state.step,
                action="refused" if moved and res is None else action,
                status=str(status.status),
                confidence=float(status.confidence),
                observation=seen,
                phase=None if state.rel is None else float(state.k),
                command=state.last_command,
                move=None if res is None else res.reason,
                relative_position=None if rel is None else [float(v) for v in rel],
                seconds=time.perf_counter() - state.step_t0,
                plan=None if state.rel is None else plan().mean(PLAN_PHASES).round(5).tolist(),
                probes=probes,
            )
        )

    def blind(self, state: TrialState, action: str, k: float, res: MoveResult | None) -> None:
        """Record an open-loop step: a new step number, ``action`` at phase ``k``
        (refused where ``res`` is None), nothing observed."""
        state.step += 1
        state.records.append(
            StepRecord(
                state.step,
                action if res is not None else "refused",
                str(Status.UNKNOWN),
                0.0,
                "none",
                k,
                state.last_command,
                None if res is None else res.reason,
            )
        )

    def result(
        self, state: TrialState, status: Status, safety: dict[str, Any], t0: float | None = None
    ) -> GuidanceResult:
        """The trial's :class:`GuidanceResult`: ``status``, the safety layer's counts
        ``safety``, the time since ``t0`` (default: the trial's start) and the camera
        check's findings."""
        check = state.check
        return GuidanceResult(
            status=status,
            steps=state.step,
            records=state.records,
            safety=safety,
            goal_estimate=None
            if state.goal_estimate is None
            else np.asarray(state.goal_estimate).tolist(),
            seconds=time.perf_counter() - (state.t0 if t0 is None else t0),
            cameras={}
            if check is None
            else {
                "turn_deg": {c: round(math.degrees(v), 3) for c, v in check.turns.items()},
                "shift_px": {c: round(v, 2) for c, v in check.shifts.items()},
                "corrected": sorted(check.corrected),
                "registered": dict(check.registered),
            },
        )
