"""Argument helpers shared by the verbs."""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path
from typing import Any

from taskverify.config import PROFILES, Config, parse_set_options
from taskverify.errors import InputError

SEED_MAX = 2**32 - 1  # numpy's and torch's seeds both take it


def int_in(lo: int, hi: int):
    """An argparse ``type``: an integer in ``[lo, hi]``, refused (exit code 2, one line
    naming the option) before the verb writes anything."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}], got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(lo: float, hi: float):
    """An argparse ``type``: a finite number in ``[lo, hi]``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be a number in [{lo}, {hi}], got {text}")
        return value

    parse.__name__ = "number"
    return parse


def camera_items(items: list[str], option: str = "--camera") -> dict[str, str]:
    """``["base=a.mp4", "side=b/"]`` -> ``{"base": "a.mp4", "side": "b/"}``; a malformed
    item or a camera given twice is an InputError naming ``option``."""
    out: dict[str, str] = {}
    for item in items:
        cam, sep, path = item.partition("=")
        if not sep or not cam or not path:
            raise InputError(option, f"expected CAMERA=SOURCE, got {item!r}")
        if cam in out:
            raise InputError(option, f"camera {cam!r} given twice")
        out[cam] = path
    return out


def add_config_args(
    p: argparse.ArgumentParser,
    default_profile: str = "quick",
    profile_default_help: str | None = None,
    seed: bool = True,
    set_help: str = "override one config field (repeatable), e.g. --set "
    "train.detector_iterations=300",
) -> None:
    """``--profile``, ``--config FILE``, ``--set SECTION.FIELD=VALUE`` (repeatable) and,
    with ``seed``, ``--seed N``.

    ``profile_default_help`` says in ``--help`` what the default profile is where it is
    not ``default_profile`` itself (a verb that sets ``args.default_profile`` at run time);
    ``set_help`` is the help of ``--set``.
    """
    p.add_argument(
        "--profile",
        choices=PROFILES,
        default=None,
        help="named settings: quick (minutes on a CPU) or paper (the paper's sizes, hours) "
        f"(default: {profile_default_help or default_profile})",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="TOML file of config overrides (its own `profile` key, if any, picks the profile)",
    )
    p.add_argument(
        "--set",
        metavar="SECTION.FIELD=VALUE",
        action="append",
        dest="overrides",
        help=set_help,
    )
    if seed:
        p.add_argument(
            "--seed",
            type=int_in(0, SEED_MAX),
            metavar="N",
            default=None,
            help=f"random seed, 0 to {SEED_MAX} (default 0)",
        )
    p.set_defaults(default_profile=default_profile)


def add_success_arg(p: argparse.ArgumentParser) -> None:
    """``--success verifier|detector``: what judges success (default: the model folder's)."""
    p.add_argument(
        "--success",
        choices=("verifier", "detector"),
        default=None,
        help="what judges success: the success verifier or the paper's success class "
        "(default: what the model folder names)",
    )


def _toml_table(path: str) -> dict[str, Any]:
    """The TOML file's top-level table, or {} where it cannot be read (``Config.from_toml``
    then reports why)."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return {}


def config_from_args(args: argparse.Namespace) -> Config:
    """The config the options name: ``--profile``, else the ``--config`` file's ``profile``,
    else the verb's default; then the file's overrides, then each ``--set``."""
    profile = args.profile
    seed = getattr(args, "seed", None)
    if args.config:
        if profile is None and "profile" not in _toml_table(args.config):
            profile = args.default_profile
        cfg = Config.from_toml(args.config, profile=profile, seed=seed)
    else:
        cfg = Config.profile(profile or args.default_profile, seed=seed or 0)
    try:
        return cfg.with_overrides(parse_set_options(args.overrides))
    except InputError as exc:  # name the option it came from
        raise InputError(exc.path or "--set", exc.problem, exc.field) from exc


def fields_set(args: argparse.Namespace, section: str) -> set[str]:
    """Names of the ``section`` fields that ``--config`` or ``--set`` gave a value (the
    others are the profile's)."""
    names = set()
    for dotted in parse_set_options(args.overrides):
        sec, _, name = dotted.partition(".")
        if sec == section:
            names.add(name)
    if args.config:
        table = _toml_table(args.config).get(section)
        if isinstance(table, dict):
            names.update(table)
    return names
