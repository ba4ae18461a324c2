"""The task ProMP of ``train``: fitted on the demonstrations triangulated from start to end."""

import json

import numpy as np

from taskverify.dataset import Workspace
from taskverify.status.promp_fit import covering, fit_task_promp
from taskverify.tasks import load_task


def write_demos(root, demos):
    folder = Workspace(root).extraction("insertion")
    folder.mkdir(parents=True)
    frames = [
        [{"phase": float(k), "relative_position": [*map(float, p)]} for k, p in d] for d in demos
    ]
    doc = {"demos": [{"frames": f} for f in frames]}
    (folder / "trajectories.json").write_text(json.dumps(doc))


def descent(n, end_phase=1.0, offset=0.0):
    """A demonstration coming down onto its target; frames up to ``end_phase`` only."""
    k = np.linspace(0, 1, n)
    path = np.c_[0.1 * (1 - k) + offset, 0.05 * (1 - k), 0.03 + 0.1 * (1 - k) ** 2]
    return [(a, p) for a, p in zip(k, path, strict=True) if a <= end_phase + 1e-9]


def test_a_demonstration_that_stops_early_does_not_bend_the_mean(tmp_path):
    # one demo lost its object at k = 0.5, with an odd last stretch (as a tracker drifting
    # before it loses the part): fitted alone, its free late weights swing far
    odd = descent(30, 0.5)
    bend = np.array([0.0, -0.04, 0.03])
    odd[-3:] = [(k, p + bend) for k, p in odd[-3:]]
    write_demos(tmp_path, [descent(30), descent(30, offset=0.004), odd])
    promp = fit_task_promp(Workspace(tmp_path), load_task("insertion"))
    assert promp.n_demos == 2
    k = np.linspace(0, 1, 21)
    full = np.array([p for _, p in descent(21)])
    np.testing.assert_allclose(promp.mean(k), full + np.array([0.002, 0, 0]), atol=0.003)


def test_without_a_covering_demonstration_all_are_used(tmp_path):
    write_demos(tmp_path, [descent(30, 0.8), descent(30, 0.7, offset=0.004)])
    assert fit_task_promp(Workspace(tmp_path), load_task("insertion")).n_demos == 2


def test_covering_needs_both_ends():
    k = np.linspace(0, 1, 11)
    assert covering([k, k[:9], k[2:], k[1:10]]) == [0, 3]
