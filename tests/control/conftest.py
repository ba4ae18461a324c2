"""Prints what the robot-limit property tests checked (``robot limits`` section)."""

from .counts import ROBOT_LIMITS


def pytest_terminal_summary(terminalreporter):
    if not ROBOT_LIMITS:
        return
    tr = terminalreporter
    tr.section("robot limits (adversarial estimator and raw commands)")
    for key in sorted(ROBOT_LIMITS):
        tr.write_line(f"{key:28s} {ROBOT_LIMITS[key]:8d}")
