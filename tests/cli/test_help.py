"""Every verb's ``--help``: each argument explained, no docstring markup shown to a user."""

import argparse

import pytest

from taskverify.cli.main import VERBS, build_parser

MARKUP = ("``", ":func:", ":class:", ":meth:", ":mod:", ":attr:", ":data:")


def subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return action


def verb_parsers() -> dict[str, argparse.ArgumentParser]:
    return dict(subparsers(build_parser()).choices)


def markup(text: str | None, where: str) -> list[str]:
    return [f"{where}: {mark!r} in {text!r}" for mark in MARKUP if mark in (text or "")]


def test_every_verb_is_registered_and_described():
    parser = build_parser()
    sub = subparsers(parser)
    assert list(sub.choices) == list(VERBS)
    listed = {a.dest: a.help for a in sub._choices_actions}
    problems = [] if (sub.help or "").strip() else ["taskverify --help: VERB has no help"]
    for verb in VERBS:
        if not (listed.get(verb) or "").strip():
            problems.append(f"taskverify --help: {verb} has no one-line help")
        problems += markup(listed.get(verb), f"taskverify --help, {verb}")
    problems += markup(parser.format_help(), "taskverify --help")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("verb", VERBS)
def test_every_argument_has_help_and_no_markup(verb):
    p = verb_parsers()[verb]
    where = f"taskverify {verb} --help"
    problems = [] if (p.description or "").strip() else [f"{where}: no description"]
    problems += markup(p.description, where)
    for action in p._actions:
        name = "/".join(action.option_strings) or action.metavar or action.dest
        if not (action.help or "").strip() or action.help == argparse.SUPPRESS:
            problems.append(f"{where}: {name} has no help")
        problems += markup(action.help, f"{where}, {name}")
    problems += markup(p.format_help(), where)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("verb", VERBS)
def test_profile_default_is_quick(verb):
    """A verb that takes ``--profile`` runs the quick one unless told otherwise (evaluate:
    the workspace's, quick where it names none)."""
    p = verb_parsers()[verb]
    if not any("--profile" in a.option_strings for a in p._actions):
        pytest.skip(f"{verb} takes no --profile")
    assert p.get_default("profile") is None
    assert p.get_default("default_profile") == "quick"
