"""Kills survived per verb by the interruption tests (test_interruptions.py), printed at
the end of the session by tests/conftest.py."""

KILLS: dict[str, int] = {}
