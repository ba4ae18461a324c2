"""The PyBullet world: a table, a KUKA iiwa, a task instance, two calibrated cameras.

DIRECT mode, CPU TinyRenderer, frames of the cameras' size (400 x 320 by default) with a
label mask from the segmentation buffer. World frame: z up, the table top at z = 0, the
robot base at the origin on the table's near edge; targets stand around ``x = 0.6``.
Cameras are built from the spec's ``[[cameras]]`` (a ``robot_base`` camera's eye is in the
robot base frame, which is the world frame). Scenes are kinematic: poses are set, never
simulated, and contact is a closest-point query (penetration deeper than
:data:`PENETRATION` counts), so ground truth is exact.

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
import math
import os
import sys
import tempfile
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.geometry.camera import PinholeCamera
from taskverify.tasks.spec import Instance, TaskSpec, require_simulator
from taskverify.tasks.success import is_success as task_success
from taskverify.types import Pose3D
from taskverify.world import textures
from taskverify.world.hand import PERSON_DIRECTION, hand_geometry, sample_hand_colors
from taskverify.world.protocols import MoveResult
from taskverify.world.robot import KukaRobot, interpolate_poses, n_increments, pose_error
from taskverify.world.scene import (
    FLOOR_Z,
    TABLE_THICKNESS,
    TABLE_X,
    TABLE_Y,
    bump_camera,
    check_condition,
    sample_style,
    spec_cameras,
)
from taskverify.world.sensor import SensorStyle, apply_sensor
from taskverify.world.shapes import (
    PartGeometry,
    Primitive,
    build_body,
    build_quad,
    part_geometry,
    set_colors,
)
from taskverify.world.truth import MASK_LABELS, frame_truth

NEAR, FAR = 0.02, 6.0  # the renderer's clipping planes, metres
PENETRATION = -2e-4  # closest-point distance below which two bodies interpenetrate, metres
GRIPPER_PALM = 0.032  # gripper palm thickness between flange and object, metres


@dataclass
class Observation:
    """One frame: images and label masks per camera, and its ground truth."""

    images: dict[str, np.ndarray]
    masks: dict[str, np.ndarray]
    truth: dict[str, Any]


@dataclass
class _InstanceBodies:
    instance: Instance
    object_geometry: PartGeometry
    target_geometry: PartGeometry
    hand_geometry: PartGeometry
    gripper_geometry: PartGeometry
    t_flange_object: np.ndarray
    goal: np.ndarray  # object pose in the target frame at the goal, (4, 4)
    object_body: int
    target_body: int
    hand_body: int
    gripper_body: int | None
    radius: float  # max distance of the object's solids from its origin, metres
    extra: dict[str, Any] = field(default_factory=dict)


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
        self._p = p
        self._textures: dict[str, int] = {}
        self.backgrounds = tuple(str(b) for b in backgrounds)
        self.sensor_noise = sensor_noise
        self.shadows = shadows
        self._cameras = spec_cameras(spec, image_size)
        self._render_cameras = dict(self._cameras)
        self._bodies: _InstanceBodies | None = None
        self._clutter: list[int] = []
        self._markers: list[int] = []
        self._rng = np.random.default_rng(0)
        self._sensor_styles = {n: SensorStyle() for n in self._cameras}
        self._hand_visible = False
        self.condition = "same"
        self.style = sample_style("same", np.random.default_rng(0))
        self._target_pose = Pose3D(np.zeros(3))
        self._object_pose = Pose3D(np.zeros(3))
        self._build_static()
        self._robot = KukaRobot(self) if robot else None
        self._closed = False
        self._update_lut()

    # ------------------------------------------------------------------ protocol
    @property
    def cameras(self) -> dict[str, PinholeCamera]:
        """Nominal calibration, camera name -> PinholeCamera."""
        return dict(self._cameras)

    @property
    def render_cameras(self) -> dict[str, PinholeCamera]:
        """The cameras that actually render (differ from :attr:`cameras` under ``camera``)."""
        return dict(self._render_cameras)

    @property
    def robot(self) -> KukaRobot | None:
        return self._robot

    @property
    def instance(self) -> Instance:
        if self._bodies is None:
            raise RuntimeError("call reset() first")
        return self._bodies.instance

    @property
    def object_geometry(self) -> PartGeometry:
        return self._require().object_geometry

    @property
    def target_geometry(self) -> PartGeometry:
        return self._require().target_geometry

    @property
    def object_radius(self) -> float:
        return self._require().radius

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

    # ------------------------------------------------------------------ static scene
    def _texture(self, key: str, make) -> int:
        """Texture id for ``key``, made once by ``make()`` (an RGB uint8 image). PyBullet
        only loads textures from files: the PNG lives only until it is loaded."""
        if key not in self._textures:
            import cv2

            img = make()
            fd, path = tempfile.mkstemp(prefix="taskverify-texture-", suffix=".png")
            os.close(fd)
            try:
                cv2.imwrite(path, np.ascontiguousarray(img[..., ::-1]))
                self._textures[key] = self.client.loadTexture(path)
            finally:
                os.unlink(path)
        return self._textures[key]

    def _box_body(self, lo, hi, rgb, collision: bool = False) -> int:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        half = ((hi - lo) / 2).tolist()
        c = self.client
        vis = c.createVisualShape(self._p.GEOM_BOX, halfExtents=half, rgbaColor=[*rgb, 1.0])
        col = c.createCollisionShape(self._p.GEOM_BOX, halfExtents=half) if collision else -1
        return c.createMultiBody(0.0, col, vis, basePosition=((lo + hi) / 2).tolist())

    def _build_static(self) -> None:
        c = self.client
        x0, x1 = TABLE_X
        y0, y1 = TABLE_Y
        z, zt = FLOOR_Z, -TABLE_THICKNESS
        fx0, fx1, fy0, fy1, top = -1.5, 2.4, -2.0, 2.0, 1.6
        # walls facing in, down to the floor (the floor itself is never in view), as
        # single-sided quads
        wall = (0.78, 0.78, 0.78)
        self.walls = [
            build_quad(c, (fx1, fy0, z), (0, fy1 - fy0, 0), (0, 0, top - z), wall),
            build_quad(c, (fx0, fy1, z), (0, fy0 - fy1, 0), (0, 0, top - z), wall),
            build_quad(c, (fx0, fy0, z), (fx1 - fx0, 0, 0), (0, 0, top - z), wall),
            build_quad(c, (fx1, fy1, z), (fx0 - fx1, 0, 0), (0, 0, top - z), wall),
        ]
        half = [(x1 - x0) / 2, (y1 - y0) / 2, TABLE_THICKNESS / 2]
        self.table = build_quad(
            c,
            (x0, y0, 0.0),
            (x1 - x0, 0, 0),
            (0, y1 - y0, 0),
            (1, 1, 1),
            collision_box=([(x0 + x1) / 2, (y0 + y1) / 2, -TABLE_THICKNESS / 2], half),
        )
        edge = (0.35, 0.28, 0.22)
        build_quad(c, (x0, y0, zt), (x1 - x0, 0, 0), (0, 0, TABLE_THICKNESS), edge)
        build_quad(c, (x1, y1, zt), (x0 - x1, 0, 0), (0, 0, TABLE_THICKNESS), edge)
        build_quad(c, (x1, y0, zt), (0, y1 - y0, 0), (0, 0, TABLE_THICKNESS), edge)
        build_quad(c, (x0, y1, zt), (0, y0 - y1, 0), (0, 0, TABLE_THICKNESS), edge)
        for x in (x0 + 0.02, x1 - 0.06):
            for y in (y0 + 0.02, y1 - 0.06):
                self._box_body((x, y, z), (x + 0.04, y + 0.04, zt), (0.3, 0.25, 0.2))
        # camera housings (and a stand for world-mounted cameras), behind each camera
        for spec_cam in self.spec.cameras:
            cam = self._cameras[spec_cam.name]
            back = cam.center - cam.R[2] * 0.05
            housing = np.array([0.025, 0.025, 0.02])
            self._box_body(back - housing, back + housing, (0.12, 0.12, 0.12))
            if spec_cam.mount == "world":
                self._box_body(
                    (back[0] - 0.012, back[1] - 0.012, z),
                    (back[0] + 0.012, back[1] + 0.012, back[2] - 0.02),
                    (0.2, 0.2, 0.22),
                )
        self._apply_table_style()

    def _apply_table_style(self) -> None:
        style = self.style
        c = self.client
        if style.cloth == "training":
            tex = self._texture("training", textures.training_cloth)
        elif style.cloth.startswith("image:"):
            path = style.cloth[len("image:") :]
            rng = np.random.default_rng(style.seed)

            def make():
                from taskverify.dataset.io import read_image

                return textures.image_cloth(read_image(path), rng)

            tex = self._texture(f"{style.cloth}:{style.seed}", make)
        else:
            rng = np.random.default_rng(style.seed)
            tex = self._texture(
                f"{style.cloth}:{style.seed}", lambda: textures.cloth_texture(style.cloth, rng)
            )
        c.changeVisualShape(self.table, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])
        for w in self.walls:
            c.changeVisualShape(w, -1, rgbaColor=[*style.wall_color, 1.0])

    # ------------------------------------------------------------------ instances
    def _require(self) -> _InstanceBodies:
        if self._bodies is None:
            raise RuntimeError("call reset() first")
        return self._bodies

    def goal_relative(self) -> np.ndarray:
        """The object's pose in the target frame when the task is done, (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = Rotation.from_euler("xyz", self.spec.goal_rpy).as_matrix()
        m[:3, 3] = self.spec.goal_offset
        return m

    def _load_instance(self, inst: Instance) -> None:
        if self._bodies is not None and self._bodies.instance.name == inst.name:
            return
        self._unload_instance()
        where = f"{self.spec.source or self.spec.name}: {inst.name}"
        og = part_geometry(inst.object, where=f"{where}.object")
        tg = part_geometry(
            inst.target,
            mate=inst.object,
            clearance=float(self.spec.parameters.get("clearance", 0.0)),
            where=f"{where}.target",
        )
        goal = self.goal_relative()
        r_goal = goal[:3, :3]
        up_obj = r_goal.T @ np.array([0.0, 0.0, 1.0])
        toward_obj = r_goal.T @ PERSON_DIRECTION
        hg = hand_geometry(og, up_obj, toward_obj)
        gg, t_fo = gripper_geometry(og, up_obj)
        ob = build_body(self.client, og, *self._part_colors(inst.object, "object"))
        tb = build_body(self.client, tg, *self._part_colors(inst.target, "target"))
        hb = build_body(self.client, hg, {"color": (0.9, 0.7, 0.6), "color2": (0.3, 0.3, 0.5)})
        gb = None
        if self._robot is not None:
            gb = build_body(
                self.client,
                gg,
                {"color": (0.25, 0.25, 0.27), "color2": (0.7, 0.7, 0.72)},
                collision=True,
            )
            self._robot.attach(t_fo)
        pts = np.concatenate([_hull(p) for p in og.primitives])
        radius = float(np.linalg.norm(pts, axis=1).max())
        self._bodies = _InstanceBodies(inst, og, tg, hg, gg, t_fo, goal, ob, tb, hb, gb, radius)
        self._update_lut()

    def _part_colors(self, part, role: str):
        colors = {
            "color": part.color,
            "color2": part.color2 or part.color,
            "support": (0.55, 0.42, 0.28),
        }
        tex = {}
        if part.texture != "plain":
            key = f"part:{part.texture}:{part.color}:{part.color2}"
            rng = np.random.default_rng(zlib.crc32(key.encode()))
            tex["color"] = self._texture(
                key, lambda: textures.part_texture(part.texture, part.color, part.color2, rng)
            )
        return colors, tex

    def _unload_instance(self) -> None:
        b = self._bodies
        if b is None:
            return
        for body in (b.object_body, b.target_body, b.hand_body, b.gripper_body):
            if body is not None:
                self.client.removeBody(body)
        self._bodies = None

    def _update_lut(self) -> None:
        n = self.client.getNumBodies()
        ids = [self.client.getBodyUniqueId(i) for i in range(n)]
        lut = np.zeros(max(ids, default=0) + 2, np.uint8)
        b = self._bodies
        if b is not None:
            lut[b.object_body + 1] = MASK_LABELS["object"]
            lut[b.target_body + 1] = MASK_LABELS["target"]
            lut[b.hand_body + 1] = MASK_LABELS["hand"]
            if b.gripper_body is not None:
                lut[b.gripper_body + 1] = MASK_LABELS["robot"]
        if self._robot is not None:
            lut[self._robot.body + 1] = MASK_LABELS["robot"]
        for cb in self._clutter:
            lut[cb + 1] = MASK_LABELS["clutter"]
        for mb in self._markers:
            lut[mb + 1] = MASK_LABELS["marker"]
        self._lut = lut

    # ------------------------------------------------------------------ reset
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
        self._load_instance(inst)
        self.style = sample_style(condition, rng, self.backgrounds)
        self._apply_table_style()
        self._render_cameras = {
            n: bump_camera(c, self.style.camera_tilt_deg, rng) if self.style.camera_tilt_deg else c
            for n, c in self._cameras.items()
        }
        self._sensor_styles = {n: SensorStyle.sample(rng) for n in self._cameras}
        self._rng = np.random.default_rng(rng.integers(2**63))
        b = self._require()
        colors = sample_hand_colors(rng)
        set_colors(self.client, b.hand_body, b.hand_geometry, colors)
        self._hand_visible = (self._robot is None) if hand is None else bool(hand)
        if target_pose is None:
            target_pose = self.sample_target_pose(rng)
        elif not isinstance(target_pose, Pose3D):
            target_pose = self.resting_target_pose(*(float(v) for v in target_pose))
        self.set_target_pose(target_pose)
        self._place_clutter(rng)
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

    def _place_clutter(self, rng: np.random.Generator) -> None:
        for cb in self._clutter:
            self.client.removeBody(cb)
        self._clutter = []
        tx, ty = self._target_pose.position[:2]
        for _ in range(self.style.clutter):
            idx = int(rng.integers(0, 1000))
            path = f"random_urdfs/{idx:03d}/{idx:03d}.urdf"
            for _try in range(20):
                r = rng.uniform(0.22, 0.45)
                a = rng.uniform(-math.pi, math.pi)
                x, y = tx + r * math.cos(a), ty + r * math.sin(a)
                if TABLE_X[0] + 0.35 < x < TABLE_X[1] - 0.05 and abs(y) < TABLE_Y[1] - 0.05:
                    break
            else:
                continue
            q = Rotation.from_euler(
                "xyz",
                [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-math.pi, math.pi)],
            ).as_quat()
            body = self.client.loadURDF(
                path,
                [x, y, 0.5],
                q.tolist(),
                globalScaling=float(rng.uniform(0.7, 1.3)),
                useFixedBase=True,
            )
            lo, _hi = self.client.getAABB(body)
            self.client.resetBasePositionAndOrientation(
                body, [x, y, 0.5 - lo[2] + 0.0005], q.tolist()
            )
            rgb = textures._random_color(rng, 0.2, 0.95)
            self.client.changeVisualShape(body, -1, rgbaColor=[*rgb, 1.0])
            self._clutter.append(body)
        self._update_lut()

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
        t = (target_pose or self._target_pose).matrix() @ self._require().goal
        return Pose3D(t[:3, 3], Rotation.from_matrix(t[:3, :3]).as_quat())

    def approach_axis(self) -> np.ndarray:
        """Unit direction (world) along which the object moves away from the goal: the
        target's z axis (the final approach is straight down along it)."""
        return self._target_pose.matrix()[:3, 2].copy()

    def set_target_pose(self, pose: Pose3D) -> None:
        """Place the target at ``pose`` (world frame, its part frame)."""
        self._target_pose = pose
        self.client.resetBasePositionAndOrientation(
            self._require().target_body, pose.position.tolist(), pose.quaternion.tolist()
        )

    def set_object_pose(self, pose: Pose3D) -> None:
        """Place the object (and the hand holding it); no contact check. Without a robot only;
        with one, use ``robot.move_to``."""
        if self._robot is not None:
            raise RuntimeError("the object is held by the robot; use world.robot.move_to()")
        self._object_pose = pose
        b = self._require()
        pos, q = pose.position.tolist(), pose.quaternion.tolist()
        self.client.resetBasePositionAndOrientation(b.object_body, pos, q)
        hand_pos = pos if self._hand_visible else [0.0, 0.0, -5.0]
        self.client.resetBasePositionAndOrientation(b.hand_body, hand_pos, q)

    def add_marker(self, position, radius: float = 0.008, rgb=(1.0, 0.1, 0.8)) -> int:
        """Add a small sphere at ``position`` (3,) metres, labelled ``marker`` in the masks
        (a calibration target: its mask centroid is where the cameras see that point)."""
        vis = self.client.createVisualShape(
            self._p.GEOM_SPHERE, radius=float(radius), rgbaColor=[*rgb, 1.0]
        )
        body = self.client.createMultiBody(0.0, -1, vis, basePosition=list(map(float, position)))
        self._markers.append(body)
        self._update_lut()
        return body

    def remove_markers(self) -> None:
        for b in self._markers:
            self.client.removeBody(b)
        self._markers = []
        self._update_lut()

    def set_hand_visible(self, visible: bool) -> None:
        """Show or hide the hand proxy (no robot only); it follows the object."""
        self._hand_visible = bool(visible)
        if self._robot is None:
            self.set_object_pose(self._object_pose)

    @property
    def hand_visible(self) -> bool:
        return self._hand_visible

    def clutter_positions(self) -> np.ndarray:
        """(x, y) of each clutter object's base, metres, shape (n, 2)."""
        pts = [self.client.getBasePositionAndOrientation(b)[0][:2] for b in self._clutter]
        return np.asarray(pts, float).reshape(-1, 2)

    def sync_attached(self) -> None:
        """Move the object and gripper to the robot's flange (robot mode)."""
        b = self._require()
        pose = self._robot.end_effector_pose()
        pos, q = pose.position.tolist(), pose.quaternion.tolist()
        self.client.resetBasePositionAndOrientation(b.object_body, pos, q)
        if b.gripper_body is not None:
            self.client.resetBasePositionAndOrientation(b.gripper_body, pos, q)
        self.client.resetBasePositionAndOrientation(b.hand_body, [0.0, 0.0, -5.0], q)

    # ------------------------------------------------------------------ contact
    def _movers(self) -> list[int]:
        b = self._require()
        out = [b.object_body]
        if self._robot is not None and b.gripper_body is not None:
            out.append(b.gripper_body)
        elif self._hand_visible:
            out.append(b.hand_body)
        return out

    def min_distance(self, margin: float = 0.01) -> float:
        """Smallest closest-point distance between the object (with its hand or gripper)
        and the target or the table, metres (``margin`` if all are farther)."""
        b = self._require()
        best = margin
        for a in self._movers():
            for other in (b.target_body, self.table):
                for pt in self.client.getClosestPoints(a, other, margin):
                    best = min(best, pt[8])
        return float(best)

    def in_contact(self) -> bool:
        """True when the object (or its holder) interpenetrates the target or the table."""
        return self.min_distance(0.0) < PENETRATION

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

    def _render_raw(self, cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
        s = self.style
        light = np.asarray(s.light_direction)
        out = self.client.getCameraImage(
            cam.width,
            cam.height,
            viewMatrix=cam.gl_view_matrix(),
            projectionMatrix=cam.gl_projection_matrix(NEAR, FAR, pixel_center=0.0),
            lightDirection=(light * 3.0).tolist(),
            lightColor=list(s.light_color),
            lightDistance=3.0,
            shadow=1 if self.shadows else 0,
            lightAmbientCoeff=s.ambient,
            lightDiffuseCoeff=s.diffuse,
            lightSpecularCoeff=s.specular,
            renderer=self._p.ER_TINY_RENDERER,
        )
        w, h, rgba, _depth, seg = out
        rgb = np.asarray(rgba, np.uint8).reshape(h, w, 4)[..., :3]
        seg = np.asarray(seg, np.int64).reshape(h, w)
        labels = self._lut[np.clip(seg + 1, 0, len(self._lut) - 1)]
        return rgb, labels

    def observe(self, phase: float | None = None) -> Observation:
        """Render every camera and compute the frame's ground truth."""
        images, masks = {}, {}
        for name, cam in self._render_cameras.items():
            rgb, labels = self._render_raw(cam)
            images[name] = (
                apply_sensor(rgb, self._sensor_styles[name], self._rng)
                if self.sensor_noise
                else np.ascontiguousarray(rgb)
            )
            masks[name] = labels
        b = self._require()
        truth = frame_truth(
            self._render_cameras,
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
        tex = self._texture(key, lambda: image)
        cell = max(0.02, float(np.linalg.norm(edge_u)) / 4)
        with native_output_silenced():
            return build_quad(self.client, origin, edge_u, edge_v, (1, 1, 1), tex, cell=cell)

    def render_camera(self, cam: PinholeCamera, supersample: int = 1) -> np.ndarray:
        """One RGB frame (H, W, 3) uint8 of any camera ``cam`` with the sensor of the spec
        camera of its name. With ``supersample`` = n the scene is drawn at n times the size
        and area-averaged, as a sensor integrates light over each pixel (TinyRenderer
        samples one point per pixel, which leaves edges jagged)."""
        import cv2

        n = int(supersample)
        big = cam
        if n > 1:
            K = cam.K.copy()
            K[:2, :2] *= n
            K[:2, 2] = n * K[:2, 2] + (n - 1) / 2.0  # pixel centres of the small image
            big = PinholeCamera(cam.name, K, cam.R, cam.t, cam.width * n, cam.height * n)
        rgb, _ = self._render_raw(big)
        if n > 1:
            rgb = cv2.resize(rgb, cam.size, interpolation=cv2.INTER_AREA)
        if not self.sensor_noise:
            return np.ascontiguousarray(rgb)
        return apply_sensor(rgb, self._sensor_styles.get(cam.name, SensorStyle()), self._rng)

    def seed_sensor(self, seed) -> None:
        """Re-seed the sensor noise of :meth:`render`, :meth:`observe` and
        :meth:`render_camera`."""
        self._rng = np.random.default_rng(seed)

    def render(self) -> dict[str, np.ndarray]:
        """One RGB frame per camera, (H, W, 3) uint8."""
        out = {}
        for name, cam in self._render_cameras.items():
            rgb, _ = self._render_raw(cam)
            out[name] = (
                apply_sensor(rgb, self._sensor_styles[name], self._rng)
                if self.sensor_noise
                else np.ascontiguousarray(rgb)
            )
        return out

    def ground_truth(self) -> dict[str, Any]:
        """The current frame's ``truth`` dict (renders the label masks)."""
        return self.observe().truth


def _hull(prim: Primitive) -> np.ndarray:
    from taskverify.world.shapes import primitive_hull_points

    return primitive_hull_points(prim)


def gripper_geometry(obj: PartGeometry, up_obj: np.ndarray) -> tuple[PartGeometry, np.ndarray]:
    """A two-finger gripper holding ``obj`` at its upper end, and the flange-to-object
    transform (4, 4).

    The gripper's palm sits between the flange and the object's grasp point; its two
    fingers pinch the top of the object from either side. Both are in the object frame.
    """
    z = np.asarray(up_obj, float) / np.linalg.norm(up_obj)
    axes = np.eye(3)
    x = axes[int(np.argmin(np.abs(axes @ z)))]
    x = x - np.dot(x, z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)  # gripper frame -> object frame
    grasp = obj.grasp_point(z)
    pts = np.concatenate([_hull(p) for p in obj.primitives])
    local = (pts - grasp) @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    grip_depth = float(min(0.035, 0.35 * -lo[2]))
    half_y = float(max(abs(lo[1]), abs(hi[1])))
    finger_x = float(min(max(abs(lo[0]), abs(hi[0])), 0.02))
    boxes = [
        ((-0.035, -half_y - 0.02, 0.0005), (0.035, half_y + 0.02, GRIPPER_PALM), "color"),
        ((-finger_x, half_y + 0.0005, -grip_depth), (finger_x, half_y + 0.010, 0.0005), "color2"),
        ((-finger_x, -half_y - 0.010, -grip_depth), (finger_x, -half_y - 0.0005, 0.0005), "color2"),
    ]
    q = Rotation.from_matrix(R).as_quat()
    prims = []
    for blo, bhi, role in boxes:
        c = (np.asarray(blo) + np.asarray(bhi)) / 2
        half = (np.asarray(bhi) - np.asarray(blo)) / 2
        prims.append(
            Primitive(
                "box",
                tuple((grasp + R @ c).tolist()),
                tuple(q.tolist()),
                tuple(half.tolist()),
                role,
            )
        )
    geom = PartGeometry(tuple(prims), tuple(grasp.tolist()), tuple(z.tolist()))
    # flange frame: origin on top of the palm, z pointing into the object (down in the world)
    t_obj_flange = np.eye(4)
    t_obj_flange[:3, :3] = np.stack([x, -y, -z], axis=1)
    t_obj_flange[:3, 3] = grasp + z * GRIPPER_PALM
    return geom, np.linalg.inv(t_obj_flange)
