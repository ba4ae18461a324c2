"""Hypothesis profiles shared by the suite, and the interruption tests' summary.

``fuzz`` (``pytest --hypothesis-profile=fuzz``, what ``make fuzz`` runs): at least 1000
examples per fuzz target. Without it the fuzz targets in ``tests/fuzz`` run a small sample
(:data:`tests.fuzz.strategies.EXAMPLES`) so the default suite stays fast.
"""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "fuzz",
    max_examples=1000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def pytest_terminal_summary(terminalreporter):
    from tests.kill_counts import KILLS

    if KILLS:
        terminalreporter.section("interruptions (SIGKILL, then re-run)")
        for verb, n in sorted(KILLS.items()):
            terminalreporter.write_line(f"{verb:8s} {n:3d} kills survived")
