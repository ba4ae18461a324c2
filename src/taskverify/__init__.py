"""taskverify: visual task outcome verification and guidance for robot manipulation."""

__version__ = "0.1.0"

from taskverify.motion import ProMP

__all__ = ["ProMP"]
