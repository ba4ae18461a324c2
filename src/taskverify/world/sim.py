"""The PyBullet world: a table, a KUKA iiwa, a task instance, two calibrated cameras.

DIRECT mode, CPU TinyRenderer, frames of the cameras' size (400 x 320 by default) with a
label mask from the segmentation buffer. World frame: z up, the table top at z = 0, the
robot base at the origin on the table's near edge; targets stand around ``x = 0.6``.
Cameras are built from the spec's ``[[cameras]]`` (a ``robot_base`` camera's eye is in the
robot base frame, which is the world frame). Scenes are kinematic: poses are set, never
simulated, and contact is a closest-point query (penetration deeper than
:data:`~taskverify.world.contact.PENETRATION` counts), so ground truth is exact.

:class:`PyBulletWorld` holds the scene's state (instance, condition, poses) and composes
three parts on one PyBullet client: the bodies and their dressing
(:class:`~taskverify.world.scene.SceneBodies`), attachment and contact
(:class:`~taskverify.world.contact.Contact`) and the cameras
(:class:`~taskverify.world.rendering.Renderer`).

Conditions (docs/design.md §3.1), drawn at :meth:`PyBulletWorld.reset` from the seed:

* ``same``: the training scene: the light-wood table top, no clutter, light from the
  usual direction (+- a little);
* ``background``: another table cloth (a procedural texture or one of ``backgrounds``),
  3-6 clutter objects from ``pybullet_data/random_urdfs``, any light direction;
* ``novel``: as ``background`` (the recorder pairs it with novel instances for trials);
* ``camera``: the training scene, every camera rotated 2-4 degrees about its optical
  centre; :attr:`cameras` stays the nominal calibration, :attr:`render_cameras` is what
  renders (as in a real set-up that was bumped).

Every condition has shadows and the sensor model of :mod:`taskverify.world.sensor`.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.geometry.camera import PinholeCamera
from taskverify.tasks.spec import Instance, TaskSpec, require_simulator
from taskverify.tasks.success import is_success as task_success
from taskverify.types import Pose3D
from taskverify.world.contact import Contact
from taskverify.world.hand import sample_hand_colors
from taskverify.world.protocols import MoveResult
from taskverify.world.rendering import Observation, Renderer
from taskverify.world.robot import KukaRobot, interpolate_poses, n_increments, pose_error
from taskverify.world.scene import SceneBodies, check_condition, sample_style, spec_cameras
from taskverify.world.shapes import PartGeometry, set_colors
from taskverify.world.truth import frame_truth


@contextlib.contextmanager
def native_output_silenced():
    """Point the process's stdout and stderr (file descriptors 1 and 2) at ``/dev/null``
    while the block runs: PyBullet's C code prints a banner on import and on connecting,
    which would break the promise of one line on stderr (and clean stdout for ``assess``
    and the JSON a verb prints). Python-level output is flushed first."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


