"""The simulated cell's scene: what it is (the table's extent, the conditions and the look
each draws, :class:`SceneStyle`, the spec's cameras) and the PyBullet bodies that dress it
(:class:`SceneBodies`: the room, the table, the task instance, clutter, markers, pictures).

The description needs no simulator; :class:`SceneBodies` works on a PyBullet client it is
given, so importing this module does not import PyBullet. Conditions (docs/design.md §3.1)
and what they vary are described in :mod:`taskverify.world.sim`, whose world composes the
bodies with :mod:`~taskverify.world.contact` and :mod:`~taskverify.world.rendering`.
"""

from __future__ import annotations

import math
import os
import tempfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.errors import InputError
from taskverify.geometry.camera import PinholeCamera
from taskverify.tasks.spec import Instance, Part, TaskSpec, require_simulator
from taskverify.world import textures
from taskverify.world.gripper import gripper_geometry
from taskverify.world.hand import PERSON_DIRECTION, hand_geometry
from taskverify.world.shapes import (
    PartGeometry,
    build_body,
    build_quad,
    part_geometry,
    primitive_hull_points,
)
from taskverify.world.truth import MASK_LABELS

CONDITIONS = ("same", "background", "novel", "camera")
TABLE_X = (-0.30, 1.20)
TABLE_Y = (-0.70, 0.70)
TABLE_THICKNESS = 0.04
FLOOR_Z = -0.76
TRAINING_LIGHT = np.array([0.45, -0.30, 1.0])


@dataclass(frozen=True)
class SceneStyle:
    """Everything about a scene's look that a condition varies (drawn from a seed)."""

    cloth: str  # cloth kind, "training" or "image:<path>"
    light_direction: tuple[float, float, float]
    light_color: tuple[float, float, float]
    ambient: float
    diffuse: float
    specular: float
    wall_color: tuple[float, float, float]
    clutter: int
    camera_tilt_deg: float  # 0 unless condition "camera"
    seed: int = 0


def check_condition(condition: str) -> str:
    """``condition`` if it is one of ``CONDITIONS``, else InputError (``--condition``)."""
    if condition not in CONDITIONS:
        raise InputError(
            "--condition", f"unknown condition {condition!r}; conditions are {list(CONDITIONS)}"
        )
    return condition


def condition_instances(spec: TaskSpec, condition: str) -> list[Instance]:
    """The instances a trial under ``condition`` uses: the novel ones for ``novel``, the
    learned ones otherwise (evaluation recordings use every instance in any condition)."""
    check_condition(condition)
    return spec.instances_in("novel" if condition == "novel" else "learned")


def sample_style(
    condition: str, rng: np.random.Generator, backgrounds: tuple[str, ...] = ()
) -> SceneStyle:
    """Draw the look of a scene for ``condition`` (see the module docstring)."""
    check_condition(condition)
    training = condition in ("same", "camera")
    if training:
        d = TRAINING_LIGHT / np.linalg.norm(TRAINING_LIGHT) + rng.normal(0, 0.06, 3)
        ambient, diffuse = rng.uniform(0.55, 0.62), rng.uniform(0.40, 0.48)
        color = (1.0, 1.0, 1.0)
        cloth = "training"
        wall = (0.78, 0.78, 0.74)
        clutter = 0
    else:
        az, el = rng.uniform(-math.pi, math.pi), rng.uniform(math.radians(30), math.radians(75))
        d = np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
        ambient, diffuse = rng.uniform(0.38, 0.65), rng.uniform(0.30, 0.60)
        color = tuple(np.clip(rng.normal(1.0, 0.06, 3), 0.8, 1.0).tolist())
        if backgrounds and rng.random() < 0.7:
            cloth = "image:" + backgrounds[int(rng.integers(len(backgrounds)))]
        else:
            cloth = textures.CLOTHS[int(rng.integers(len(textures.CLOTHS)))]
        wall = tuple(rng.uniform(0.4, 0.9, 3).tolist())
        clutter = int(rng.integers(3, 7))
    tilt = float(rng.uniform(2.0, 4.0)) if condition == "camera" else 0.0
    return SceneStyle(
        cloth=cloth,
        light_direction=tuple((d / np.linalg.norm(d)).tolist()),
        light_color=color,
        ambient=float(ambient),
        diffuse=float(diffuse),
        specular=float(rng.uniform(0.02, 0.08)),
        wall_color=wall,
        clutter=clutter,
        camera_tilt_deg=tilt,
        seed=int(rng.integers(2**31)),
    )


