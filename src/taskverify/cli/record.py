"""``taskverify record DIR --task NAME``: simulated recordings into a workspace."""

from __future__ import annotations

import argparse

from taskverify.cli.common import add_config_args


def register(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record simulated demonstrations, success captures and evaluation episodes",
        description=__doc__,
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument("--task", required=True, help="built-in task name or a .toml spec")
    p.add_argument("--episodes", type=int, default=None, help="evaluation episodes per instance")
    p.add_argument(
        "--condition",
        default=None,
        help="scene condition: same, background, novel or camera (default: the profile's, same)",
    )
    p.add_argument("--backgrounds", metavar="IMG_DIR", help="folder of table-cloth images")
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.world.record import record_from_args  # the simulator is imported lazily

    return record_from_args(args)
