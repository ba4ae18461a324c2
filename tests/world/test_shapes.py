"""Part geometry: frames, hole sizing and the round hole's ring (pure NumPy)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.tasks import load_task
from taskverify.tasks.spec import Part
from taskverify.world.shapes import part_geometry, primitive_hull_points


def _inst(task, name):
    spec = load_task(task)
    return spec, spec.instance(name)


def test_box_and_cylinder_frames_are_bottom_centres():
    _, inst = _inst("insertion", "red_square_peg")
    g = part_geometry(inst.object)
    lo, hi = g.aabb()
    np.testing.assert_allclose(lo, [-0.015, -0.015, 0.0], atol=1e-12)
    np.testing.assert_allclose(hi, [0.015, 0.015, 0.1], atol=1e-12)
    assert g.centre == pytest.approx((0.0, 0.0, 0.05))
    assert g.axis == (0.0, 0.0, 1.0)  # the long axis
    _, inst = _inst("insertion", "blue_round_peg")
    lo, hi = part_geometry(inst.object).aabb()
    assert lo[2] == pytest.approx(0.0) and hi[2] == pytest.approx(0.11)


def test_square_hole_is_peg_plus_twice_the_clearance():
    spec, inst = _inst("insertion", "orange_flat_peg")  # a 40 x 22 mm peg
    c = spec.parameters["clearance"]
    g = part_geometry(inst.target, mate=inst.object, clearance=c)
    # the hole: the free region around the axis at mid-depth, probed along x and y
    walls = [p for p in g.primitives if p.position[2] > 0]
    inner_x = min(abs(p.position[0]) - p.size[0] for p in walls if abs(p.position[0]) > 0.01)
    inner_y = min(abs(p.position[1]) - p.size[1] for p in walls if abs(p.position[1]) > 0.01)
    assert 2 * inner_x == pytest.approx(0.040 + 2 * c, abs=1e-9)
    assert 2 * inner_y == pytest.approx(0.022 + 2 * c, abs=1e-9)
    # frame at the bottom of the hole: the slab's top is z = 0, the block's top hole_depth
    lo, hi = g.aabb()
    assert hi[2] == pytest.approx(inst.target.params["hole_depth"])
    assert lo[2] == pytest.approx(inst.target.params["hole_depth"] - inst.target.params["size"][2])


def test_round_hole_ring_is_tangent_to_the_hole_circle():
    spec, inst = _inst("insertion", "blue_round_peg")
    c = spec.parameters["clearance"]
    g = part_geometry(inst.target, mate=inst.object, clearance=c)
    radius = inst.object.params["radius"] + c
    # every solid above the hole bottom keeps out of the hole's circle, and the ring's
    # inner faces touch it
    closest = []
    for p in g.primitives:
        if p.position[2] <= 0:
            continue
        pts = primitive_hull_points(p)
        # the face nearest the axis: distance of the box to the z axis, sampled densely
        t = np.linspace(0, 1, 60)
        corners = pts[:, :2]
        edges = [
            corners[i] + (corners[j] - corners[i]) * t[:, None]
            for i in range(8)
            for j in range(8)
            if i < j
        ]
        d = np.min(np.linalg.norm(np.concatenate(edges), axis=1))
        closest.append(d)
    assert min(closest) == pytest.approx(radius, abs=2e-4)
    assert min(closest) >= radius - 1e-9


def test_tray_strip_and_plier_frames():
    _, inst = _inst("toolbox", "red_toolbox")
    lo, hi = part_geometry(inst.target).aabb()
    assert hi[2] == pytest.approx(0.0)  # the rim
    assert lo[2] < -0.04
    _, inst = _inst("plier_strip", "red_plier_yellow_strip")
    lo, hi = part_geometry(inst.target).aabb()
    assert hi[2] == pytest.approx(0.0)  # the strip's top face
    g = part_geometry(inst.object)
    jaws = [p for p in g.primitives if p.role == "color" and p.kind == "box"]
    assert len(jaws) == 2
    half = inst.object.params["opening"] / 2
    lj = inst.object.params["jaw_length"]
    for jaw in jaws:
        pts = primitive_hull_points(jaw)
        tip = pts[np.argmax(pts[:, 0])]
        # each jaw ends at x ~ 0, its inner tip at +-lj sin(opening / 2)
        inner = pts[np.argmin(np.abs(pts[:, 1]) + 10 * np.abs(pts[:, 0]))]
        assert abs(tip[0]) < 0.006
        assert abs(abs(inner[1]) - lj * math.sin(half)) < 0.002
    assert np.allclose(g.axis, (1, 0, 0))


def test_hole_that_leaves_no_wall_is_refused():
    block = Part(
        "hole_block",
        {"size": (0.035, 0.035, 0.05), "hole": "square", "hole_depth": 0.03},
        (0.5, 0.5, 0.5),
    )
    peg = Part("box", {"size": (0.03, 0.03, 0.1)}, (1, 0, 0))
    with pytest.raises(InputError, match="no wall"):
        part_geometry(block, mate=peg, clearance=0.001)
    deep = Part(
        "hole_block",
        {"size": (0.1, 0.1, 0.03), "hole": "square", "hole_depth": 0.03},
        (0.5, 0.5, 0.5),
    )
    with pytest.raises(InputError, match="hole_depth"):
        part_geometry(deep, mate=peg, clearance=0.001)