def spec_cameras(spec: TaskSpec, size: tuple[int, int] | None = None) -> dict[str, PinholeCamera]:
    """The nominal calibration of the spec's cameras (optionally at another image size);
    InputError for a spec without the simulator fields (:func:`require_simulator`)."""
    require_simulator(spec)
    out = {}
    for c in spec.cameras:
        w, h = size if size is not None else (c.width, c.height)
        out[c.name] = PinholeCamera.look_at(
            c.name, c.eye, c.look_at, fov_y_deg=c.fov_y_deg, width=w, height=h
        )
    return out


def bump_camera(cam: PinholeCamera, angle_deg: float, rng: np.random.Generator) -> PinholeCamera:
    """The camera rotated by ``angle_deg`` about a random axis through its optical centre."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    dR = Rotation.from_rotvec(np.radians(angle_deg) * axis).as_matrix()
    R = dR @ cam.R
    return cam.with_extrinsics(R, -R @ cam.center)


@dataclass
class InstanceBodies:
    """The bodies of the loaded task instance and their geometry (part frames, metres).

    ``gripper_body`` is None without a robot; the hand body always exists (hidden below
    the floor when not shown).
    """

    instance: Instance
    object_geometry: PartGeometry
    target_geometry: PartGeometry
    hand_geometry: PartGeometry
    gripper_geometry: PartGeometry
    t_flange_object: np.ndarray  # the grasp: object pose in the robot's flange frame, (4, 4)
    goal: np.ndarray  # object pose in the target frame at the goal, (4, 4)
    object_body: int
    target_body: int
    hand_body: int
    gripper_body: int | None
    radius: float  # max distance of the object's solids from its origin, metres


class SceneBodies:
    """The PyBullet bodies of the cell, and the label each shows in the masks.

    Builds the static room at once (walls, the table with its legs and edges, a housing
    behind each camera and a stand under each world-mounted one) and dresses it with
    ``style``; the task instance, clutter, markers and pictures come and go. Poses of the
    instance's bodies are the world's business (:class:`~taskverify.world.sim.PyBulletWorld`
    and :class:`~taskverify.world.contact.Contact`); this class only creates, colours and
    removes bodies.

    Parameters
    ----------
    client : pybullet_utils.bullet_client.BulletClient
        The connected simulation.
    spec : TaskSpec
        The task (its cameras' mounts, instances, goal, clearance).
    cameras : dict of str to PinholeCamera
        Nominal calibration: where the camera housings go.
    style : SceneStyle
        The first look of the table and walls.

    Attributes
    ----------
    table : int
        The table top's body (the only static body the held object can touch).
    labels : array (n_bodies + 1,) uint8
        Mask label by PyBullet body id + 1 (index 0: no body), kept up to date by every
        method that adds or removes a labelled body.
    """

    def __init__(
        self, client, spec: TaskSpec, cameras: dict[str, PinholeCamera], style: SceneStyle
    ):
        self.client = client
        self.spec = spec
        self._textures: dict[str, int] = {}
        self.loaded: InstanceBodies | None = None
        self.clutter: list[int] = []
        self.markers: list[int] = []
        self.robot_body: int | None = None
        self._build_static(cameras)
        self.apply_style(style)
        self.update_labels()

    # ------------------------------------------------------------------ static scene
    def texture(self, key: str, make: Callable[[], np.ndarray]) -> int:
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
        vis = c.createVisualShape(c.GEOM_BOX, halfExtents=half, rgbaColor=[*rgb, 1.0])
        col = c.createCollisionShape(c.GEOM_BOX, halfExtents=half) if collision else -1
        return c.createMultiBody(0.0, col, vis, basePosition=((lo + hi) / 2).tolist())

    def _build_static(self, cameras: dict[str, PinholeCamera]) -> None:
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
            cam = cameras[spec_cam.name]
            back = cam.center - cam.R[2] * 0.05
            housing = np.array([0.025, 0.025, 0.02])
            self._box_body(back - housing, back + housing, (0.12, 0.12, 0.12))
            if spec_cam.mount == "world":
                self._box_body(
                    (back[0] - 0.012, back[1] - 0.012, z),
                    (back[0] + 0.012, back[1] + 0.012, back[2] - 0.02),
                    (0.2, 0.2, 0.22),
                )

    def apply_style(self, style: SceneStyle) -> None:
        """Dress the table top with ``style``'s cloth and paint the walls."""
        c = self.client
        if style.cloth == "training":
            tex = self.texture("training", textures.training_cloth)
        elif style.cloth.startswith("image:"):
            path = style.cloth[len("image:") :]
            rng = np.random.default_rng(style.seed)

            def make():
                from taskverify.dataset.io import read_image

                return textures.image_cloth(read_image(path), rng)

            tex = self.texture(f"{style.cloth}:{style.seed}", make)
        else:
            rng = np.random.default_rng(style.seed)
            tex = self.texture(
                f"{style.cloth}:{style.seed}", lambda: textures.cloth_texture(style.cloth, rng)
            )
        c.changeVisualShape(self.table, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])
        for w in self.walls:
            c.changeVisualShape(w, -1, rgbaColor=[*style.wall_color, 1.0])

    # ------------------------------------------------------------------ instances
    def require(self) -> InstanceBodies:
        """The loaded instance's bodies; RuntimeError before the world's first reset."""
        if self.loaded is None:
            raise RuntimeError("call reset() first")
        return self.loaded

    def load_instance(self, inst: Instance, goal: np.ndarray, gripper: bool) -> InstanceBodies:
        """Build ``inst``'s object, target and hand proxy (and, with ``gripper``, the
        robot's gripper), replacing the instance loaded before; kept if it is ``inst``.

        Parameters
        ----------
        inst : Instance
            The task instance.
        goal : array (4, 4)
            The object's pose in the target frame when the task is done (where the hand
            and gripper hold it: on the side away from the target).
        gripper : bool
            Build the gripper (a robot holds the object).
        """
        if self.loaded is not None and self.loaded.instance.name == inst.name:
            return self.loaded
        self.unload_instance()
        where = f"{self.spec.source or self.spec.name}: {inst.name}"
        og = part_geometry(inst.object, where=f"{where}.object")
        tg = part_geometry(
            inst.target,
            mate=inst.object,
            clearance=float(self.spec.parameters.get("clearance", 0.0)),
            where=f"{where}.target",
        )
        r_goal = goal[:3, :3]
        up_obj = r_goal.T @ np.array([0.0, 0.0, 1.0])
        toward_obj = r_goal.T @ PERSON_DIRECTION
        hg = hand_geometry(og, up_obj, toward_obj)
        gg, t_fo = gripper_geometry(og, up_obj)
        ob = build_body(self.client, og, *self._part_colors(inst.object))
        tb = build_body(self.client, tg, *self._part_colors(inst.target))
        hb = build_body(self.client, hg, {"color": (0.9, 0.7, 0.6), "color2": (0.3, 0.3, 0.5)})
        gb = None
        if gripper:
            gb = build_body(
                self.client,
                gg,
                {"color": (0.25, 0.25, 0.27), "color2": (0.7, 0.7, 0.72)},
                collision=True,
            )
        pts = np.concatenate([primitive_hull_points(p) for p in og.primitives])
        radius = float(np.linalg.norm(pts, axis=1).max())
        self.loaded = InstanceBodies(inst, og, tg, hg, gg, t_fo, goal, ob, tb, hb, gb, radius)
        self.update_labels()
        return self.loaded

    def _part_colors(self, part: Part) -> tuple[dict[str, Any], dict[str, int]]:
        """Colours by role and, for a textured part, the texture of its ``color`` role."""
        colors = {
            "color": part.color,
            "color2": part.color2 or part.color,
            "support": (0.55, 0.42, 0.28),
        }
        tex = {}
        if part.texture != "plain":
            key = f"part:{part.texture}:{part.color}:{part.color2}"
            rng = np.random.default_rng(zlib.crc32(key.encode()))
            tex["color"] = self.texture(
                key, lambda: textures.part_texture(part.texture, part.color, part.color2, rng)
            )
        return colors, tex

    def unload_instance(self) -> None:
        """Remove the loaded instance's bodies (nothing if none is loaded)."""
        b = self.loaded
        if b is None:
            return
        for body in (b.object_body, b.target_body, b.hand_body, b.gripper_body):
            if body is not None:
                self.client.removeBody(body)
        self.loaded = None

    # ------------------------------------------------------------------ dressing
    def place_clutter(self, count: int, around: np.ndarray, rng: np.random.Generator) -> None:
        """Replace the clutter with ``count`` objects from ``pybullet_data/random_urdfs``,
        0.22-0.45 m from ``around`` (x, y) metres, on the table, each randomly tilted,
        scaled and coloured (one is skipped where 20 tries find no place on the table)."""
        for cb in self.clutter:
            self.client.removeBody(cb)
        self.clutter = []
        tx, ty = around
        for _ in range(count):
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
            self.clutter.append(body)
        self.update_labels()

    def clutter_positions(self) -> np.ndarray:
        """(x, y) of each clutter object's base, metres, shape (n, 2)."""
        pts = [self.client.getBasePositionAndOrientation(b)[0][:2] for b in self.clutter]
        return np.asarray(pts, float).reshape(-1, 2)

    def add_marker(self, position, radius: float, rgb) -> int:
        """A sphere of ``radius`` metres at ``position`` (3,) metres, labelled ``marker``."""
        c = self.client
        vis = c.createVisualShape(c.GEOM_SPHERE, radius=float(radius), rgbaColor=[*rgb, 1.0])
        body = c.createMultiBody(0.0, -1, vis, basePosition=list(map(float, position)))
        self.markers.append(body)
        self.update_labels()
        return body

    def remove_markers(self) -> None:
        """Remove every marker."""
        for b in self.markers:
            self.client.removeBody(b)
        self.markers = []
        self.update_labels()

    def add_picture(self, key: str, image: np.ndarray, origin, edge_u, edge_v) -> int:
        """A single-sided quad textured with ``image`` (see
        :meth:`~taskverify.world.sim.PyBulletWorld.add_picture`); its body id. Pictures are
        not labelled in the masks."""
        tex = self.texture(key, lambda: image)
        cell = max(0.02, float(np.linalg.norm(edge_u)) / 4)
        return build_quad(self.client, origin, edge_u, edge_v, (1, 1, 1), tex, cell=cell)

    def update_labels(self) -> None:
        """Recompute :attr:`labels` from the bodies that exist now."""
        n = self.client.getNumBodies()
        ids = [self.client.getBodyUniqueId(i) for i in range(n)]
        lut = np.zeros(max(ids, default=0) + 2, np.uint8)
        b = self.loaded
        if b is not None:
            lut[b.object_body + 1] = MASK_LABELS["object"]
            lut[b.target_body + 1] = MASK_LABELS["target"]
            lut[b.hand_body + 1] = MASK_LABELS["hand"]
            if b.gripper_body is not None:
                lut[b.gripper_body + 1] = MASK_LABELS["robot"]
        if self.robot_body is not None:
            lut[self.robot_body + 1] = MASK_LABELS["robot"]
        for cb in self.clutter:
            lut[cb + 1] = MASK_LABELS["clutter"]
        for mb in self.markers:
            lut[mb + 1] = MASK_LABELS["marker"]
        self.labels = lut
