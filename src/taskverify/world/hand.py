"""A simple human-hand proxy that holds the object in demonstrations.

The hand is rigidly attached to the object, on its upper part (the side away from the
target when the task is done): a palm on top, four fingers down one side, the thumb on the
other (or on top of a wide object) and a forearm in a sleeve going up and back toward the
person, who stands at the far side of the table (+x). It partly occludes the object, as a
real hand does, and it never reaches below the upper half of the object, so it does not
touch the target when the task is done.

Its geometry is a :class:`~taskverify.world.shapes.PartGeometry` in the **object** frame,
with roles ``"color"`` (skin) and ``"color2"`` (sleeve).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.world.shapes import PartGeometry, Primitive, primitive_hull_points

FINGER_RADIUS = 0.0075
PERSON_DIRECTION = np.array([1.0, 0.0, 0.0])  # where the person stands, seen from the table


def hand_geometry(
    obj: PartGeometry, up_obj: np.ndarray, toward_obj: np.ndarray, finger_fraction: float = 0.35
) -> PartGeometry:
    """Hand proxy around ``obj``, in the object frame.

    Parameters
    ----------
    obj : PartGeometry
        The held object.
    up_obj : array (3,)
        World up at the task's goal, in the object frame (the hand holds the upper side).
    toward_obj : array (3,)
        Direction toward the person, in the object frame (the forearm's side).
    finger_fraction : float
        Fingers reach down at most this fraction of the object's height.
    """
    z = np.asarray(up_obj, float)
    z /= np.linalg.norm(z)
    x = np.asarray(toward_obj, float) - np.dot(toward_obj, z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)  # hand frame -> object frame
    grasp = obj.grasp_point(z)
    pts = np.concatenate([primitive_hull_points(p) for p in obj.primitives])
    local = (pts - grasp) @ R  # object points in the hand frame (z <= 0)
    lo, hi = local.min(axis=0), local.max(axis=0)
    height = float(-lo[2])
    x_near = float(hi[0])  # object face toward the person
    x_far = float(lo[0])
    r = FINGER_RADIUS
    finger_len = float(min(0.045, finger_fraction * height))
    span_x = min(x_near, x_far + 0.075)  # the palm covers at most 7.5 cm of a wide object
    prims: list[tuple[str, np.ndarray, Rotation, tuple[float, ...], str]] = []
    palm_lo = np.array([x_far - 2 * r - 0.001, -0.034, 0.001])
    palm_hi = np.array([span_x + 0.025, 0.034, 0.020])
    prims.append(
        (
            "box",
            (palm_lo + palm_hi) / 2,
            Rotation.identity(),
            tuple(((palm_hi - palm_lo) / 2).tolist()),
            "color",
        )
    )
    # four fingers down the far face
    ys = np.clip(np.array([-0.024, -0.008, 0.008, 0.024]), lo[1] - 0.02, hi[1] + 0.02)
    for i, yf in enumerate(ys):
        length = finger_len * (0.85, 1.0, 0.95, 0.8)[i]
        c = np.array([x_far - r - 0.0005, yf, 0.012 - length / 2.0])
        prims.append(("capsule", c, Rotation.identity(), (r, max(length - 2 * r, 0.004)), "color"))
    # the thumb: down the near face of a narrow object, on top of a wide one
    if x_near <= x_far + 0.075:
        length = 0.8 * finger_len
        c = np.array([x_near + r + 0.0005, 0.012, 0.010 - length / 2.0])
        prims.append(
            ("capsule", c, Rotation.identity(), (r * 1.1, max(length - 2 * r, 0.004)), "color")
        )
    else:
        c = np.array([span_x + 0.02, 0.045, r + 0.0005])
        prims.append(
            ("capsule", c, Rotation.from_euler("y", math.pi / 2), (r * 1.1, 0.03), "color")
        )
    # wrist and forearm (in a sleeve), rising toward the person
    elev = math.radians(50.0)
    d = np.array([math.cos(elev), 0.0, math.sin(elev)])
    rot = Rotation.from_euler("y", math.pi / 2 - elev)  # capsule z -> d
    wrist = np.array([palm_hi[0] + 0.015, 0.0, 0.02])
    prims.append(("capsule", wrist + d * 0.015, rot, (0.022, 0.02), "color"))
    prims.append(("capsule", wrist + d * 0.14, rot, (0.029, 0.18), "color2"))
    out = []
    for kind, c, rot_h, size, role in prims:
        pos = grasp + R @ c
        q = (Rotation.from_matrix(R) * rot_h).as_quat()
        out.append(Primitive(kind, tuple(pos.tolist()), tuple(q.tolist()), size, role))
    return PartGeometry(tuple(out), tuple(grasp.tolist()), tuple(z.tolist()))


SKIN_TONES = (
    (0.93, 0.76, 0.64),
    (0.85, 0.66, 0.52),
    (0.72, 0.53, 0.40),
    (0.55, 0.38, 0.27),
    (0.40, 0.27, 0.19),
)


def sample_hand_colors(rng: np.random.Generator) -> dict[str, tuple[float, float, float]]:
    """Skin and sleeve colours for one episode."""
    skin = np.asarray(SKIN_TONES[int(rng.integers(len(SKIN_TONES)))]) * rng.uniform(0.95, 1.05)
    sleeve = rng.uniform(0.1, 0.8, 3)
    return {"color": tuple(np.clip(skin, 0, 1).tolist()), "color2": tuple(sleeve.tolist())}
