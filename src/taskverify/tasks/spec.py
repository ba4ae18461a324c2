"""Task specs: the TOML format, its loader and validator.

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
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from taskverify.errors import InputError
from taskverify.types import is_finite_number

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


# ------------------------------------------------------------------------------ loading
def builtin_task_names() -> list[str]:
    """Names of the specs shipped with the package, sorted."""
    files = resources.files("taskverify.tasks")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


BUILTIN_TASKS = ("insertion", "toolbox", "plier_strip")


def builtin_task_path(name: str) -> Path:
    """The file of the built-in task ``name`` (one of :func:`builtin_task_names`)."""
    return Path(str(resources.files("taskverify.tasks") / f"{name}.toml"))


def resolve_task_path(name_or_path: str | os.PathLike) -> Path:
    """A built-in task name or a path to a ``.toml`` file -> the spec's path."""
    s = os.fspath(name_or_path)
    if s.endswith(".toml") or os.sep in s or Path(s).exists():
        p = Path(s)
        if not p.is_file():
            raise InputError(s, "task spec file not found")
        return p
    if s in builtin_task_names():
        return builtin_task_path(s)
    raise InputError(
        s,
        f"unknown task; built-in tasks are {builtin_task_names()} (or give a path to a .toml spec)",
    )


def load_task(name_or_path: str | os.PathLike) -> TaskSpec:
    """Load and validate a task spec by built-in name or file path."""
    path = resolve_task_path(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"not valid TOML: {exc}") from exc
    except RecursionError as exc:
        raise InputError(path, "TOML nested too deeply") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read: {exc}") from exc
    return parse_task(raw, str(path), text=text)


def parse_task(raw: dict[str, Any], source: str = "<spec>", text: str | None = None) -> TaskSpec:
    """Validate a parsed TOML document and build the :class:`TaskSpec`.

    Parameters
    ----------
    raw : dict
        The document, as ``tomllib`` reads it.
    source : str
        Names the spec in error messages (its file).
    text : str, optional
        The TOML text ``raw`` was read from; without it the spec's ``text`` is ``raw``
        written out as TOML (:func:`dump_toml`), so that any spec can be kept in a
        workspace.
    """
    v = _Validator(source)
    if not isinstance(raw, dict):
        raise InputError(source, f"expected a TOML table, got {type(raw).__name__}")
    v.known(
        raw,
        "",
        {
            "name",
            "description",
            "symmetry_order",
            "classes",
            "parameters",
            "success",
            "goal",
            "scene",
            "cameras",
            "instances",
        },
    )
    name = v.name(raw, "name")
    classes_raw = v.table(raw, "classes")
    v.known(classes_raw, "classes", {"object", "target", "success"})
    classes = {r: v.name(classes_raw, r, "classes.") for r in ("object", "target", "success")}
    if classes["success"] in (classes["object"], classes["target"]):
        raise InputError(
            source, "the success class must differ from object and target", "classes.success"
        )
    params_raw = raw.get("parameters", {})
    if not isinstance(params_raw, dict):
        raise InputError(source, "expected a table", "parameters")
    params = {k: v.number(params_raw, k, "parameters.", minimum=0.0) for k in params_raw}
    if "clearance" in params and params["clearance"] > 0.002:
        raise InputError(
            source,
            f"hole clearance must be at most 0.002 m, got {params['clearance']}",
            "parameters.clearance",
        )
    succ = v.table(raw, "success")
    v.known(succ, "success", {"position", "depth", "angle"})
    tol = Tolerance(
        *(
            v.number(succ, k, "success.", minimum=0.0, strict=True)
            for k in ("position", "depth", "angle")
        )
    )
    goal = scene = None  # simulator fields: optional (require_simulator)
    if "goal" in raw:
        goal = v.table(raw, "goal")
        v.known(goal, "goal", {"offset", "rpy"})
    if "scene" in raw:
        scene = v.table(raw, "scene")
        v.known(scene, "scene", {"target_position", "target_jitter"})
    cams_raw = raw.get("cameras")
    if not isinstance(cams_raw, list) or len(cams_raw) < 2:
        raise InputError(source, "need at least two [[cameras]] (for triangulation)", "cameras")
    cameras = tuple(v.camera(c, f"cameras[{i}]") for i, c in enumerate(cams_raw))
    if len({c.name for c in cameras}) != len(cameras):
        raise InputError(source, "camera names must be unique", "cameras")
    inst_raw = raw.get("instances")
    if not isinstance(inst_raw, list) or not inst_raw:
        raise InputError(source, "need at least one [[instances]]", "instances")
    instances = tuple(v.instance(d, f"instances[{i}]") for i, d in enumerate(inst_raw))
    if len({i.name for i in instances}) != len(instances):
        raise InputError(source, "instance names must be unique", "instances")
    if not any(i.split == "learned" for i in instances):
        raise InputError(source, 'need at least one instance with split = "learned"', "instances")
    order = raw.get("symmetry_order", 1)
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise InputError(source, f"expected an integer >= 1, got {order!r}", "symmetry_order")
    description = str(raw.get("description", ""))
    if text is None:
        text = dump_toml({**raw, "description": description} if "description" in raw else raw)
    return TaskSpec(
        name=name,
        description=description,
        classes=classes,
        symmetry_order=order,
        parameters=params,
        success=tol,
        goal_offset=None if goal is None else v.vector(goal, "offset", 3, "goal."),
        goal_rpy=(
            None
            if goal is None
            else v.vector(goal, "rpy", 3, "goal.")
            if "rpy" in goal
            else (0.0, 0.0, 0.0)
        ),
        target_position=None if scene is None else v.vector(scene, "target_position", 2, "scene."),
        target_jitter=(
            None if scene is None else v.vector(scene, "target_jitter", 3, "scene.", minimum=0.0)
        ),
        cameras=cameras,
        instances=instances,
        source=source,
        text=text,
    )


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


