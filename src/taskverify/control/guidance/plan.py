"""Re-planning with the ProMP: observations accepted at their phase, the plan conditioned on
them and on the goal, and the gate that rejects an observation that jumps."""

from __future__ import annotations

import numpy as np

from taskverify.config import GuideConfig
from taskverify.control.guidance.arm import Arm
from taskverify.control.guidance.state import TrialState
from taskverify.motion import ProMP
from taskverify.types import Pose3D


class Planner:
    """The ProMP of the object's centre relative to the target's, conditioned as the trial
    goes (the paper's II-B).

    Parameters
    ----------
    cfg : GuideConfig
        Reads ``observation_variance``, ``goal_variance``, ``dk`` and ``jump_gate_m``.
    """

    def __init__(self, cfg: GuideConfig) -> None:
        self.cfg = cfg

    def plan(self, state: TrialState, arm: Arm, goal: Pose3D) -> ProMP:
        """The ProMP conditioned on every accepted observation and on the goal tool pose
        ``goal`` (:meth:`.goal.GoalFusion.pose`, computed first: it may move the offset and
        rebuild ``state.seen``).

        Conditioning is exact and order-free, so the observations accumulate in
        ``state.seen`` (each at its phase, variance ``observation_variance``) and the goal,
        which changes as the estimate improves, is added last (``goal_variance``), as the
        relative position the object will have there.
        """
        rel = state.rel + state.offset
        goal_rel = rel + arm.centre(goal) - arm.centre(state.tool_at_rel)
        return state.seen.condition(1.0, goal_rel, self.cfg.goal_variance)

    def phase_of(self, state: TrialState, rel: np.ndarray, plan: ProMP) -> float:
        """The phase of ``rel`` (3,) metres on ``plan`` (:meth:`ProMP.estimate_phase`),
        searched between the last phase and two steps beyond it; it never decreases, and
        snaps to 1 at the end."""
        hi = min(1.0, state.k + 2.0 * self.cfg.dk)
        grid = np.linspace(state.k, hi, 41) if hi > state.k else np.array([state.k])
        k = plan.estimate_phase(rel + state.offset, grid=grid, cov=self.cfg.observation_variance)
        k = max(state.k, float(k))
        return 1.0 if k > 1.0 - 1e-6 else k

    def jumped(self, state: TrialState, rel: np.ndarray, arm: Arm) -> bool:
        """Whether ``rel`` is farther than ``jump_gate_m`` from what the robot's own motion
        predicts: the last accepted relative position moved as the object has since."""
        predicted = state.rel + arm.centre(arm.pose()) - arm.centre(state.tool_at_rel)
        return bool(np.linalg.norm(rel - predicted) > self.cfg.jump_gate_m)

    def accept(self, state: TrialState, rel: np.ndarray, phase: float, tool: Pose3D) -> None:
        """Take ``rel`` (3,) metres, seen with the tool at ``tool``, as an observation at
        ``phase``: condition ``state.seen`` on it (shifted by ``state.offset``)."""
        state.rel, state.tool_at_rel = rel, tool
        state.observed.append((float(phase), np.asarray(rel, float).copy()))
        state.seen = state.seen.condition(phase, rel + state.offset, self.cfg.observation_variance)

    def forget(self, state: TrialState) -> None:
        """Forget every accepted observation, the goal samples they gave and the shift."""
        state.seen = state.promp
        state.goal_samples.clear()
        state.observed.clear()
        state.offset = np.zeros(3)