class PyBulletWorld:
    """The simulated world (implements :class:`~taskverify.world.protocols.World`).

    Parameters
    ----------
    spec : TaskSpec
        The task: instances, cameras, goal and tolerance; a spec without the simulator
        fields is refused (InputError, :func:`~taskverify.tasks.require_simulator`).
    robot : bool
        Load the KUKA iiwa and attach the object to it; without it the object is placed
        directly (demonstrations "by a human", with the hand proxy).
    backgrounds : sequence of str
        Image files usable as table cloths in the non-training conditions.
    sensor_noise : bool
        Apply the sensor model (noise, blur, ...) to rendered frames.
    image_size : (width, height), optional
        Render at this size instead of the spec's (same field of view).
    shadows : bool
        TinyRenderer shadows.

    Attributes
    ----------
    scene : SceneBodies
        The bodies: room, table, instance, clutter, markers, pictures.
    contact : Contact
        What holds the object and what it touches.
    renderer : Renderer
        The cameras, their sensors and the frames they take.
    """

    def __init__(
        self,
        spec: TaskSpec,
        *,
        robot: bool = False,
        backgrounds=(),
        sensor_noise: bool = True,
        image_size: tuple[int, int] | None = None,
        shadows: bool = True,
    ):
        require_simulator(spec)  # a real cell's spec has nothing to build or film
        with native_output_silenced():  # PyBullet's banner: "pybullet build time", argv[0]
            import pybullet as p
            import pybullet_data
            from pybullet_utils import bullet_client

            self.client = bullet_client.BulletClient(connection_mode=p.DIRECT)
        self.spec = spec
        self.client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.backgrounds = tuple(str(b) for b in backgrounds)
        self.condition = "same"
        self.style = sample_style("same", np.random.default_rng(0))
        self._target_pose = Pose3D(np.zeros(3))
        self._object_pose = Pose3D(np.zeros(3))
        cameras = spec_cameras(spec, image_size)
        self.scene = SceneBodies(self.client, spec, cameras, self.style)
        self.contact = Contact(self.client, self.scene, robot=robot)
        self.renderer = Renderer(
            self.client, self.scene, cameras, self.style, sensor_noise=sensor_noise, shadows=shadows
        )
        self._robot = KukaRobot(self) if robot else None
        if self._robot is not None:
            self.scene.robot_body = self._robot.body
            self.scene.update_labels()
        self._closed = False

    # ------------------------------------------------------------------ protocol
    @property
    def cameras(self) -> dict[str, PinholeCamera]:
        """Nominal calibration, camera name -> PinholeCamera."""
        return dict(self.renderer.cameras)

    @property
    def render_cameras(self) -> dict[str, PinholeCamera]:
        """The cameras that actually render (differ from :attr:`cameras` under ``camera``)."""
        return dict(self.renderer.render_cameras)

    @property
    def robot(self) -> KukaRobot | None:
        return self._robot

    @property
    def instance(self) -> Instance:
        return self.scene.require().instance

    @property
    def object_geometry(self) -> PartGeometry:
        return self.scene.require().object_geometry

    @property
    def target_geometry(self) -> PartGeometry:
        return self.scene.require().target_geometry

    @property
    def object_radius(self) -> float:
        return self.scene.require().radius

    def __enter__(self) -> PyBulletWorld:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.client.disconnect()

    def __del__(self):  # pragma: no cover - best effort
        with contextlib.suppress(Exception):
            self.close()

    # ------------------------------------------------------------------ reset
    def goal_relative(self) -> np.ndarray:
        """The object's pose in the target frame when the task is done, (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = Rotation.from_euler("xyz", self.spec.goal_rpy).as_matrix()
        m[:3, 3] = self.spec.goal_offset
        return m

    def reset(
        self,
        instance: str | Instance,
        *,
        seed: int = 0,
        condition: str = "same",
        target_pose: Pose3D | tuple[float, float, float] | None = None,
        object_pose: Pose3D | None = None,
        hand: bool | None = None,
    ) -> None:
        """Set up a scene.

        Parameters
        ----------
        instance : str or Instance
            Task instance (by name).
        seed : int
            Draws the scene's look (condition), the target pose (unless given), the hand's
            and sensor's styles.
        condition : str
            One of :data:`CONDITIONS`.
        target_pose : Pose3D or (x, y, yaw), optional
            The target's pose, or where it rests on the table (metres, radians). Default:
            the spec's ``target_position`` with its jitter, resting on the table.
        object_pose : Pose3D, optional
            Default: the goal pose raised 15 cm.
        hand : bool, optional
            Show the hand proxy (default: when there is no robot).
        """
        inst = instance if isinstance(instance, Instance) else self.spec.instance(instance)
        check_condition(condition)
        rng = np.random.default_rng(seed)
        self.condition = condition
        b = self.scene.load_instance(inst, self.goal_relative(), gripper=self._robot is not None)
        if self._robot is not None:
            self._robot.attach(b.t_flange_object)
        self.style = sample_style(condition, rng, self.backgrounds)
        self.scene.apply_style(self.style)
        self.renderer.restyle(self.style, rng)
        set_colors(self.client, b.hand_body, b.hand_geometry, sample_hand_colors(rng))
        self.contact.hand_visible = (self._robot is None) if hand is None else bool(hand)
        if target_pose is None:
            target_pose = self.sample_target_pose(rng)
        elif not isinstance(target_pose, Pose3D):
            target_pose = self.resting_target_pose(*(float(v) for v in target_pose))
        self.set_target_pose(target_pose)
        self.scene.place_clutter(self.style.clutter, self._target_pose.position[:2], rng)
        if object_pose is None:
            g = self.goal_pose()
            object_pose = Pose3D(g.position + np.array([0.0, 0.0, 0.15]), g.quaternion)
        if self._robot is not None:
            if not self._robot.teleport(object_pose):
                raise RuntimeError(f"robot cannot reach the start pose {object_pose}")
        else:
            self.set_object_pose(object_pose)

    def sample_target_pose(
        self,
        rng: np.random.Generator,
        spread: tuple[float, ...] | None = None,
        centre: tuple[float, float] | None = None,
    ) -> Pose3D:
        """A target pose resting on the table: nominal position +- jitter (x m, y m, yaw)."""
        jx, jy, jyaw = spread if spread is not None else self.spec.target_jitter
        cx, cy = centre if centre is not None else self.spec.target_position
        x = cx + rng.uniform(-jx, jx)
        y = cy + rng.uniform(-jy, jy)
        yaw = rng.uniform(-jyaw, jyaw)
        return self.resting_target_pose(x, y, yaw)

    def resting_target_pose(self, x: float, y: float, yaw: float) -> Pose3D:
        """The target at ``(x, y)`` with ``yaw`` about z, standing on the table top."""
        rot = Rotation.from_euler("z", yaw)
        z = -self.target_geometry.lowest(rot)
        return Pose3D(np.array([x, y, z]), rot.as_quat())

    # ------------------------------------------------------------------ poses
    def target_pose(self) -> Pose3D:
        """True target pose (its part frame) in the world."""
        return self._target_pose

    def object_pose(self) -> Pose3D:
        """True object pose (its part frame) in the world."""
        if self._robot is not None:
            return self._robot.end_effector_pose()
        return self._object_pose

    def goal_pose(self, target_pose: Pose3D | None = None) -> Pose3D:
        """The object pose that completes the task for ``target_pose`` (default: the true one)."""
        t = (target_pose or self._target_pose).matrix() @ self.scene.require().goal
        return Pose3D(t[:3, 3], Rotation.from_matrix(t[:3, :3]).as_quat())

    def approach_axis(self) -> np.ndarray:
        """Unit direction (world) along which the object moves away from the goal: the
        target's z axis (the final approach is straight down along it)."""
        return self._target_pose.matrix()[:3, 2].copy()

    def set_target_pose(self, pose: Pose3D) -> None:
        """Place the target at ``pose`` (world frame, its part frame)."""
        self._target_pose = pose
        self.client.resetBasePositionAndOrientation(
            self.scene.require().target_body, pose.position.tolist(), pose.quaternion.tolist()
        )

    def set_object_pose(self, pose: Pose3D) -> None:
        """Place the object (and the hand holding it); no contact check. Without a robot only;
        with one, use ``robot.move_to``."""
        if self._robot is not None:
            raise RuntimeError("the object is held by the robot; use world.robot.move_to()")
        self._object_pose = pose
        self.contact.place_by_hand(pose)

    def add_marker(self, position, radius: float = 0.008, rgb=(1.0, 0.1, 0.8)) -> int:
        """Add a small sphere at ``position`` (3,) metres, labelled ``marker`` in the masks
        (a calibration target: its mask centroid is where the cameras see that point)."""
        return self.scene.add_marker(position, radius, rgb)

    def remove_markers(self) -> None:
        self.scene.remove_markers()

    def set_hand_visible(self, visible: bool) -> None:
        """Show or hide the hand proxy (no robot only); it follows the object."""
        self.contact.hand_visible = bool(visible)
        if self._robot is None:
            self.set_object_pose(self._object_pose)

    @property
    def hand_visible(self) -> bool:
        return self.contact.hand_visible

    def clutter_positions(self) -> np.ndarray:
        """(x, y) of each clutter object's base, metres, shape (n, 2)."""
        return self.scene.clutter_positions()

    # ------------------------------------------------------------------ contact
    def sync_attached(self) -> None:
        """Move the object and gripper to the robot's flange (robot mode)."""
        self.contact.sync_attached(self._robot.end_effector_pose())

    def min_distance(self, margin: float = 0.01) -> float:
        """Smallest closest-point distance between the object (with its hand or gripper)
        and the target or the table, metres (``margin`` if all are farther)."""
        return self.contact.min_distance(margin)

    def in_contact(self) -> bool:
        """True when the object (or its holder) interpenetrates the target or the table."""
        return self.contact.in_contact()

    def move_object(self, pose: Pose3D, max_step: float = 1e-3) -> MoveResult:
        """Move the held object toward ``pose`` in increments (<= ``max_step`` for any point),
        stopping before an increment would interpenetrate (the hand's version of
        ``robot.move_to``)."""
        if self._robot is not None:
            return self._robot.move_to(pose)
        start = self._object_pose
        n = n_increments(start, pose, self.object_radius, max_step)
        last = start
        for i, step in enumerate(interpolate_poses(start, pose, n)):
            self.set_object_pose(step)
            if self.in_contact():
                self.set_object_pose(last)
                return MoveResult(False, True, last, "contact", i)
            last = step
        return MoveResult(True, False, last, "reached", n)

    # ------------------------------------------------------------------ success, rendering
    def is_success(self) -> bool:
        """The geometric success predicate on the true poses."""
        return bool(task_success(self.spec, self.instance, self.object_pose(), self._target_pose))

    def goal_error(self) -> tuple[float, float]:
        """Distance of the object from the goal: position (m), angle (rad)."""
        return pose_error(self.object_pose(), self.goal_pose())

    def observe(self, phase: float | None = None) -> Observation:
        """Render every camera and compute the frame's ground truth."""
        images, masks = self.renderer.frames()
        b = self.scene.require()
        truth = frame_truth(
            self.renderer.render_cameras,
            masks,
            b.object_geometry,
            self.object_pose(),
            b.target_geometry,
            self._target_pose,
            self.is_success(),
            phase,
            self.spec.symmetry_order,
        )
        return Observation(images, masks, truth)

    def add_picture(self, key: str, image: np.ndarray, origin, edge_u, edge_v) -> int:
        """A flat printed picture (a single-sided quad textured with ``image``, RGB uint8,
        its columns along ``edge_u`` and its rows along ``-edge_v``), in its body frame at
        ``origin`` (metres). Returns the body id; move it with
        ``client.resetBasePositionAndOrientation``."""
        with native_output_silenced():
            return self.scene.add_picture(key, image, origin, edge_u, edge_v)

    def render_camera(self, cam: PinholeCamera, supersample: int = 1) -> np.ndarray:
        """One RGB frame (H, W, 3) uint8 of any camera ``cam`` with the sensor of the spec
        camera of its name, drawn at ``supersample`` times the size and area-averaged
        (:meth:`~taskverify.world.rendering.Renderer.render_camera`)."""
        return self.renderer.render_camera(cam, supersample)

    def seed_sensor(self, seed) -> None:
        """Re-seed the sensor noise of :meth:`render`, :meth:`observe` and
        :meth:`render_camera`."""
        self.renderer.seed(seed)

    def render(self) -> dict[str, np.ndarray]:
        """One RGB frame per camera, (H, W, 3) uint8."""
        return self.renderer.frames()[0]

    def ground_truth(self) -> dict[str, Any]:
        """The current frame's ``truth`` dict (renders the label masks)."""
        return self.observe().truth
