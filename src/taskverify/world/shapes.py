"""Procedural part geometry: each shape of the task-spec vocabulary as boxes and cylinders.

A part is described once, in its own frame (the part frames of :mod:`taskverify.tasks.spec`),
as a list of :class:`Primitive` solids. The same description builds the PyBullet body
(collision and visual shapes, :func:`build_body`), the analytic silhouettes used for the
visible fraction (:func:`primitive_hull_points`), the grasp point and the two labels every
part carries:

* its **centre**: the 3-D point labelled as the part's image centre ``(x, y)``; the centre
  of the part's main solid (the middle of a peg's axis, of a block, of a tray, of a strip;
  for the plier the centre of its bounding box, between the pivot and the handle ends);
* its **principal axis**: the unit 3-D direction whose image gives ``theta``: the long
  axis (a peg's own axis, a block's, tray's or strip's x, the plier's x along the jaws).

Concave shapes are compounds of boxes: a ``hole_block`` with a square hole is a bottom slab
and four walls; a round hole is a ring of 16 boxes whose inner faces are tangent to the
hole's circle, framed by four boxes out to the block's edge. The hole is sized from the peg
(the ``mate``): its width is the peg's width plus ``2 * clearance`` in each direction, so a
peg fits only when aligned within the clearance.

Everything here but :func:`build_body` is pure NumPy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.errors import InputError
from taskverify.tasks.spec import Part, require_simulator

RING_BOXES = 16  # boxes in the ring that makes a round hole
SUPPORT_HEIGHT = 0.030  # height of the strip's supports above the table, metres
SUPPORT_COLOR = (0.55, 0.42, 0.28)  # the strip's wooden supports
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Primitive:
    """One convex solid of a part, in the part frame.

    Attributes
    ----------
    kind : str
        ``"box"``, ``"cylinder"`` (axis along its local z) or ``"capsule"`` (the same, with
        hemispherical ends; only the hand proxy uses it).
    position : tuple of 3 floats
        Centre in the part frame, metres.
    quaternion : tuple of 4 floats
        Orientation in the part frame, ``(x, y, z, w)``.
    size : tuple of floats
        Box: half extents ``(hx, hy, hz)``; cylinder and capsule: ``(radius, length)``
        (the capsule's length excludes its caps), metres.
    role : str
        Which colour it takes: ``"color"``, ``"color2"`` (the part's secondary colour, its
        main colour when it has none) or ``"support"`` (the strip's supports).
    """

    kind: str
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    size: tuple[float, ...]
    role: str = "color"


@dataclass(frozen=True)
class PartGeometry:
    """A part's solids plus its labelled centre and principal axis (part frame, metres)."""

    primitives: tuple[Primitive, ...]
    centre: tuple[float, float, float]
    axis: tuple[float, float, float]

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds of all solids in the part frame: ``(lo, hi)``, each (3,)."""
        pts = np.concatenate([primitive_hull_points(p) for p in self.primitives])
        return pts.min(axis=0), pts.max(axis=0)

    def grasp_point(self, up: np.ndarray) -> np.ndarray:
        """Where a hand or gripper holds the part: the middle of the bounding-box face
        farthest along ``up`` (a direction in the part frame), shape (3,), metres."""
        lo, hi = self.aabb()
        up = np.asarray(up, float)
        k = int(np.argmax(np.abs(up)))
        g = (lo + hi) / 2.0
        g[k] = hi[k] if up[k] > 0 else lo[k]
        return g

    def lowest(self, rotation: Rotation) -> float:
        """Lowest world z of the part's solids when the part frame has ``rotation`` and its
        origin is at z = 0 (so a part rests on a table at height h with origin z = h - it)."""
        pts = np.concatenate([primitive_hull_points(p) for p in self.primitives])
        return float(rotation.apply(pts)[:, 2].min())


# ----------------------------------------------------------------------------- helpers
def _yaw(angle: float) -> tuple[float, float, float, float]:
    return tuple(Rotation.from_euler("z", angle).as_quat().tolist())  # type: ignore[return-value]


def _box(lo, hi, role: str = "color", yaw: float | None = None) -> Primitive:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre = (lo + hi) / 2.0
    half = (hi - lo) / 2.0
    if np.any(half <= 0):
        raise ValueError(f"degenerate box {lo} .. {hi}")
    q = _IDENTITY if yaw is None else _yaw(yaw)
    return Primitive("box", tuple(centre.tolist()), q, tuple(half.tolist()), role)


def _oriented_box(centre, half, yaw: float, role: str) -> Primitive:
    return Primitive(
        "box", tuple(float(c) for c in centre), _yaw(yaw), tuple(float(h) for h in half), role
    )


def primitive_hull_points(prim: Primitive, n_circle: int = 32) -> np.ndarray:
    """Points whose convex hull is the solid, in the part frame, shape (N, 3), metres."""
    r = Rotation.from_quat(prim.quaternion)
    if prim.kind == "box":
        h = np.asarray(prim.size, float)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        local = corners * h
    elif prim.kind in ("cylinder", "capsule"):
        radius, length = prim.size
        a = np.linspace(0.0, 2.0 * np.pi, n_circle, endpoint=False)
        ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], axis=1)
        half = length / 2.0 + (radius if prim.kind == "capsule" else 0.0)
        offset = np.array([0.0, 0.0, half])
        local = np.concatenate([ring + offset, ring - offset])
    else:
        raise ValueError(f"unknown primitive kind {prim.kind!r}")
    return r.apply(local) + np.asarray(prim.position, float)


def hole_footprint(
    mate: Part | None, hole: str, clearance: float, fallback_width: float
) -> tuple[float, float]:
    """Hole size for a peg: ``(width_x, width_y)`` for a square hole, ``(d, d)`` round.

    The hole is the peg's footprint plus ``2 * clearance`` across each direction; a box
    peg in a round hole uses its diagonal.
    """
    if mate is None:
        w = fallback_width + 2.0 * clearance
        return w, w
    if mate.shape == "box":
        sx, sy = float(mate.params["size"][0]), float(mate.params["size"][1])
        if hole == "round":
            d = math.hypot(sx, sy) + 2.0 * clearance
            return d, d
        return sx + 2.0 * clearance, sy + 2.0 * clearance
    if mate.shape == "cylinder":
        d = 2.0 * float(mate.params["radius"]) + 2.0 * clearance
        return d, d
    w = mate.width + 2.0 * clearance
    return w, w


# ----------------------------------------------------------------------------- shapes
def part_geometry(
    part: Part, *, mate: Part | None = None, clearance: float = 0.0, where: str = "part"
) -> PartGeometry:
    """The solids, centre and principal axis of ``part`` in its part frame.

    Parameters
    ----------
    part : Part
        A part of a task instance.
    mate : Part, optional
        For a ``hole_block``: the peg that goes in (sizes the hole).
    clearance : float
        Radial gap between peg and hole wall, metres (``parameters.clearance``).
    where : str
        Names the part in error messages (e.g. ``"insertion.toml: instances[0].target"``).
    """
    p = part.params
    if part.shape == "box":
        sx, sy, sz = p["size"]
        prims = (_box((-sx / 2, -sy / 2, 0.0), (sx / 2, sy / 2, sz)),)
        dims = np.array([sx, sy, sz])
        axis = np.eye(3)[int(np.argmax(dims))]
        return PartGeometry(prims, (0.0, 0.0, sz / 2.0), tuple(axis.tolist()))
    if part.shape == "cylinder":
        r, h = p["radius"], p["height"]
        prims = (Primitive("cylinder", (0.0, 0.0, h / 2.0), _IDENTITY, (r, h)),)
        return PartGeometry(prims, (0.0, 0.0, h / 2.0), (0.0, 0.0, 1.0))
    if part.shape == "hole_block":
        return _hole_block(part, mate, clearance, where)
    if part.shape == "tray":
        return _tray(part, where)
    if part.shape == "plier":
        return _plier(part)
    if part.shape == "strip":
        sx, sy, sz = p["size"]
        sup_w = min(0.02, sx / 6.0)
        sup_y = max(sy, 0.02) / 2.0 + 0.004
        xs = sx / 2.0 - sup_w / 2.0 - 0.005
        prims = [_box((-sx / 2, -sy / 2, -sz), (sx / 2, sy / 2, 0.0))]
        for s in (-1.0, 1.0):
            prims.append(
                _box(
                    (s * xs - sup_w / 2, -sup_y, -sz - SUPPORT_HEIGHT),
                    (s * xs + sup_w / 2, sup_y, -sz),
                    role="support",
                )
            )
        return PartGeometry(tuple(prims), (0.0, 0.0, -sz / 2.0), (1.0, 0.0, 0.0))
    raise InputError(None, f"no geometry for shape {part.shape!r}", where)


def check_buildable(spec, use: str = "the simulator") -> None:
    """Build the geometry of every instance's object and target of a task spec, without a
    simulator, so that a part that cannot be built (a hole that leaves no wall, a tray wall
    too thick) is refused before anything is recorded.

    Parameters
    ----------
    spec : TaskSpec
    use : str
        What needs the parts, for the message about a missing simulator field.

    Raises
    ------
    InputError
        Naming the spec file and the instance's part; or the first simulator field the spec
        lacks (:func:`~taskverify.tasks.require_simulator`: a real cell's spec builds
        nothing).
    """
    require_simulator(spec, use)
    clearance = float(spec.parameters.get("clearance", 0.0))
    source = spec.source or spec.name
    for i, inst in enumerate(spec.instances):
        where = f"instances[{i}]"
        try:
            part_geometry(inst.object, where=f"{where}.object")
            part_geometry(
                inst.target, mate=inst.object, clearance=clearance, where=f"{where}.target"
            )
        except InputError as exc:
            raise InputError(source, exc.problem, exc.field) from exc


def _hole_block(part: Part, mate: Part | None, clearance: float, where: str) -> PartGeometry:
    bx, by, bz = part.params["size"]
    hd = float(part.params["hole_depth"])
    kind = part.params["hole"]
    if hd >= bz:
        raise InputError(
            None, f"hole_depth {hd} must be less than the block height {bz}", f"{where}.hole_depth"
        )
    hx, hy = hole_footprint(mate, kind, clearance, 0.5 * min(bx, by))
    bottom = hd - bz  # z of the block's underside in the part frame
    prims: list[Primitive] = [_box((-bx / 2, -by / 2, bottom), (bx / 2, by / 2, 0.0))]
    if kind == "square":
        if hx >= bx - 0.004 or hy >= by - 0.004:
            raise InputError(
                None,
                f"the hole ({hx:.4f} x {hy:.4f} m) leaves no wall in a {bx} x {by} m block",
                f"{where}.size",
            )
        prims += [
            _box((hx / 2, -by / 2, 0.0), (bx / 2, by / 2, hd)),
            _box((-bx / 2, -by / 2, 0.0), (-hx / 2, by / 2, hd)),
            _box((-hx / 2, hy / 2, 0.0), (hx / 2, by / 2, hd)),
            _box((-hx / 2, -by / 2, 0.0), (hx / 2, -hy / 2, hd)),
        ]
    else:
        radius = hx / 2.0  # apothem of the ring's inner polygon = hole radius
        a = radius + 0.0005  # inner half-side of the square frame around the ring
        w = a * math.sqrt(2.0) - radius + 0.002  # ring thickness: covers the frame corners
        if radius + w >= min(bx, by) / 2.0 - 0.002:
            raise InputError(
                None,
                f"the round hole (diameter {hx:.4f} m) leaves no wall in a {bx} x {by} m block",
                f"{where}.size",
            )
        half_t = (radius + w) * math.tan(math.pi / RING_BOXES)
        for i in range(RING_BOXES):
            phi = 2.0 * math.pi * i / RING_BOXES
            c = (radius + w / 2.0) * np.array([math.cos(phi), math.sin(phi)])
            prims.append(
                _oriented_box((c[0], c[1], hd / 2.0), (w / 2.0, half_t, hd / 2.0), phi, "color")
            )
        prims += [
            _box((a, -by / 2, 0.0), (bx / 2, by / 2, hd)),
            _box((-bx / 2, -by / 2, 0.0), (-a, by / 2, hd)),
            _box((-a, a, 0.0), (a, by / 2, hd)),
            _box((-a, -by / 2, 0.0), (a, -a, hd)),
        ]
    axis = (1.0, 0.0, 0.0) if bx >= by else (0.0, 1.0, 0.0)
    return PartGeometry(tuple(prims), (0.0, 0.0, (hd + bottom) / 2.0), axis)


def _tray(part: Part, where: str) -> PartGeometry:
    sx, sy, sz = part.params["size"]
    w = float(part.params["wall"])
    if 2 * w >= min(sx, sy) or w >= sz:
        raise InputError(
            None, f"wall {w} is too thick for a {sx} x {sy} x {sz} m tray", f"{where}.wall"
        )
    prims = (
        _box((-sx / 2, -sy / 2, -sz), (sx / 2, sy / 2, -sz + w)),  # bottom
        _box((sx / 2 - w, -sy / 2, -sz + w), (sx / 2, sy / 2, 0.0)),
        _box((-sx / 2, -sy / 2, -sz + w), (-sx / 2 + w, sy / 2, 0.0)),
        _box((-sx / 2 + w, sy / 2 - w, -sz + w), (sx / 2 - w, sy / 2, 0.0)),
        _box((-sx / 2 + w, -sy / 2, -sz + w), (sx / 2 - w, -sy / 2 + w, 0.0)),
        # a carrying handle and latch on the bottom (outside), in the secondary colour
        _box((-sx / 6, -0.006, -sz - 0.010), (sx / 6, 0.006, -sz), role="color2"),
        _box((-0.012, -sy / 2 - 0.004, -sz * 0.6), (0.012, -sy / 2, -sz * 0.25), role="color2"),
    )
    axis = (1.0, 0.0, 0.0) if sx >= sy else (0.0, 1.0, 0.0)
    return PartGeometry(prims, (0.0, 0.0, -sz / 2.0), axis)


def _plier(part: Part) -> PartGeometry:
    p = part.params
    lj, lh = float(p["jaw_length"]), float(p["handle_length"])
    width, thick = float(p["width"]), float(p["thickness"])
    half = float(p["opening"]) / 2.0
    c, s_ = math.cos(half), math.sin(half)
    pivot = np.array([-lj * c, 0.0, 0.0])
    wj, wh = 0.45 * width, 0.6 * width
    prims: list[Primitive] = []
    for s in (-1.0, 1.0):
        d = np.array([c, s * s_, 0.0])
        n = np.array([-s_, s * c, 0.0])  # in-plane normal away from the plier's x axis
        # jaw: its inner face runs from the pivot to the tip at (0, s * lj * sin(half), 0)
        centre = pivot + d * lj / 2.0 + n * wj / 2.0
        prims.append(_oriented_box(centre, (lj / 2.0, wj / 2.0, thick / 2.0), s * half, "color"))
    spread = half / 2.0
    for s in (-1.0, 1.0):
        e = np.array([-math.cos(spread), s * math.sin(spread), 0.0])
        n = np.array([math.sin(spread), s * math.cos(spread), 0.0])  # away from the axis
        centre = pivot + e * (lh / 2.0 + 0.004) + n * wh * 0.3
        prims.append(
            _oriented_box(
                centre, (lh / 2.0, wh / 2.0, thick * 0.55), math.atan2(e[1], e[0]), "color2"
            )
        )
    prims.append(
        Primitive(
            "cylinder", tuple(pivot.tolist()), _IDENTITY, (0.55 * width, 1.15 * thick), "color"
        )
    )
    geom = PartGeometry(tuple(prims), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    lo, hi = geom.aabb()
    centre = ((lo[0] + hi[0]) / 2.0, 0.0, 0.0)
    return PartGeometry(tuple(prims), centre, (1.0, 0.0, 0.0))


# ----------------------------------------------------------------------------- PyBullet
MAX_SHAPES_PER_LINK = 16  # PyBullet's limit for createVisualShapeArray/CollisionShapeArray


def shape_slots(geometry: PartGeometry) -> list[tuple[int, int]]:
    """``(link_index, shape_index)`` of each primitive in the body :func:`build_body` makes
    (16 solids per link: the base is link -1, then links 0, 1, ...)."""
    n = MAX_SHAPES_PER_LINK
    return [(i // n - 1, i % n) for i in range(len(geometry.primitives))]


def build_body(
    client,
    geometry: PartGeometry,
    colors: dict[str, tuple[float, ...]],
    textures: dict[str, int] | None = None,
    collision: bool = True,
) -> int:
    """Create a static (kinematic) PyBullet body for ``geometry``; returns its unique id.

    Solids are grouped 16 per link (PyBullet's limit per shape array); extra links hang on
    the base by fixed joints at the identity, so every link frame is the part frame.

    Parameters
    ----------
    client : module-like
        A ``pybullet_utils.bullet_client.BulletClient`` (or the ``pybullet`` module).
    colors : dict role -> RGB or RGBA in [0, 1]
        Colour per primitive role (``"color"``, ``"color2"``, ``"support"``).
    textures : dict role -> texture id, optional
        Textures from ``loadTexture``; a textured primitive is drawn in white times its
        texture.
    collision : bool
        Give the body collision shapes (for contact queries).
    """
    import pybullet as p

    kinds = {"box": p.GEOM_BOX, "cylinder": p.GEOM_CYLINDER, "capsule": p.GEOM_CAPSULE}
    prims = geometry.primitives
    n = MAX_SHAPES_PER_LINK
    vis_ids, col_ids = [], []
    for start in range(0, len(prims), n):
        types, halves, radii, lengths, poss, orns = [], [], [], [], [], []
        for prim in prims[start : start + n]:
            types.append(kinds[prim.kind])
            if prim.kind == "box":
                halves.append(list(prim.size))
                radii.append(0.0)
                lengths.append(0.0)
            else:
                halves.append([0.0, 0.0, 0.0])
                radii.append(float(prim.size[0]))
                lengths.append(float(prim.size[1]))
            poss.append(list(prim.position))
            orns.append(list(prim.quaternion))
        vis_ids.append(
            client.createVisualShapeArray(
                shapeTypes=types,
                halfExtents=halves,
                radii=radii,
                lengths=lengths,
                visualFramePositions=poss,
                visualFrameOrientations=orns,
            )
        )
        col_ids.append(
            client.createCollisionShapeArray(
                shapeTypes=types,
                halfExtents=halves,
                radii=radii,
                lengths=lengths,
                collisionFramePositions=poss,
                collisionFrameOrientations=orns,
            )
            if collision
            else -1
        )
    k = len(vis_ids) - 1
    body = client.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col_ids[0],
        baseVisualShapeIndex=vis_ids[0],
        basePosition=[0, 0, -5],
        linkMasses=[0.0] * k,
        linkCollisionShapeIndices=col_ids[1:],
        linkVisualShapeIndices=vis_ids[1:],
        linkPositions=[[0, 0, 0]] * k,
        linkOrientations=[[0, 0, 0, 1]] * k,
        linkInertialFramePositions=[[0, 0, 0]] * k,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * k,
        linkParentIndices=[0] * k,
        linkJointTypes=[p.JOINT_FIXED] * k,
        linkJointAxis=[[0, 0, 1]] * k,
    )
    set_colors(client, body, geometry, colors, textures)
    return body


def set_colors(
    client,
    body: int,
    geometry: PartGeometry,
    colors: dict[str, tuple[float, ...]],
    textures: dict[str, int] | None = None,
) -> None:
    """(Re)colour a body made by :func:`build_body`, per primitive role."""
    textures = textures or {}
    for prim, (link, shape) in zip(geometry.primitives, shape_slots(geometry), strict=True):
        rgb = colors.get(prim.role) or colors["color"]
        tex = textures.get(prim.role)
        if tex is not None:
            client.changeVisualShape(
                body, link, shapeIndex=shape, textureUniqueId=tex, rgbaColor=[1.0, 1.0, 1.0, 1.0]
            )
        else:
            client.changeVisualShape(body, link, shapeIndex=shape, rgbaColor=[*rgb[:3], 1.0])


def build_quad(
    client,
    origin,
    edge_u,
    edge_v,
    rgb,
    texture: int | None = None,
    collision_box: tuple | None = None,
    cell: float = 0.3,
) -> int:
    """A single-sided rectangle (two triangles, facing ``edge_u x edge_v``), optionally
    textured (u along ``edge_u``); metres. It is tessellated into cells of about ``cell``.

    Rendering cost grows with the pixels drawn, so room surfaces are quads, not boxes.
    ``collision_box = (centre, half_extents)`` gives the body a box for contact queries
    (in the same body: PyBullet draws the collision shapes of a body without visuals).
    """
    import pybullet as p

    o, u, v = (np.asarray(a, float) for a in (origin, edge_u, edge_v))
    # a grid of cells: TinyRenderer scans each triangle's (screen-clipped) bounding box,
    # so big triangles that are mostly off-screen or hidden still cost a full screen
    nu = max(1, math.ceil(np.linalg.norm(u) / cell))
    nv = max(1, math.ceil(np.linalg.norm(v) / cell))
    verts, uvs, idx = [], [], []
    for i in range(nu + 1):
        for j in range(nv + 1):
            verts.append((o + u * i / nu + v * j / nv).tolist())
            uvs.append([i / nu, j / nv])
    for i in range(nu):
        for j in range(nv):
            a = i * (nv + 1) + j
            b, c, d = a + nv + 1, a + nv + 2, a + 1
            idx += [a, b, c, a, c, d]
    normal = np.cross(u, v)
    normal /= np.linalg.norm(normal)
    vis = client.createVisualShape(
        p.GEOM_MESH,
        vertices=verts,
        indices=idx,
        uvs=uvs,
        normals=[normal.tolist()] * len(verts),
        rgbaColor=[*rgb, 1.0],
    )
    col = -1
    if collision_box is not None:
        centre, half = collision_box
        col = client.createCollisionShape(
            p.GEOM_BOX, halfExtents=list(half), collisionFramePosition=list(centre)
        )
    body = client.createMultiBody(0.0, col, vis)
    if texture is not None:
        client.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1])
    return body
