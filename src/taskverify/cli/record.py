"""Record a task in the simulator into workspace DIR (made if new).

Demonstrations, success captures and evaluation episodes go under DIR/recordings/TASK; the
workspace remembers the profile and seed it was recorded with.
"""

from __future__ import annotations

import argparse

from taskverify.cli.common import add_config_args, int_in


def register(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record simulated demonstrations, success captures and evaluation episodes",
        description=__doc__,
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument(
        "--task", required=True, metavar="NAME", help="built-in task name or a .toml spec file"
    )
    p.add_argument(
        "--episodes",
        type=int_in(0, 1000),
        metavar="N",
        default=None,
        help="evaluation episodes per instance (default: the profile's)",
    )
    p.add_argument(
        "--condition",
        default=None,
        metavar="C",
        help="scene condition: same, background, novel or camera (default: the profile's, same)",
    )
    p.add_argument(
        "--backgrounds", metavar="IMG_DIR", help="folder of table-cloth images for the scenes"
    )
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.world.record import record_from_args  # the simulator is imported lazily

    return record_from_args(args)
