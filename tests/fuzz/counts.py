"""Inputs tried per fuzz target and how they ended (``"ok"`` or ``"refused"``).

Kept apart from strategies.py: conftest.py imports this before Hypothesis loads the
``--hypothesis-profile``, and strategies.py reads the profile when it is imported.
"""

from collections import Counter

TRIED: Counter[tuple[str, str]] = Counter()
