"""The ``taskverify`` command: one thin module per verb (each parses, then calls the library).

Exit codes: 0 done; 2 bad usage or bad input (one line on stderr naming the file and the
problem; also a file the system refuses to read or write); 130 interrupted; 1 an internal
error (a bug: the traceback is printed).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import textwrap
import traceback

from taskverify.errors import InputError

# Verb modules in the order `--help` lists them; each defines `register(subparsers)`.
VERBS = (
    "demo",
    "record",
    "calibrate",
    "import",
    "extract",
    "synth",
    "train",
    "evaluate",
    "guide",
    "assess",
    "annotate",
    "label",
    "export",
    "report",
    "validate",
    "tasks",
)


MODULES = {"import": "importing"}  # a verb whose name is a Python keyword


class _Formatter(argparse.HelpFormatter):
    """Wraps each paragraph of a description on its own (argparse's joins them all)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        paragraphs = textwrap.dedent(text).strip().split("\n\n")
        return "\n\n".join(super(_Formatter, self)._fill_text(p, width, indent) for p in paragraphs)


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit code 2."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="taskverify",
        description="Learn from a few demonstrations to verify manipulation tasks from camera "
        "images, and guide a robot arm to finish them.",
    )
    from taskverify import __version__

    parser.add_argument("--version", action="version", version=f"taskverify {__version__}")
    sub = parser.add_subparsers(
        dest="verb",
        metavar="VERB",
        parser_class=_Parser,
        help="what to do; `taskverify VERB --help` lists its options",
    )
    for name in VERBS:
        importlib.import_module(f"taskverify.cli.{MODULES.get(name, name)}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except InputError as exc:
        print(f"taskverify {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
    except OSError as exc:
        if exc.filename is None:  # not about a file the user named: a bug
            raise_internal(args.verb)
            return 1
        # a path the user gave that the system refuses (a name too long, a disk full or
        # refusing a write, no permission): the user's to fix, named in one line
        print(f"taskverify {args.verb}: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    except RecursionError:
        print(
            f"taskverify {args.verb}: error: an input file is nested too deeply to read",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(
            f"taskverify {args.verb}: interrupted (finished work is kept; re-run to resume)",
            file=sys.stderr,
        )
        return 130
    except Exception:  # a bug: say so, with the traceback for the report
        raise_internal(args.verb)
        return 1
    return int(rc or 0)


def raise_internal(verb: str) -> None:
    """Print the traceback of the exception being handled and say that it is a bug."""
    traceback.print_exc()
    print(f"taskverify {verb}: internal error (this is a bug in taskverify)", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
