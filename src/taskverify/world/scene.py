"""The simulated cell's scene, without PyBullet: the table's extent, the conditions and
the look each draws (:class:`SceneStyle`), and the spec's cameras.

Conditions (docs/design.md §3.1) and what they vary are described in
:mod:`taskverify.world.sim`, which builds the scene from these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.errors import InputError
from taskverify.geometry.camera import PinholeCamera
from taskverify.tasks.spec import Instance, TaskSpec, require_simulator
from taskverify.world import textures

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
