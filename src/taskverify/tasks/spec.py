"""Task specs: the TOML format and the validated spec it becomes.

A task spec is one TOML file (the built-in ones live beside this module; docs/design.md
§3.4 documents the format). Any place that takes a task name also takes a path to a user's
``.toml`` file. Every error names the file and the exact key, e.g.
``my_task.toml: instances[2].object.size: expected 3 positive numbers, got [0.1, 0.2]``.

Shape vocabulary (``shape`` key of an instance's ``object`` / ``target`` table; sizes in
metres, angles in radians, colours RGB in [0, 1]):

=============  =============================================================================
``box``        ``size = [x, y, z]``: a cuboid centred on its origin.
``cylinder``   ``radius``, ``height``: axis along the part's z.
``hole_block`` ``size = [x, y, z]``, ``hole = "square" | "round"``, ``hole_depth``: a block
               with a vertical hole from its top face; the hole's width is the object's
               width plus ``2 * parameters.clearance``.
``tray``       ``size = [x, y, z]``, ``wall``: an open box (one half of a toolbox).
``plier``      ``jaw_length``, ``handle_length``, ``width``, ``thickness``, ``opening``
               (angle between the jaws): jaws along the part's +x.
``strip``      ``size = [x, y, z]``: a flat strip resting on two small supports.
=============  =============================================================================

Part frames (what a pose of the part means): ``box`` and ``cylinder``: centre of the bottom
face; ``hole_block``: centre of the bottom of the hole; ``tray``: centre of the rim (the
open face), z toward the open side; ``plier``: midway between the jaw tips, x along the
jaws, jaws opening along y; ``strip``: centre of the strip's top face, x along it.

Every part also takes ``color = [r, g, b]``, ``color2`` (secondary colour, e.g. plier
handles; optional) and ``texture = "plain" | "stripes" | "speckle"`` (optional).

Simulator fields: what only the simulator reads, to build and film a scene. They are each
camera's ``eye``, ``look_at`` and ``fov_y_deg``, each part's ``shape`` with its sizes and its
``color``, and the ``[scene]`` and ``[goal]`` tables. A spec for your own cameras may leave
them all out (its calibration is in ``cameras.json``, its parts are seen, not built; even an
instance's ``object`` and ``target`` tables may go); :func:`require_simulator` refuses such a
spec where the simulator would need them (``record``, ``guide``, building the parts).

Names that become parts of file paths or class keys (the task's ``name``, instance and
camera names, class names) are plain words: letters, digits, ``_``, ``-`` and ``.``, starting
with a letter or digit, at most 64 characters (so ``../x`` or ``a/b`` are refused).

This module holds the spec's dataclasses and what is asked of a spec once it is loaded;
reading and validating the TOML is :mod:`taskverify.tasks.loading`, the tasks shipped with
the package are :mod:`taskverify.tasks.builtin`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from taskverify.errors import InputError

SPLITS = ("learned", "novel")
TEXTURES = ("plain", "stripes", "speckle")
HOLE_KINDS = ("square", "round")
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")

# shape -> {key: kind}; kinds: "pos" positive number, "vec3" three positive numbers,
# "angle" number in [0, pi], "hole" one of HOLE_KINDS.
SHAPES: dict[str, dict[str, str]] = {
    "box": {"size": "vec3"},
    "cylinder": {"radius": "pos", "height": "pos"},
    "hole_block": {"size": "vec3", "hole": "hole", "hole_depth": "pos"},
    "tray": {"size": "vec3", "wall": "pos"},
    "plier": {
        "jaw_length": "pos",
        "handle_length": "pos",
        "width": "pos",
        "thickness": "pos",
        "opening": "angle",
    },
    "strip": {"size": "vec3"},
}
PART_COMMON = {"shape", "color", "color2", "texture"}


@dataclass(frozen=True)
class Part:
    """One rigid part of a task instance: a shape from the vocabulary and its parameters.

    ``shape`` (with ``params``) and ``color`` are None for a part of a real cell's spec,
    which the simulator never builds (see the module docstring's simulator fields).
    """

    shape: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    color: tuple[float, float, float] | None = None
    color2: tuple[float, float, float] | None = None
    texture: str = "plain"

    @property
    def width(self) -> float:
        """Extent across the part's x axis, metres (the peg width used for hole sizing).

        Raises
        ------
        ValueError
            For a part without a shape (callers check :func:`require_simulator` first).
        """
        if self.shape is None:
            raise ValueError("a part without a shape has no width")
        p = self.params
        if "size" in p:
            return float(p["size"][0])
        if "radius" in p:
            return 2.0 * float(p["radius"])
        return float(p["width"])


@dataclass(frozen=True)
class Instance:
    """One instance of a task: an object, a target and which split it belongs to."""

    name: str
    split: str
    object: Part
    target: Part
    yaw_symmetry: int = 1  # 0: any yaw about the target's z is the same (round peg)


@dataclass(frozen=True)
class Tolerance:
    """Success tolerance on the true relative pose (object vs goal, in the target frame)."""

    position: float  # lateral (x, y) distance, metres
    depth: float  # |z| distance along the target's z, metres
    angle: float  # yaw difference (symmetry-aware) and tilt, radians


@dataclass(frozen=True)
class CameraSpec:
    """A camera of the set-up: pose by eye / look-at point, vertical field of view.

    ``eye``, ``look_at`` and ``fov_y_deg`` place the simulator's camera; they are None for
    a camera of a real cell, whose calibration is in ``cameras.json``.
    """

    name: str
    mount: str = "world"  # "robot_base" or "world"
    eye: tuple[float, float, float] | None = None
    look_at: tuple[float, float, float] | None = None
    fov_y_deg: float | None = None
    width: int = 400
    height: int = 320


@dataclass(frozen=True)
class TaskSpec:
    """A validated task spec (see the module docstring and docs/design.md §3.4 for the
    format)."""

    name: str
    description: str
    classes: dict[str, str]  # role ("object", "target", "success") -> class name
    symmetry_order: int  # of the object's image-plane angle theta
    parameters: dict[str, float]
    success: Tolerance
    # The simulator's fields (None in a real cell's spec, see require_simulator):
    goal_offset: tuple[float, float, float] | None  # object origin in the target frame, done
    goal_rpy: tuple[float, float, float] | None  # object orientation in the target frame, done
    target_position: tuple[float, float] | None  # nominal (x, y) on the table, metres
    target_jitter: tuple[float, float, float] | None  # uniform +- (x m, y m, yaw rad)
    cameras: tuple[CameraSpec, ...]
    instances: tuple[Instance, ...]
    source: str = field(default="", compare=False)
    # The spec as TOML: the file's text, or for a spec parsed from a document, the document
    # written out (what a workspace keeps of it, Workspace.keep_spec).
    text: str = field(default="", compare=False, repr=False)

    @property
    def merged(self) -> bool:
        """True when object and target share one detector class (the toolbox)."""
        return self.classes["object"] == self.classes["target"]

    @property
    def detector_classes(self) -> list[str]:
        """Unique class names of this task, in role order object, target, success."""
        out: list[str] = []
        for role in ("object", "target", "success"):
            if self.classes[role] not in out:
                out.append(self.classes[role])
        return out

    def instances_in(self, split: str) -> list[Instance]:
        return [i for i in self.instances if i.split == split]

    def instance(self, name: str) -> Instance:
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise InputError(
            self.source or self.name,
            f"no instance named {name!r}; have {[i.name for i in self.instances]}",
            "instances",
        )

    def camera(self, name: str) -> CameraSpec:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(name)


def category_names(specs) -> list[str]:
    """Detector category names of several tasks, ``"<task>/<class>"``, in a fixed order.

    One detector serves all tasks (docs/design.md §6); category id ``i + 1`` is
    ``names[i]`` (0 is the background), both in COCO files and in the detector's outputs.
    """
    names: list[str] = []
    for spec in specs:
        for cls in spec.detector_classes:
            name = f"{spec.name}/{cls}"
            if name not in names:
                names.append(name)
    return names


def simulator_gaps(spec: TaskSpec) -> list[tuple[str, str]]:
    """The simulator fields ``spec`` lacks, as ``(key, what)`` pairs, e.g.
    ``("cameras[0].eye", "camera 'base' has no eye")``; empty for a spec the simulator can
    build and film (the module docstring lists the fields)."""
    gaps: list[tuple[str, str]] = []
    for i, cam in enumerate(spec.cameras):
        for k in ("eye", "look_at", "fov_y_deg"):
            if getattr(cam, k) is None:
                gaps.append((f"cameras[{i}].{k}", f"camera {cam.name!r} has no {k}"))
    for i, inst in enumerate(spec.instances):
        for role in ("object", "target"):
            part = getattr(inst, role)
            for k in ("shape", "color"):
                if getattr(part, k) is None:
                    gaps.append(
                        (f"instances[{i}].{role}.{k}", f"instance {inst.name!r}: {role} has no {k}")
                    )
    if spec.target_position is None:
        gaps.append(("scene", "has no [scene] table"))
    if spec.goal_offset is None:
        gaps.append(("goal", "has no [goal] table"))
    return gaps


def require_simulator(spec: TaskSpec, use: str = "the simulator") -> None:
    """Refuse a spec without the simulator fields where the simulator needs them.

    A spec for your own cameras may leave out what only the simulator reads (the module
    docstring); recording it, guiding in it or building its parts needs all of it.

    Parameters
    ----------
    spec : TaskSpec
    use : str
        What needs the fields, for the message (``"record"``, ``"guide"``).

    Raises
    ------
    InputError
        Naming the spec file and the first missing field, e.g. ``my.toml: cameras[0].eye:
        camera 'base' has no eye: record needs the simulator fields ...``.
    """
    gaps = simulator_gaps(spec)
    if gaps:
        key, what = gaps[0]
        raise InputError(
            spec.source or spec.name,
            f"{what}: {use} needs the simulator fields (each camera's eye, look_at and "
            "fov_y_deg; each part's shape, sizes and color; [scene] and [goal]), which a "
            "spec for your own cameras may leave out",
            key,
        )
