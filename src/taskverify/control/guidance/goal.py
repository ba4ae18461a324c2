"""Goal fusion: where the tool must end, from the cameras' observations and the robot's
prior, and the orientation it ends in."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from taskverify.config import GuideConfig
from taskverify.control.guidance.arm import Arm
from taskverify.control.guidance.state import TrialState
from taskverify.types import Pose3D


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


class GoalFusion:
    """The goal tool pose: the cameras' goal fused with the robot's prior, per axis.

    Parameters
    ----------
    cfg : GuideConfig
        Reads ``goal_std_m``, ``vision_std_m``, ``prior_std_m``, ``vision_gate_sigma``,
        ``observation_variance`` and ``align_phase``.
    prior : Pose3D, optional
        The robot's prior of the tool pose that completes the task (its calibration): the
        goal orientation, and a goal position fused with the cameras'. Without it the
        orientation is the start's and the position the cameras' alone.
    yaw_symmetry : int
        The held object's symmetry order about the tool's z axis (0 round, 1 none;
        :func:`symmetric_turns`).
    """

    def __init__(
        self, cfg: GuideConfig, prior: Pose3D | None = None, yaw_symmetry: int = 1
    ) -> None:
        self.cfg = cfg
        self.prior = prior
        self.yaw_symmetry = int(yaw_symmetry)

    def pose(self, state: TrialState, arm: Arm) -> Pose3D:
        """The goal tool pose from the trial's visual goal samples and the prior.

        Each accepted observation ``i`` gives a visual estimate of the goal tool position,
        ``g_i = c(tool_i) + (r_goal - r_i) - R_goal c_tool`` (:meth:`add_sample`): where the
        tool must go so that the observed relative position ``r_i`` becomes the learned goal
        ``r_goal`` (the ProMP's mean at k = 1). The mean of the last ``goal_window`` of them,
        with covariance ``diag(goal_std_m^2 + vision_std_m^2 / n)``, is fused with the prior
        (covariance ``diag(prior_std_m^2)``, :func:`fuse_goal`). ``goal_std_m`` is how far
        the learned goal may be from this instance's: small across the table (the object is
        centred on its target), larger in height (instances differ in size). So the cameras
        decide across the table and the prior, whose calibration error is mostly
        horizontal, decides the height. A visual goal more than ``vision_gate_sigma`` prior
        spreads away across the table is set aside for the prior (the calibration is off by
        millimetres, a misplaced target by centimetres), and the observations are shifted by
        as much for planning (:meth:`set_offset`). The ProMP's own spread at k = 1 is not
        used: with a handful of extracted demonstrations it measures the extraction's noise
        more than the task.

        Returns
        -------
        Pose3D
            Position (3,) metres, world frame; also kept in ``state.goal_estimate``.
        """
        samples = np.stack(state.goal_samples)
        visual = samples.mean(axis=0)
        if self.prior is None:
            pos = visual
        else:
            goal_var = np.asarray(self.cfg.goal_std_m, float) ** 2
            vis_cov = np.diag(goal_var + self.cfg.vision_std_m**2 / len(samples))
            prior_std = np.asarray(self.cfg.prior_std_m, float)
            prior_cov = np.diag(prior_std**2)
            d = (visual - self.prior.position)[:2] / prior_std[:2]
            gate = self.cfg.vision_gate_sigma
            if gate > 0 and float(np.hypot(*d)) > gate:
                pos = self.prior.position.copy()  # the cameras are off, not the prior
                self.set_offset(state, visual - pos)
            else:
                pos = fuse_goal(self.prior.position, prior_cov, visual, vis_cov)
                self.set_offset(state, np.zeros(3))
        state.goal_estimate = pos
        return Pose3D(pos, self.rotation(state, arm).as_quat())

    def believed(self, state: TrialState, arm: Arm) -> np.ndarray | None:
        """Where the arm believes the goal tool position (3,) is: its goal estimate
        (:meth:`pose`), or before it has seen anything its prior's; None with neither."""
        if state.goal_samples:
            return self.pose(state, arm).position
        if self.prior is not None:  # nothing seen yet: the calibration's goal
            return self.prior.position
        return None

    def add_sample(self, state: TrialState, arm: Arm, tool: Pose3D, rel: np.ndarray) -> None:
        """Add the visual goal sample of an accepted observation: the tool at ``tool`` saw
        the relative position ``rel`` (3,) metres (see :meth:`pose`)."""
        state.goal_samples.append(
            arm.centre(tool)
            + (state.r_goal - rel)
            - self.rotation(state, arm).apply(arm.centre_in_tool)
        )

    def set_offset(self, state: TrialState, offset: np.ndarray) -> None:
        """Plan with the observations shifted by ``offset``: where the visual goal is set
        aside, the cameras' target is taken to be off by as much as their goal, so that the
        plan, in the frame of the demonstrations, ends at the learned goal: conditioned on
        unshifted observations and a goal far from them, the plan swings out of its way.
        ``state.seen`` is conditioned anew when the shift moves by over 1 mm."""
        offset = np.asarray(offset, float)
        if np.linalg.norm(offset - state.offset) <= 1e-3:
            return
        state.offset = offset
        seen = state.promp
        for phase, rel in state.observed:
            seen = seen.condition(phase, rel + offset, self.cfg.observation_variance)
        state.seen = seen

    def rotation(self, state: TrialState, arm: Arm) -> Rotation:
        """The orientation the tool ends in: the prior's, else the start's.

        For an object symmetric about its own axis (``yaw_symmetry``) whose axis is vertical
        at the goal (a peg), the equivalent turn that leaves the arm's joints the most room
        at the goal (:meth:`roomiest`, :func:`symmetric_turns`), chosen once per trial. The
        tool turns from the start's orientation to this one by phase ``align_phase``
        (:meth:`rotation_at`)."""
        start = state.start_rotation or Rotation.identity()
        if self.prior is None:
            return start
        if state.goal_rotation is None:
            goal = Rotation.from_quat(self.prior.quaternion)
            vertical = abs(goal.apply([0.0, 0.0, 1.0])[2]) > 0.9
            turns = symmetric_turns(goal, start, self.yaw_symmetry if vertical else 1)
            state.goal_rotation = self.roomiest(turns, arm) if len(turns) > 1 else turns[0]
        return state.goal_rotation

    def roomiest(self, turns: list[Rotation], arm: Arm) -> Rotation:
        """Of equivalent goal orientations (nearest first), the one whose IK preview at the
        prior goal position keeps the joints furthest inside their limits (to 0.05 rad)."""
        lo, hi = (np.asarray(a, float) for a in arm.robot.joint_limits())
        best, best_room = turns[0], -np.inf
        for rot in turns:
            q = arm.robot.preview_ik(Pose3D(self.prior.position, rot.as_quat()))
            room = -np.inf if q is None else float(np.min(np.minimum(q - lo, hi - q)))
            if np.floor(room / 0.05) > np.floor(best_room / 0.05):  # clearly roomier
                best, best_room = rot, room
        return best

    def rotation_at(self, state: TrialState, arm: Arm, k: float) -> Rotation:
        """The tool's orientation at phase ``k``: turned from the start's to the goal's
        (:meth:`rotation`) by phase ``align_phase``, then held."""
        s = 1.0 if self.cfg.align_phase <= 0 else min(1.0, k / self.cfg.align_phase)
        pair = Rotation.from_quat(
            np.stack([state.start_rotation.as_quat(), self.rotation(state, arm).as_quat()])
        )
        return Slerp([0.0, 1.0], pair)([s])[0]

    def prior_pose(self, state: TrialState, arm: Arm) -> Pose3D | None:
        """The prior's goal position with the goal orientation (:meth:`rotation`); None
        without a prior."""
        if self.prior is None:
            return None
        return Pose3D(self.prior.position, self.rotation(state, arm).as_quat())

    def prior_target_height(self, state: TrialState, arm: Arm) -> float | None:
        """The height, metres, the prior implies for the target's centre: its goal's object
        centre less the learned goal's height; None without a prior."""
        goal = self.prior_pose(state, arm)
        if goal is None:
            return None
        return float(arm.centre(goal)[2] - state.r_goal[2])
