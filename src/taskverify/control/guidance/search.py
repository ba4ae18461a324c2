"""The end of the approach: straight attempts at the goal, a search by touch around it, then
the paper's random motions."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.config import GuideConfig
from taskverify.control.guidance.arm import Arm
from taskverify.control.guidance.goal import GoalFusion
from taskverify.control.guidance.state import TrialState
from taskverify.errors import InputError
from taskverify.types import Pose3D
from taskverify.world.protocols import MoveResult

SEARCH_JAM_M = 0.01  # an object stopped this far above the goal estimate has jammed
SEARCH_WIGGLE_M = 0.002  # the sideways test of an object gone in (the peg's clearance: 1 mm)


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


class TouchSearch:
    """Attempts at the goal once the plan has ended (k = 1) without verified success.

    Parameters
    ----------
    cfg : GuideConfig
        Reads ``settle_attempts``, ``lift_m``, ``press_m``, ``random_motion_m``,
        ``random_yaw_rad`` and the ``search_*`` settings.
    yaw_symmetry : int
        The held object's symmetry order about the tool's z axis: a round object (0) is
        probed without turns.
    rng : numpy Generator or int, optional
        Draws the random end motions.
    """

    def __init__(
        self,
        cfg: GuideConfig,
        yaw_symmetry: int = 1,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        self.cfg = cfg
        self.yaw_symmetry = int(yaw_symmetry)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def end_attempt(
        self, state: TrialState, arm: Arm, goal: GoalFusion
    ) -> tuple[str, MoveResult | None]:
        """One attempt at the goal, after the plan's end (k = 1) without verified success.

        First ``settle_attempts`` straight attempts at the goal estimate (:meth:`attempt`),
        then a search by touch around it (:meth:`search`), then random attempts: offset
        uniformly within a disc of radius ``random_motion_m`` and turned by up to
        ``random_yaw_rad`` about the vertical. An object that went in and waits for its
        success to be verified is held, never pulled out. The paper's random motions are
        +-0.1 mm; here the goal is known less well than a hole's clearance, hence the search
        (``docs/guide-your-arm.md``). The search is what a real arm does with its joint
        readings (or a wrist force sensor) when vision brings it near but not into a hole;
        only the cameras' verified success ends the trial. A search is one step, however
        many probes it makes.

        Returns
        -------
        action : str
            ``"settle"``, ``"hold"``, ``"search"`` or ``"random"`` (:class:`StepRecord`).
        result : MoveResult or None
            The last move's (None when a command was refused, or for a hold).
        """
        position = goal.pose(state, arm).position
        n = state.end_attempts
        state.end_attempts += 1
        if n < self.cfg.settle_attempts:
            res = self.attempt(state, arm, goal, position, 0.0)
            if res is not None and res.stopped_by_contact:
                state.surface_z = float(res.pose.position[2])
            return "settle", res
        if state.entered:  # in, not verified yet: stay and look again, never pull it out
            return "hold", None
        if not state.search_over:
            return "search", self.search(state, arm, goal, position)
        r = self.cfg.random_motion_m * math.sqrt(self.rng.uniform())
        a = self.rng.uniform(-math.pi, math.pi)
        offset = np.array([r * math.cos(a), r * math.sin(a), 0.0])
        yaw = self.rng.uniform(-1.0, 1.0) * self.cfg.random_yaw_rad
        return "random", self.attempt(state, arm, goal, position + offset, yaw)

    def search(
        self, state: TrialState, arm: Arm, goal: GoalFusion, position: np.ndarray
    ) -> MoveResult | None:
        """Touch around the goal estimate ``position`` (3,) until the object goes in.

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
        first did not reach (``search_prior_radius_m``, :meth:`points`). While the object
        is in and success is not verified, the tool stays and the loop looks again until
        ``max_steps``: it never pulls out an object it felt go in (a search that went on
        would lift inserted pegs back out). The robot's own joint readings tell it where
        the tool is; nothing here looks at the cameras. When the grid is done, or no surface
        was touched, the end goes on with random attempts. The grid's spacing and turns are
        as fine as the contact model needs to let a peg in (a peg farther off its hole's
        axis jams on the rim; ``docs/guide-your-arm.md``).

        Returns
        -------
        MoveResult or None
            The last move's result (None when a command was refused); ``state.probes``
            counts the probes made.
        """
        cfg = self.cfg
        state.entered = 0
        tool = arm.pose()
        if state.surface_z is None:  # find the surface below the tool first
            down = Pose3D(tool.position - np.array([0.0, 0.0, 0.02]), tool.quaternion)
            res = arm.command(state, down)
            if res is None or not res.stopped_by_contact:
                state.search_over = True
                return res
            state.surface_z = float(res.pose.position[2])
        if state.search_points is None:
            state.search_points = self.points(position, goal.prior)
        yaws = (0.0,) if self.yaw_symmetry == 0 else tuple(cfg.search_yaws_rad) or (0.0,)
        total = len(state.search_points) * len(yaws)
        res = None
        count = 0
        while state.search_next < total:
            i, j = divmod(state.search_next, len(yaws))
            state.search_next += 1
            count += 1
            xy = state.search_points[i]
            rot = Rotation.from_rotvec([0.0, 0.0, yaws[j]]) * goal.rotation(state, arm)
            q = rot.as_quat()
            z = state.surface_z
            now = arm.pose().position
            poses = (
                Pose3D(np.array([now[0], now[1], max(now[2], z + cfg.search_lift_m)]), q),
                Pose3D(np.array([xy[0], xy[1], z + cfg.search_lift_m]), q),
                Pose3D(np.array([xy[0], xy[1], z - 2.0 * cfg.search_drop_m]), q),
            )
            for pose in poses:
                res = arm.command(state, pose)
                if res is None or res.stopped_by_contact:
                    break
            if res is None or pose is not poses[-1]:
                continue  # refused, or stopped on the way across: the next probe
            if res.pose.position[2] < z - cfg.search_drop_m:  # it went in: all the way down
                entry = res.pose.position[2]
                bottom = min(position[2], entry) - cfg.press_m
                deeper = arm.command(state, Pose3D(np.array([xy[0], xy[1], bottom]), q))
                res = deeper if deeper is not None else res
                jammed = (
                    res.stopped_by_contact and res.pose.position[2] > position[2] + SEARCH_JAM_M
                )
                if jammed or not self.held_in(state, arm, res.pose):
                    # jammed part-way, far above where the goal should be, or free to move
                    # across (it went down beside the target, not into it): out, and go on
                    out = Pose3D(np.array([xy[0], xy[1], z + cfg.search_lift_m]), q)
                    res = arm.command(state, Pose3D(np.array([xy[0], xy[1], entry]), q))
                    res = arm.command(state, out) if res is not None else None
                    continue
                state.entered = 1
                break
        else:
            state.search_over = True
        state.probes = count
        return res

    def points(self, position: np.ndarray, prior: Pose3D | None) -> np.ndarray:
        """The probes' (x, y), (n, 2) metres: the grid around the goal estimate
        ``position``, then one of radius ``search_prior_radius_m`` around the ``prior``'s
        goal where the first did not reach (the cameras may have placed the target wrong,
        or the calibration may be off: the two hypotheses in turn; the prior's radius
        covers its calibration error, 2 of its ``prior_std_m``)."""
        cfg = self.cfg
        first = np.asarray(position[:2], float) + search_offsets(
            cfg.search_radius_m, cfg.search_pitch_m
        )
        if cfg.search_prior_radius_m <= 0 or prior is None:
            return first
        offsets = search_offsets(cfg.search_prior_radius_m, cfg.search_pitch_m)
        around = np.asarray(prior.position[:2], float) + offsets
        reached = np.linalg.norm(around - np.asarray(position[:2], float), axis=1)
        return np.concatenate([first, around[reached > cfg.search_radius_m]])

    def held_in(self, state: TrialState, arm: Arm, at: Pose3D) -> bool:
        """Whether the object, down at ``at``, is held across: a move of ``SEARCH_WIGGLE_M``
        along +x and along +y (each undone) is stopped by contact both times, as in a hole
        with less clearance than that; beside the target at least one of them is free."""
        for axis in (0, 1):
            step = np.zeros(3)
            step[axis] = SEARCH_WIGGLE_M
            res = arm.command(state, Pose3D(at.position + step, at.quaternion))
            back = arm.command(state, at)
            if res is None or back is None or not res.stopped_by_contact:
                return False
        return True

    def attempt(
        self, state: TrialState, arm: Arm, goal: GoalFusion, position: np.ndarray, yaw: float
    ) -> MoveResult | None:
        """Lift by ``lift_m``, move across to ``position`` (3,) metres (turned by ``yaw``
        radians about the vertical from the goal orientation), descend to ``press_m`` below
        it. Returns the last move's result (None if a command was refused).

        The lift is needed because the kinematic contact model stops a jammed peg instead of
        letting it slide into the hole."""
        rot = Rotation.from_rotvec([0.0, 0.0, yaw]) * goal.rotation(state, arm)
        q = rot.as_quat()
        now = arm.pose()
        up = Pose3D(now.position + np.array([0.0, 0.0, self.cfg.lift_m]), now.quaternion)
        high = max(up.position[2], position[2])
        across = Pose3D(np.array([position[0], position[1], high]), q)
        down = Pose3D(position - np.array([0.0, 0.0, self.cfg.press_m]), q)
        res = None
        for pose in (up, across, down):
            res = arm.command(state, pose)
            if res is None:
                return None
        return res
