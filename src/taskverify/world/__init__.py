"""The world: ``World`` and ``Robot`` protocols and the PyBullet simulation behind them.

Importing this package is cheap and does not import PyBullet; the simulator is loaded on
first use of :class:`PyBulletWorld` (or of :mod:`taskverify.world.sim` itself).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from taskverify.world.protocols import MoveResult, Robot, World

if TYPE_CHECKING:
    from taskverify.world.scene import CONDITIONS
    from taskverify.world.sim import PyBulletWorld

__all__ = ["CONDITIONS", "MoveResult", "PyBulletWorld", "Robot", "World"]


def __getattr__(name: str) -> Any:
    if name == "CONDITIONS":
        from taskverify.world.scene import CONDITIONS

        return CONDITIONS
    if name == "PyBulletWorld":
        from taskverify.world.sim import PyBulletWorld

        return PyBulletWorld
    raise AttributeError(f"module 'taskverify.world' has no attribute {name!r}")
