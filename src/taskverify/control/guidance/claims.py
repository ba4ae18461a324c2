"""The claim gate: when the estimator's success claim is believed, and when it is only an
observation of an object still on its way."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from taskverify.config import GuideConfig
from taskverify.control.guidance.arm import Arm
from taskverify.control.guidance.state import TrialState
from taskverify.types import Status, TaskStatus


@dataclass(frozen=True)
class Claim:
    """What the gate made of one status.

    Attributes
    ----------
    claimed : bool
        The status is ``Status.SUCCESS``.
    early : bool
        Claimed, but not believed: made before ``min_success_phase`` or with the arm away
        from its goal (:meth:`ClaimGate.far`). Its poses, if any, are an in-progress
        observation.
    ok : bool
        Claimed and believed.
    """

    claimed: bool
    early: bool
    ok: bool


class ClaimGate:
    """Believes a success claim only where the arm itself could have finished the task.

    The success class may take an object hovering over its target for the finished task,
    so a claim made before the plan has brought the object to its goal (phase
    ``min_success_phase``), or while the arm is far from where it believes the goal is
    (:meth:`far`), is not believed. A claim right after a probe of the search went in is
    believed at any distance: the robot felt the object go below the surface, which a
    hovering object cannot. Success is verified after ``success_confirmations`` believed
    claims in a row.

    Parameters
    ----------
    cfg : GuideConfig
        Reads ``min_success_phase``, ``success_confirmations``, ``success_gate_m`` and
        ``success_gate_above_m``.
    """

    def __init__(self, cfg: GuideConfig) -> None:
        self.cfg = cfg

    def judge(
        self,
        state: TrialState,
        status: TaskStatus,
        arm: Arm,
        goal: Callable[[], np.ndarray | None],
    ) -> Claim:
        """Judge ``status``; count a believed claim in ``state.confirmations`` and set
        ``state.verified``.

        Parameters
        ----------
        state : TrialState
        status : TaskStatus
        arm : Arm
        goal : callable () -> array (3,) or None
            Where the arm believes the goal tool position is, metres
            (:meth:`.goal.GoalFusion.believed`); called only when the distance gate is on.
        """
        claimed = status.status == Status.SUCCESS
        far = not state.entered and self.far(arm, goal)
        early = claimed and (state.k < self.cfg.min_success_phase or far)
        ok = claimed and not early
        state.confirmations = state.confirmations + 1 if ok else 0
        state.verified = state.confirmations >= max(1, self.cfg.success_confirmations)
        return Claim(claimed, early, ok)

    def far(self, arm: Arm, goal: Callable[[], np.ndarray | None]) -> bool:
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
        where = goal()
        if where is None:
            return False
        tool = arm.pose().position
        above = self.cfg.success_gate_above_m
        high = above > 0 and tool[2] - where[2] > above
        return bool(np.linalg.norm(tool - where) > gate or high)
