"""Trajectories of an insertion learned with a ProMP and updated from observations (Fig. 5).

Panels, in the (x, z) plane of the object's position relative to the hole:

a) the demonstrations: smooth approaches from spread-out starts, ending straight down into
   the hole;
b) the distribution conditioned at k = 0 on the observed start and goal;
c) updated after the object is observed at k = 0.5, off the plan;
d) updated again after the next observation at k = 0.6 (dk = 0.1).

Each distribution is drawn as its mean and a +-2 standard deviation tube (the union of the
2-sigma ellipses of the (x, z) marginal along the phase); a "+" marks each observation.

Usage: ``python examples/promp_fig5.py [OUT.png]`` (default ``runs/examples/promp_fig5.png``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Ellipse

from taskverify.motion import OBSERVATION_VARIANCE, ProMP

X, Z = 0, 2  # plotted dimensions of the (x, y, z) relative position, metres


def make_demos(rng: np.random.Generator, n_demos: int = 10, n_steps: int = 100) -> list:
    """Approaches from starts 15-25 cm above and +-10 cm beside the hole, then straight down."""
    t = np.linspace(0.0, 1.0, n_steps)[:, None]
    lateral = 1.0 - np.clip(t / 0.75, 0.0, 1.0) ** 2 * (3 - 2 * np.clip(t / 0.75, 0.0, 1.0))
    vertical = (1.0 - t) ** 1.5
    demos = []
    for _ in range(n_demos):
        start = np.array(
            [rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), rng.uniform(0.15, 0.25)]
        )
        sway = np.sin(np.pi * np.clip(t / 0.75, 0, 1)) * rng.normal(0.0, 0.01, 3) * [1, 1, 0]
        demos.append(np.hstack([start[:2] * lateral, start[2:] * vertical]) + sway)
    return demos


def draw(ax, promp: ProMP, colour: str = "tab:blue") -> None:
    """Mean and +-2 std tube of the (x, z) marginal."""
    phases = np.linspace(0.0, 1.0, 101)
    mean, cov = promp.mean(phases), promp.cov(phases)
    for m, c in zip(mean, cov, strict=True):
        marginal = c[np.ix_([X, Z], [X, Z])]
        values, vectors = np.linalg.eigh(marginal)
        angle = np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1]))
        width, height = 4.0 * np.sqrt(np.maximum(values[::-1], 0.0))  # 2 sigma each side
        ax.add_patch(
            Ellipse((m[X], m[Z]), width, height, angle=angle, color="#bcd6ee", lw=0, zorder=1)
        )
    ax.plot(mean[:, X], mean[:, Z], color=colour, lw=2, zorder=3, label="mean")


def mark(ax, points, phases) -> None:
    points = np.atleast_2d(points)
    ax.plot(
        points[:, X],
        points[:, Z],
        "+",
        color="crimson",
        ms=14,
        mew=2.5,
        zorder=5,
        label="observation",
    )
    for point, k in zip(points, phases, strict=True):
        ax.annotate(
            f"k={k:g}",
            (point[X], point[Z]),
            textcoords="offset points",
            xytext=(9, -12 if k == 0.6 else 2),
            fontsize=8,
            color="crimson",
        )


def main(out: Path) -> None:
    rng = np.random.default_rng(5)
    demos = make_demos(rng)
    promp = ProMP(n_dims=3, n_basis=20).fit(demos)

    # A new trial: start and goal as first observed (the goal off by the calibration error).
    start = np.array([0.07, 0.02, 0.21])
    goal = np.array([0.004, -0.002, 0.0])
    plan_b = promp.condition_many([0.0, 1.0], [start, goal], OBSERVATION_VARIANCE)
    # At k = 0.5 the object is seen 2 cm beside and 1.5 cm below where the plan expected it.
    seen_c = plan_b.mean(0.5)[0] + np.array([-0.02, 0.0, -0.015])
    plan_c = plan_b.condition(0.5, seen_c)
    # At k = 0.6 it is seen close to the updated plan.
    seen_d = plan_c.mean(0.6)[0] + np.array([0.004, 0.0, 0.003])
    plan_d = plan_c.condition(0.6, seen_d)

    fig, axes = plt.subplots(1, 4, figsize=(16, 5), sharex=True, sharey=True, layout="constrained")
    for demo in demos:
        axes[0].plot(demo[:, X], demo[:, Z], lw=1.2)
        axes[0].plot(demo[0, X], demo[0, Z], "o", ms=3, color="0.3")
    panels = [
        (axes[1], plan_b, None, [start, goal], [0, 1], "b) conditioned at k = 0 (start, goal)"),
        (axes[2], plan_c, plan_b, [start, goal, seen_c], [0, 1, 0.5], "c) observed at k = 0.5"),
        (
            axes[3],
            plan_d,
            plan_c,
            [start, goal, seen_c, seen_d],
            [0, 1, 0.5, 0.6],
            "d) observed at k = 0.6",
        ),
    ]
    for ax, plan, previous, observations, phases, title in panels:
        draw(ax, plan)
        if previous is not None:
            old = previous.mean(np.linspace(0, 1, 101))
            ax.plot(old[:, X], old[:, Z], "--", color="0.45", lw=1.2, zorder=2, label="before")
        mark(ax, observations, phases)
        ax.set_title(title)
    axes[0].set_title("a) demonstrations")
    for ax in axes:
        ax.set_xlabel("x relative to hole [m]")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("z relative to hole [m]")
    axes[0].set_xlim(-0.14, 0.14)
    axes[0].set_ylim(-0.03, 0.28)
    axes[2].legend(loc="upper left", fontsize=8)
    fig.suptitle(
        "ProMP of the insertion: mean and +-2 std, + observations (noise variance "
        f"{OBSERVATION_VARIANCE:g} m^2); motion from top to bottom"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("runs/examples/promp_fig5.png"))
