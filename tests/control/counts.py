"""Counts of the robot-limit property tests (test_adversarial.py), printed at the end of
the session by conftest.py."""

from collections import Counter

ROBOT_LIMITS: Counter[str] = Counter()
