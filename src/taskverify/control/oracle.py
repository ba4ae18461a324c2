"""A ground-truth stand-in for the task status estimator, and a ProMP from scripted demos.

For developing and testing the guidance loop without a trained model:

* :class:`OracleEstimator` answers ``assess(frames, task)`` from the simulator's ground
  truth of the frame it just rendered: ``success`` when the task is geometrically done;
  otherwise the true image positions of the object's and the target's centres in every
  camera that sees both, plus Gaussian pixel noise, triangulated with the *nominal*
  calibration, as the learned estimator does (so a bumped camera biases it the same way);
  ``unknown`` when fewer than two cameras see both parts.
* :func:`truth_promp` fits the task's ProMP (relative position of the centres) to the true
  poses of scripted demonstrations (:func:`taskverify.world.episodes.demo_plan`, not
  rendered), as :func:`taskverify.status.promp_fit.fit_task_promp` does to extracted ones.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from taskverify.geometry import triangulate
from taskverify.motion import ProMP
from taskverify.types import Pose2D, Pose3D, Status, TaskStatus


def centre_in_world(geometry, pose: Pose3D) -> np.ndarray:
    """The part's labelled centre in the world, (3,) metres."""
    m = pose.matrix()
    return m[:3, :3] @ np.asarray(geometry.centre, float) + m[:3, 3]


class OracleEstimator:
    """Task status from the simulator's ground truth (see the module docstring): an
    :class:`~taskverify.world.protocols.Estimator`, as the trained one is.

    Parameters
    ----------
    world : PyBulletWorld
        The world whose frames are assessed.
    pixel_noise : float
        Standard deviation of the noise added to each true image centre, pixels.
    rng : numpy Generator or int, optional
    """

    def __init__(self, world, pixel_noise: float = 0.0, rng=None):
        self.world = world
        self.pixel_noise = float(pixel_noise)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._frames: Mapping[str, np.ndarray] | None = None
        self._truth = None
        self.calls = 0

    def frames(self) -> dict[str, np.ndarray]:
        """Render one frame per camera and keep its ground truth for :meth:`assess`."""
        obs = self.world.observe()
        self._frames, self._truth = obs.images, obs.truth
        return obs.images

    def assess(self, frames: Mapping[str, np.ndarray], task: str | None = None) -> TaskStatus:
        """The status of the frame :meth:`frames` rendered (or of the world now)."""
        self.calls += 1
        truth = self._truth if frames is self._frames else self.world.ground_truth()
        task = task or self.world.spec.name
        if truth["success"]:
            return TaskStatus(Status.SUCCESS, 1.0, task, phase=1.0)
        obj, tgt = {}, {}
        for cam, view in truth["views"].items():
            o, t = view["object"], view["target"]
            if not (o["visible"] and t["visible"]) or o["x"] is None or t["x"] is None:
                continue
            n = self.rng.normal(0.0, self.pixel_noise, 4) if self.pixel_noise > 0 else np.zeros(4)
            obj[cam] = Pose2D(o["x"] + n[0], o["y"] + n[1], o["theta"])
            tgt[cam] = Pose2D(t["x"] + n[2], t["y"] + n[3], t["theta"])
        if len(obj) < 2:
            return TaskStatus(Status.UNKNOWN, 0.0, task, obj, tgt)
        cams = self.world.cameras
        names = sorted(obj)
        uv = np.stack([[obj[c].xy, tgt[c].xy] for c in names])  # (C, 2, 2)
        pts = triangulate([cams[c] for c in names], uv)
        return TaskStatus(
            Status.IN_PROGRESS,
            1.0,
            task,
            obj,
            tgt,
            pts[0] - pts[1],
            object_position=pts[0],
            target_position=pts[1],
        )


def truth_promp(
    spec,
    *,
    demos_per_instance: int = 2,
    frames: int = 40,
    seed: int = 0,
    n_basis: int = 12,
    world=None,
) -> ProMP:
    """The task's ProMP fitted to the true relative centres of scripted demonstrations of
    every learned instance (rendering nothing).

    Parameters
    ----------
    spec : TaskSpec
    demos_per_instance, frames : int
        Demonstrations per learned instance and frames per demonstration.
    seed : int
    n_basis : int
        As the train stage's ProMP.
    world : PyBulletWorld without a robot, optional
        Made (and closed) here when not given.
    """
    from taskverify.world.episodes import demo_plan
    from taskverify.world.sim import PyBulletWorld

    own = world is None
    world = world or PyBulletWorld(spec, robot=False, sensor_noise=False)
    trajs, phases = [], []
    try:
        for i, inst in enumerate(spec.instances_in("learned")):
            for d in range(demos_per_instance):
                s = int(np.random.SeedSequence([seed, i, d]).generate_state(1)[0])
                world.reset(inst.name, seed=s)
                plan = demo_plan(world, np.random.default_rng(s + 1), frames)
                og, tg = world.object_geometry, world.target_geometry
                trajs.append(
                    np.stack(
                        [
                            centre_in_world(og, st.object_pose)
                            - centre_in_world(tg, st.target_pose)
                            for st in plan
                        ]
                    )
                )
                phases.append(np.array([st.phase for st in plan], float))
    finally:
        if own:
            world.close()
    return ProMP(3, n_basis=n_basis).fit(trajs, phases)
