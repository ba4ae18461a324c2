"""List the built-in task specs, or describe one: classes, cameras and instances."""

from __future__ import annotations

import argparse

from taskverify.tasks import builtin_task_names, load_task


def register(sub) -> None:
    p = sub.add_parser(
        "tasks", help="list built-in tasks, or describe a task spec", description=__doc__
    )
    p.add_argument(
        "task",
        nargs="?",
        metavar="TASK",
        help="a built-in task name or a .toml spec file (default: list them all)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    names = [args.task] if args.task else builtin_task_names()
    for name in names:
        spec = load_task(name)
        print(f"{spec.name}: {spec.description}")
        print(f"  classes: {', '.join(f'{r}={c}' for r, c in spec.classes.items())}")
        print(f"  cameras: {', '.join(c.name for c in spec.cameras)}")
        for inst in spec.instances:
            shapes = "".join(
                f" {role}={part.shape}"
                for role, part in (("object", inst.object), ("target", inst.target))
                if part.shape is not None  # a real cell's part has none
            )
            print(f"  - {inst.name} [{inst.split}]{shapes}")
    return 0
