"""The robot's two-finger gripper: its geometry around the held object and the grasp.

The robot holds the object rigidly at its upper end (the side away from the target when
the task is done), as the hand proxy of :mod:`taskverify.world.hand` does in
demonstrations. Both are :class:`~taskverify.world.shapes.PartGeometry` in the **object**
frame; the gripper's roles are ``"color"`` (palm) and ``"color2"`` (fingers).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.world.shapes import PartGeometry, Primitive, primitive_hull_points

GRIPPER_PALM = 0.032  # gripper palm thickness between flange and object, metres


def gripper_geometry(obj: PartGeometry, up_obj: np.ndarray) -> tuple[PartGeometry, np.ndarray]:
    """A two-finger gripper holding ``obj`` at its upper end, and the flange-to-object
    transform (4, 4).

    The gripper's palm sits between the flange and the object's grasp point; its two
    fingers pinch the top of the object from either side. Both are in the object frame.

    Parameters
    ----------
    obj : PartGeometry
        The held object.
    up_obj : array (3,)
        World up at the task's goal, in the object frame (the gripper holds the upper side).
    """
    z = np.asarray(up_obj, float) / np.linalg.norm(up_obj)
    axes = np.eye(3)
    x = axes[int(np.argmin(np.abs(axes @ z)))]
    x = x - np.dot(x, z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)  # gripper frame -> object frame
    grasp = obj.grasp_point(z)
    pts = np.concatenate([primitive_hull_points(p) for p in obj.primitives])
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