# ------------------------------------------------------------------------------ writing
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else _toml_string(key)


def _toml_string(text: str) -> str:
    # JSON's escapes are TOML's; TOML also wants DEL escaped
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return _toml_string(str(value))


def dump_toml(doc: dict[str, Any]) -> str:
    """A task spec document (what ``tomllib`` reads from a spec) written as TOML text.

    Top-level values first, then one ``[table]`` per table and one ``[[array]]`` entry per
    table of an array of tables (``cameras``, ``instances``); deeper tables inline. Enough
    for the spec format, not for TOML in general (``tomllib.loads`` of the result gives
    ``doc`` back for every spec :func:`parse_task` accepts).
    """

    def is_tables(v: Any) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(e, dict) for e in v)

    lines = [
        f"{_toml_key(k)} = {_toml_value(v)}"
        for k, v in doc.items()
        if not isinstance(v, dict) and not is_tables(v)
    ]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{_toml_key(k)}]"]
            lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in doc.items():
        if is_tables(v):
            for table in v:
                lines += ["", f"[[{_toml_key(k)}]]"]
                lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in table.items()]
    return "\n".join(lines) + "\n"


class _Validator:
    """Small typed getters that raise InputError naming the file and the dotted key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, problem: str):
        raise InputError(self.source, problem, key)

    def known(self, d: dict, prefix: str, allowed: set[str]) -> None:
        for k in d:
            if k not in allowed:
                key = f"{prefix}.{k}" if prefix else k
                self.fail(key, f"unknown key (allowed: {sorted(allowed)})")

    def table(self, d: dict, key: str, prefix: str = "") -> dict:
        if key not in d:
            self.fail(prefix + key, "missing")
        if not isinstance(d[key], dict):
            self.fail(prefix + key, f"expected a table, got {type(d[key]).__name__}")
        return d[key]

    def string(self, d: dict, key: str, prefix: str = "") -> str:
        if key not in d:
            self.fail(prefix + key, "missing")
        s = d[key]
        if not isinstance(s, str) or not s.strip():
            self.fail(prefix + key, f"expected a non-empty string, got {s!r}")
        return s

    def name(self, d: dict, key: str, prefix: str = "") -> str:
        """A name used in file paths and class keys (see :data:`NAME_PATTERN`)."""
        s = self.string(d, key, prefix)
        if not NAME_PATTERN.fullmatch(s):
            self.fail(
                prefix + key,
                f"expected a plain name (letters, digits, '_', '-', '.'; at most 64), got {s!r}",
            )
        return s

    def number(
        self,
        d: dict,
        key: str,
        prefix: str = "",
        minimum: float | None = None,
        strict: bool = False,
        maximum: float | None = None,
    ) -> float:
        if key not in d:
            self.fail(prefix + key, "missing")
        x = d[key]
        if isinstance(x, bool) or not isinstance(x, int | float) or not is_finite_number(x):
            self.fail(prefix + key, f"expected a finite number, got {x!r}")
        if minimum is not None and (x < minimum or (strict and x == minimum)):
            self.fail(
                prefix + key, f"expected a number {'>' if strict else '>='} {minimum}, got {x!r}"
            )
        if maximum is not None and x > maximum:
            self.fail(prefix + key, f"expected a number <= {maximum}, got {x!r}")
        return float(x)

    def vector(
        self,
        d: dict,
        key: str,
        n: int,
        prefix: str = "",
        minimum: float | None = None,
        strict: bool = False,
    ) -> tuple[float, ...]:
        if key not in d:
            self.fail(prefix + key, "missing")
        x = d[key]
        ok = (
            isinstance(x, list)
            and len(x) == n
            and all(
                is_finite_number(e)
                and (minimum is None or (e > minimum if strict else e >= minimum))
                for e in x
            )
        )
        if not ok:
            bound = "" if minimum is None else (" positive" if strict else " non-negative")
            self.fail(prefix + key, f"expected {n}{bound} numbers, got {x!r}")
        return tuple(float(e) for e in x)

    def camera(self, d: Any, key: str) -> CameraSpec:
        if not isinstance(d, dict):
            self.fail(key, "expected a table")
        self.known(d, key, {"name", "mount", "eye", "look_at", "fov_y_deg", "width", "height"})
        mount = d.get("mount", "world")
        if mount not in ("robot_base", "world"):
            self.fail(f"{key}.mount", f'expected "robot_base" or "world", got {mount!r}')
        size = []
        for k in ("width", "height"):
            s = d.get(k, 400 if k == "width" else 320)
            if isinstance(s, bool) or not isinstance(s, int) or s < 16:
                self.fail(f"{key}.{k}", f"expected an integer >= 16, got {s!r}")
            size.append(s)
        # the simulator's placement: optional (a real camera's is in cameras.json)
        eye = self.vector(d, "eye", 3, key + ".") if "eye" in d else None
        look_at = self.vector(d, "look_at", 3, key + ".") if "look_at" in d else None
        if (
            eye is not None
            and look_at is not None
            and sum((a - b) ** 2 for a, b in zip(eye, look_at, strict=True)) < 1e-6
        ):
            self.fail(f"{key}.look_at", f"must be at least 1 mm from eye, got {list(look_at)}")
        fov = (
            self.number(d, "fov_y_deg", key + ".", minimum=1.0, maximum=170.0)
            if "fov_y_deg" in d
            else None
        )
        return CameraSpec(
            name=self.name(d, "name", key + "."),
            mount=mount,
            eye=eye,
            look_at=look_at,
            fov_y_deg=fov,
            width=size[0],
            height=size[1],
        )

    def color(self, d: dict, key: str, prefix: str) -> tuple[float, float, float]:
        c = self.vector(d, key, 3, prefix, minimum=0.0)
        if max(c) > 1.0:
            self.fail(prefix + key, f"colour components must be in [0, 1], got {list(c)}")
        return c  # type: ignore[return-value]

    def part(self, d: Any, key: str) -> Part:
        if not isinstance(d, dict):
            self.fail(key, "expected a table")
        params: dict[str, Any] = {}
        shape = None  # a part of a real cell: seen, never built
        if "shape" not in d:
            sizes = sorted(k for k in d if any(k in keys for keys in SHAPES.values()))
            if sizes:
                self.fail(f"{key}.{sizes[0]}", "sizes go with a shape: give its shape too")
            self.known(d, key, PART_COMMON)
        else:
            shape = self.string(d, "shape", key + ".")
            if shape not in SHAPES:
                self.fail(f"{key}.shape", f"unknown shape {shape!r} (known: {sorted(SHAPES)})")
            self.known(d, key, PART_COMMON | set(SHAPES[shape]))
        for pk, kind in SHAPES.get(shape, {}).items():
            if kind == "vec3":
                params[pk] = self.vector(d, pk, 3, key + ".", minimum=0.0, strict=True)
            elif kind == "pos":
                params[pk] = self.number(d, pk, key + ".", minimum=0.0, strict=True)
            elif kind == "angle":
                params[pk] = self.number(d, pk, key + ".", minimum=0.0, maximum=math.pi)
            elif kind == "hole":
                h = self.string(d, pk, key + ".")
                if h not in HOLE_KINDS:
                    self.fail(f"{key}.{pk}", f"expected one of {HOLE_KINDS}, got {h!r}")
                params[pk] = h
        texture = d.get("texture", "plain")
        if texture not in TEXTURES:
            self.fail(f"{key}.texture", f"expected one of {TEXTURES}, got {texture!r}")
        return Part(
            shape=shape,
            params=params,
            color=self.color(d, "color", key + ".") if "color" in d else None,
            color2=self.color(d, "color2", key + ".") if "color2" in d else None,
            texture=texture,
        )

    def instance(self, d: Any, key: str) -> Instance:
        if not isinstance(d, dict):
            self.fail(key, "expected a table")
        self.known(d, key, {"name", "split", "object", "target", "yaw_symmetry"})
        split = self.string(d, "split", key + ".")
        if split not in SPLITS:
            self.fail(f"{key}.split", f"expected one of {SPLITS}, got {split!r}")
        ys = d.get("yaw_symmetry", 1)
        if isinstance(ys, bool) or not isinstance(ys, int) or ys < 0:
            self.fail(f"{key}.yaw_symmetry", f"expected an integer >= 0, got {ys!r}")
        obj, tgt = (
            self.part(self.table(d, role, key + "."), f"{key}.{role}") if role in d else Part()
            for role in ("object", "target")
        )
        return Instance(self.name(d, "name", key + "."), split, obj, tgt, ys)
