"""Reading a task spec: the TOML file, its validation into a
:class:`~taskverify.tasks.spec.TaskSpec` (every error names the file and the exact key)
and a spec document written back as TOML (what a workspace keeps of a spec).

The format is described in :mod:`taskverify.tasks.spec` and docs/design.md §3.4.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from typing import Any

from taskverify.errors import InputError
from taskverify.tasks.builtin import resolve_task_path
from taskverify.tasks.spec import (
    HOLE_KINDS,
    NAME_PATTERN,
    PART_COMMON,
    SHAPES,
    SPLITS,
    TEXTURES,
    CameraSpec,
    Instance,
    Part,
    TaskSpec,
    Tolerance,
)
from taskverify.types import is_finite_number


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
