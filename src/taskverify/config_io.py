"""Reading a configuration: TOML files, ``--set`` options, and the checks every override
passes (the settings themselves are :mod:`taskverify.config`'s).

Each value is type-checked against its field's annotation and range; a bad one is an
:class:`~taskverify.errors.InputError` naming the field (``train.detector_iterations``) and,
for a file, the file.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import typing
from pathlib import Path
from typing import Any

from taskverify.errors import InputError

# What an override is checked against (else an InputError): text fields with fixed values,
# number fields in [0, 1] (by suffix) or in a range (inclusive), and integers, which are
# counts or sizes, >= 0 unless they must be at least another value.
STR_CHOICES = {
    "object_source": ("vision", "robot"),
    "labelled_centre": ("hull", "mask"),
    "target_point": ("regression", "box"),
    "success_source": ("verifier", "detector"),
    "image_format": (".jpg", ".png"),
    "condition": ("same", "background", "novel", "camera"),
    "detector_backbone": ("small", "zf"),
    "regressor_backbone": ("small", "alexnet"),
    "detector_roi_pool": ("align", "pool"),
    "optimizer": ("sgd", "adamw"),
}
DEVICE = re.compile(r"auto|cpu|cuda(:\d+)?")  # whether the machine has it: at train time
UNIT_SUFFIXES = ("_probability", "_fraction")
# Every other number is a non-negative size, rate or tolerance, at most FLOAT_MAX.
FLOAT_MAX = 1e9
NUMBER_RANGE = {
    "verifier_context": (1.0, 10.0),
    "verifier_lr": (1e-8, 1.0),
    "success_threshold": (0.0, 1.0),
    "detection_threshold": (0.0, 1.0),
    "lost_score": (0.0, 1.0),
    "cutout_min_score": (0.0, 1.0),
    "momentum": (0.0, 1.0),
    "dk": (1e-6, 1.0),
    "min_success_phase": (0.0, 1.0),
    "align_phase": (0.0, 1.0),
}
# Integers are counts: at most INT_MAX (a typo of many digits is refused, not run), and
# where a machine limit applies, less.
INT_MAX = 10**9
INT_MAXIMUM = {"threads": 1024, "workers": 64}
_AT_LEAST_ONE = (
    "width height count detector_min_size detector_max_size detector_batch detector_head_dim"
    " detector_roi_size detector_rois_per_image detector_rpn_pre_nms detector_rpn_post_nms"
    " regressor_crop regressor_batch regressor_head_dim verifier_steps verifier_batch"
    " verifier_bank val_every checkpoint_every goal_window"
).split()
INT_MINIMUM = {"frames_of_trial": -1, **dict.fromkeys(_AT_LEAST_ONE, 1)}


def read_toml(cls, path: str | os.PathLike, profile: str | None, seed: int | None):
    """``cls.profile(...)`` with the overrides of the TOML file at ``path`` applied.

    Parameters
    ----------
    cls : the :class:`~taskverify.config.Config` class
    path : path
        A TOML file: optional top-level ``profile`` and ``seed``, then ``[section]`` tables.
    profile, seed : optional
        Given, they replace the file's.

    Raises
    ------
    InputError
        The file is missing, unreadable or not TOML, or a value does not pass its check.
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputError(path, "config file not found") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid TOML: {exc}") from exc
    except RecursionError as exc:
        raise InputError(path, "TOML nested too deeply") from exc
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc}") from exc
    try:
        prof = raw.pop("profile", "quick")
        if profile is not None:
            prof = profile
        if not isinstance(prof, str):
            raise InputError(None, f"expected a profile name, got {prof!r}", "profile")
        file_seed = raw.pop("seed", 0)
        if isinstance(file_seed, bool) or not isinstance(file_seed, int):
            raise InputError(None, f"expected an integer, got {file_seed!r}", "seed")
        base = cls.profile(prof, seed if seed is not None else file_seed)
        return apply_overrides(base, _flatten(raw))
    except InputError as exc:
        raise InputError(path, exc.problem, exc.field) from exc


def apply_overrides(cfg, overrides: dict[str, Any]):
    """A copy of the :class:`~taskverify.config.Config` ``cfg`` with ``{"section.field":
    value}`` overrides applied, each type-checked and range-checked (InputError)."""
    for dotted, value in overrides.items():
        section, _, name = dotted.partition(".")
        sub = getattr(cfg, section, None)
        if not name or not dataclasses.is_dataclass(sub):
            raise InputError(
                None,
                "unknown config section (sections: record, extract, synth, train, status, guide)",
                dotted,
            )
        fields = {f.name: f for f in dataclasses.fields(sub)}
        if name not in fields:
            raise InputError(None, f"unknown field (fields: {sorted(fields)})", dotted)
        hint = typing.get_type_hints(type(sub))[name]
        value = _coerce(value, hint, dotted)
        if name in STR_CHOICES and value not in STR_CHOICES[name]:
            raise InputError(None, f"expected one of {STR_CHOICES[name]}, got {value!r}", dotted)
        if name == "device" and not DEVICE.fullmatch(value):
            raise InputError(None, f"expected auto, cpu, cuda or cuda:N, got {value!r}", dotted)
        low, high = INT_MINIMUM.get(name, 0), INT_MAXIMUM.get(name, INT_MAX)
        if hint is int and not low <= value <= high:
            raise InputError(None, f"expected an integer from {low} to {high}, got {value}", dotted)
        if name.endswith(UNIT_SUFFIXES) and not 0.0 <= value <= 1.0:
            raise InputError(None, f"expected a number from 0 to 1, got {value}", dotted)
        lo, hi = NUMBER_RANGE.get(name, (0.0, FLOAT_MAX))
        if hint is float and not lo <= value <= hi:
            raise InputError(None, f"expected a number from {lo} to {hi:g}, got {value}", dotted)
        if name == "verifier_widths" and not (
            len(value) == 4 and all(isinstance(w, int) and 1 <= w <= 1024 for w in value)
        ):
            raise InputError(None, f"expected four channel counts, got {value}", dotted)
        sub = dataclasses.replace(sub, **{name: value})
        cfg = dataclasses.replace(cfg, **{section: sub})
    return cfg


def parse_set_options(items: list[str] | None) -> dict[str, Any]:
    """``["train.detector_iterations=300", ...]`` -> overrides (values parsed as TOML)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise InputError("--set", f"expected SECTION.FIELD=VALUE, got {item!r}")
        try:
            out[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = text.strip()  # a bare word is a string
    return out


def _flatten(raw: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for section, table in raw.items():
        if not isinstance(table, dict):
            raise InputError(None, "expected a [section] table", section)
        for k, v in table.items():
            out[f"{section}.{k}"] = v
    return out


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise InputError(None, f"expected true or false, got {value!r}", where)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(None, f"expected an integer, got {value!r}", where)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(None, f"expected a number, got {value!r}", where)
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise InputError(None, f"expected a finite number, got {value!r}", where)
        return x
    if hint is str:
        if not isinstance(value, str):
            raise InputError(None, f"expected a string, got {value!r}", where)
        return value
    if origin is tuple:
        (inner, _) = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            raise InputError(None, f"expected a list, got {value!r}", where)
        return tuple(_coerce(v, inner, where) for v in value)
    return value  # other hints (unions) are taken as given
