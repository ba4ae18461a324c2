"""Argument helpers shared by the verbs."""

from __future__ import annotations

import argparse

from taskverify.config import PROFILES, Config, parse_set_options
from taskverify.errors import InputError


def add_config_args(p: argparse.ArgumentParser, default_profile: str = "quick") -> None:
    """``--profile``, ``--config FILE`` and ``--set SECTION.FIELD=VALUE`` (repeatable)."""
    p.add_argument(
        "--profile",
        choices=PROFILES,
        default=None,
        help=f"named settings profile (default: {default_profile})",
    )
    p.add_argument("--config", metavar="FILE", help="TOML file of config overrides")
    p.add_argument(
        "--set",
        metavar="SECTION.FIELD=VALUE",
        action="append",
        dest="overrides",
        help="override one config field, e.g. --set train.detector_iterations=300",
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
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


def config_from_args(args: argparse.Namespace) -> Config:
    profile = args.profile or args.default_profile
    if args.config:
        cfg = Config.from_toml(args.config, profile=args.profile, seed=args.seed)
    else:
        cfg = Config.profile(profile, seed=args.seed or 0)
    try:
        return cfg.with_overrides(parse_set_options(args.overrides))
    except InputError as exc:  # name the option it came from
        raise InputError(exc.path or "--set", exc.problem, exc.field) from exc
