"""The stages, one shape for all (see base.py)."""
