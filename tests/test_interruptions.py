"""Interruptions: ``record``, ``synth`` and ``train`` killed with SIGKILL at random moments,
then re-run. After every kill no file under its final name is corrupt (every JSON parses,
every image decodes, every safetensors and .npz file opens); the re-run completes, and its
outputs equal those of an uninterrupted run with the same seed: recordings and synthetic
images byte for byte, and trained weights bit for bit on a CPU, so the training metrics agree
(checked to a relative tolerance of 1e-6).

The default suite runs one kill of each on small inputs (a one-instance spec for record,
the toy generator and data set for synth and train). Each is killed at a point of progress
drawn from a seeded generator (a random number of frames or images written, a random
training step): the child process, driven by a small script, stops itself right after that
write (:data:`PAUSE`) and is killed there, so the kill lands mid-work however slow or busy
the machine is. The ``slow`` tests kill the real CLI verbs several times each on a tiny
end-to-end workspace at random moments (``make test-slow``); a process that finished before
its kill is not counted as a kill survived.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from taskverify.dataset import read_image, read_json
from taskverify.errors import InputError
from tests.kill_counts import KILLS

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
TV = [sys.executable, "-m", "taskverify.cli.main"]
RTOL = 1e-6  # tolerance stated for the training metrics of a resumed run


# ------------------------------------------------------------------------------ helpers
def spawn(argv, log: Path) -> subprocess.Popen:
    """Start a command in its own process group (so its children die with it)."""
    with open(log, "ab") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(
            [str(a) for a in argv], stdout=out, stderr=out, env=ENV, start_new_session=True
        )


def kill_after(proc: subprocess.Popen, seconds: float, ready=lambda: True) -> bool:
    """SIGKILL ``proc``'s group ``seconds`` after ``ready()`` first holds; True if it was
    still running (a real interruption), False if it had finished."""
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None:
            return False
        if time.monotonic() - t0 > 300:
            raise AssertionError("the run never got ready to be killed")
        time.sleep(0.01)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=60)
    return proc.returncode == -signal.SIGKILL


# Prepended to a child's script: ``pause_after(module, name, n, marker)`` wraps the
# function ``module.name`` so that its n-th call returns, touches ``marker`` and then
# sleeps until the test kills the process.
PAUSE = textwrap.dedent(
    """
    import pathlib, time

    def pause_after(module, name, n, marker):
        real, calls = getattr(module, name), [0]

        def wrapper(*args, **kwargs):
            out = real(*args, **kwargs)
            calls[0] += 1
            if calls[0] == n:
                pathlib.Path(marker).touch()
                time.sleep(3600)
            return out

        setattr(module, name, wrapper)
    """
)


def kill_when_paused(argv, folder: Path, log: Path, marker: Path) -> int:
    """Run ``argv`` (a script that pauses with :data:`PAUSE`) and SIGKILL it once it has
    paused; check that no file under ``folder`` is corrupt. Returns 1 (one kill survived)."""
    proc = spawn(argv, log)
    killed = kill_after(proc, 0.0, marker.exists)
    assert killed, "the run ended before it reached its pause: " + log.read_text()[-3000:]
    assert corrupt_files(folder) == []
    return 1


def run_ok(argv, log: Path) -> float:
    t0 = time.monotonic()
    proc = spawn(argv, log)
    assert proc.wait(timeout=900) == 0, log.read_text()[-3000:]
    return time.monotonic() - t0


def corrupt_files(root: Path) -> list[str]:
    """Final-named files under ``root`` that do not read back (temporaries ``.*.tmp`` left by
    a kill are not final names and are skipped)."""
    bad = []
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.name.endswith(".tmp"):
            continue
        try:
            if p.suffix in (".json",):
                read_json(p)
            elif p.suffix == ".jsonl":
                for line in p.read_text().splitlines():
                    json.loads(line)
            elif p.suffix in (".png", ".jpg", ".jpeg"):
                read_image(p)
            elif p.suffix == ".safetensors":
                from safetensors import safe_open

                with safe_open(str(p), framework="pt") as f:
                    for k in f.keys():
                        f.get_tensor(k)
            elif p.suffix == ".npz":
                with np.load(p, allow_pickle=False) as z:
                    for k in z.files:
                        z[k]
        except Exception as exc:  # any failure to read back is corruption
            bad.append(f"{p.relative_to(root)}: {exc}")
    return bad


def tree(root: Path, skip=()) -> dict[str, str]:
    """Content hash of every final-named file under ``root`` (minus ``skip`` names)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.endswith(".tmp") and p.name not in skip
    }


def kills_at_progress(argv, folder, log, rng, thresholds, progress, jitter=0.2) -> int:
    """Kill ``argv`` once per threshold, when ``progress(t_start) >= threshold`` (plus up to
    ``jitter`` s); checks for corrupt files after each; returns the kills that interrupted."""
    n = 0
    for threshold in thresholds:
        t_start = time.time()
        proc = spawn(argv, log)
        ready = lambda t=threshold, t0=t_start: progress(t0) >= t  # noqa: E731
        if kill_after(proc, float(rng.uniform(0.0, jitter)), ready):
            n += 1
        else:
            assert proc.returncode == 0, log.read_text()[-3000:]
        assert corrupt_files(folder) == []
    return n


def count(verb: str, n: int) -> None:
    KILLS[verb] = KILLS.get(verb, 0) + n


# ------------------------------------------------------------------------------ record
SMALL_RECORD = [
    "--set",
    "record.demo_frames=6",
    "--set",
    "record.success_captures=3",
    "--set",
    "record.eval_frames=6",
    "--set",
    "record.background_episodes=1",
    "--set",
    "record.background_frames=2",
    "--set",
    "record.workers=1",
]


def one_instance_spec(folder: Path) -> Path:
    """The toolbox spec with its first (learned) instance only: the smallest recording."""
    text = (resources.files("taskverify.tasks") / "toolbox.toml").read_text()
    head, first, *_ = text.split("[[instances]]")
    path = folder / "toolbox1.toml"
    path.write_text(head + "[[instances]]" + first)
    return path


RECORD_DRIVER = PAUSE + textwrap.dedent(
    """
    import sys
    from taskverify.cli.main import main
    from taskverify.dataset import episode

    pause_after(episode, "write_image", int(sys.argv[1]), sys.argv[2])
    sys.exit(main(sys.argv[3:]))
    """
)


def test_record_killed_at_a_random_moment_resumes_to_the_same_recordings(tmp_path, capsys):
    from taskverify.cli.main import main

    spec = one_instance_spec(tmp_path)
    log = tmp_path / "log.txt"
    args = ["--task", spec, "--seed", "3", *SMALL_RECORD]
    assert main([str(a) for a in ["record", tmp_path / "whole", *args]]) == 0
    cut = tmp_path / "cut"
    total = len(list((tmp_path / "whole").rglob("*.png")))
    rng = np.random.default_rng(11)
    # killed right after a random number of its frames (and masks) are on disk
    k = int(rng.integers(1, int(0.8 * total)))
    marker = tmp_path / "paused"
    argv = [sys.executable, "-c", RECORD_DRIVER, k, marker, "record", cut, *args]
    n = kill_when_paused([str(a) for a in argv], cut, log, marker)
    assert main([str(a) for a in ["record", cut, *args]]) == 0  # resumes
    assert "already done" in capsys.readouterr().out  # it kept what was finished
    assert corrupt_files(cut) == []
    assert tree(cut) == tree(tmp_path / "whole")
    count("record", n)


# ------------------------------------------------------------------------------ synth
SYNTH_DRIVER = PAUSE + textwrap.dedent(
    """
    import dataclasses, sys
    from taskverify.config import Config, SynthConfig
    from taskverify.dataset import Workspace
    from taskverify.stages import synth as stage
    from taskverify.synth import SynthGenerator, writer
    from taskverify.synth.toy import toy_sources
    from taskverify.tasks import category_names, load_task

    def toy_generator(ws, specs, cfg, seed, backgrounds=None):
        srcs = [toy_sources("insertion", 0), toy_sources("toolbox", 1)]
        return SynthGenerator(srcs, category_names([s.spec for s in srcs]), cfg, seed=seed)

    def synth(folder, count, seed, pause=0, marker=None):
        writer.build_generator = toy_generator  # toy sources stand in for an extraction
        if pause:
            pause_after(writer, "write_image", pause, marker)
        cfg = SynthConfig()
        if hasattr(cfg, "demonstration_frames"):
            cfg = dataclasses.replace(cfg, demonstration_frames=False)
        ws = Workspace(folder)
        ws.create(seed=0)
        specs = [load_task("insertion"), load_task("toolbox")]
        config = Config(seed=seed, synth=cfg)
        return dict(stage.run(ws, specs, config, False, count=count, workers=1).details)

    if __name__ == "__main__":
        print(synth(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]))
    """
)


def _synth_here(folder: Path, count: int, seed: int, monkeypatch) -> float:
    from taskverify.synth import writer

    monkeypatch.setattr(writer, "build_generator", writer.build_generator)  # restored after
    scope: dict = {"__name__": "driver"}
    exec(SYNTH_DRIVER, scope)
    t0 = time.monotonic()
    scope["synth"](folder, count, seed)
    return time.monotonic() - t0


def test_synth_killed_at_a_random_moment_resumes_to_the_same_dataset(tmp_path, monkeypatch):
    log = tmp_path / "log.txt"
    _synth_here(tmp_path / "whole", 40, 5, monkeypatch)
    cut = tmp_path / "cut"
    # an older, finished dataset (another seed) is there: the kill must not leave its labels
    # marked done over the new images
    _synth_here(cut, 40, 4, monkeypatch)
    rng = np.random.default_rng(12)
    k = int(rng.integers(1, 30))  # killed right after a random number of its 40 images
    marker = tmp_path / "paused"
    argv = [sys.executable, "-c", SYNTH_DRIVER, cut, 40, 5, k, marker]
    n = kill_when_paused([str(a) for a in argv], cut, log, marker)
    assert not (cut / "synth" / "done.json").exists()
    assert not (cut / "synth" / "annotations.json").exists()
    _synth_here(cut, 40, 5, monkeypatch)
    assert corrupt_files(cut) == []
    skip = ("done.json",)  # holds the run's timing
    assert tree(cut / "synth", skip) == tree(tmp_path / "whole" / "synth", skip)
    count("synth", n)


# ------------------------------------------------------------------------------ train
TRAIN_DRIVER = PAUSE + textwrap.dedent(
    """
    import json, sys
    from taskverify.config import TrainConfig
    from taskverify.models import checkpoint, train_detector, train_regressor
    from taskverify.models.toy import TOY_SYMMETRY_ORDERS

    if len(sys.argv) > 5:  # pause once this many checkpoints are saved
        pause_after(checkpoint, "save_checkpoint", int(sys.argv[5]), sys.argv[6])

    cfg = TrainConfig(**json.loads(sys.argv[3]))
    if sys.argv[4] == "detector":
        r = train_detector(sys.argv[1], sys.argv[2], cfg, seed=5)
    else:
        r = train_regressor(sys.argv[1], sys.argv[2], TOY_SYMMETRY_ORDERS, cfg, seed=5)
    print("done", r.step)
    """
)
TOY_TRAIN = {
    "detector_min_size": 64,
    "detector_max_size": 80,
    "detector_iterations": 10,
    "detector_batch": 2,
    "detector_lr": 0.01,
    "detector_warmup": 2,
    "detector_rois_per_image": 32,
    "detector_rpn_pre_nms": 200,
    "detector_rpn_post_nms": 100,
    "regressor_crop": 32,
    "regressor_iterations": 12,
    "regressor_batch": 4,
    "regressor_warmup": 2,
    "verifier_steps": 4,
    "verifier_bank": 16,
    "verifier_batch": 8,
    "val_fraction": 0.25,
    "val_every": 3,
    "val_images": 3,
    "checkpoint_every": 1,
    "threads": 1,
    "device": "cpu",
}


def _step_of(folder: Path) -> int:
    try:
        return int(read_json(folder / "config.json").get("step", 0))
    except (InputError, AttributeError, ValueError):
        return 0


def assert_same_training(a: Path, b: Path) -> None:
    """Same weights (bit for bit) and the same validation history (to RTOL)."""
    from safetensors import safe_open

    ca, cb = read_json(a / "config.json"), read_json(b / "config.json")
    assert ca["step"] == cb["step"] and ca["complete"] and cb["complete"]
    assert [h["step"] for h in ca["history"]] == [h["step"] for h in cb["history"]]
    for ha, hb in zip(ca["history"], cb["history"], strict=True):
        for k, v in ha.items():
            if isinstance(v, float):
                assert hb[k] == pytest.approx(v, rel=RTOL, abs=1e-12), (k, v, hb[k])
    with (
        safe_open(str(a / "model.safetensors"), "pt") as fa,
        safe_open(str(b / "model.safetensors"), "pt") as fb,
    ):
        assert sorted(fa.keys()) == sorted(fb.keys())
        for k in fa.keys():
            assert fa.get_tensor(k).equal(fb.get_tensor(k)), k


def _train_here(coco: Path, out: Path, kind: str):
    from taskverify.config import TrainConfig
    from taskverify.models import train_detector, train_regressor
    from taskverify.models.toy import TOY_SYMMETRY_ORDERS

    cfg = TrainConfig(**TOY_TRAIN)
    if kind == "detector":
        return train_detector(coco, out, cfg, seed=5)
    return train_regressor(coco, out, TOY_SYMMETRY_ORDERS, cfg, seed=5)


@pytest.mark.parametrize("kind", [pytest.param("detector", marks=pytest.mark.slow), "regressor"])
def test_training_killed_at_a_random_moment_resumes_to_the_same_model(kind, tmp_path):
    from taskverify.models.toy import write_toy_coco

    coco = write_toy_coco(tmp_path / "toy", 12, seed=5, width=80, height=64)
    log = tmp_path / "log.txt"
    _train_here(coco, tmp_path / "whole", kind)
    cut = tmp_path / "cut"
    rng = np.random.default_rng(13 if kind == "detector" else 14)
    # killed right after a random checkpointed step
    k = int(rng.integers(1, TOY_TRAIN[f"{kind}_iterations"] // 2))  # a random step
    marker = tmp_path / "paused"
    argv = [sys.executable, "-c", TRAIN_DRIVER, coco, cut, json.dumps(TOY_TRAIN), kind, k, marker]
    n = kill_when_paused([str(a) for a in argv], cut, log, marker)
    resumed_from = _step_of(cut)
    assert 1 <= resumed_from < TOY_TRAIN[f"{kind}_iterations"]
    assert corrupt_files(cut) == []
    result = _train_here(coco, cut, kind)  # resumes from its checkpoint
    assert result.step == TOY_TRAIN[f"{kind}_iterations"]
    assert corrupt_files(cut) == []
    assert_same_training(tmp_path / "whole", cut)
    count("train", n)


# ------------------------------------------------------------------------------ the real CLI
TINY = [
    "record.demo_frames=16",
    "record.success_captures=3",
    "record.eval_frames=6",
    "record.background_episodes=1",
    "record.background_frames=2",
    "record.workers=1",
    "extract.particles=60",
    "extract.proposals=60",
    "synth.count=48",
    "train.detector_iterations=8",
    "train.regressor_iterations=8",
    "train.val_every=4",
    "train.val_images=4",
    "train.detector_batch=2",
    "train.regressor_batch=8",
    "train.verifier_steps=4",
    "train.verifier_bank=16",
    "train.verifier_batch=8",
    "train.checkpoint_every=1",
    "train.threads=1",
    "train.device='cpu'",
]
SETS = [a for s in TINY for a in ("--set", s)]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A toolbox workspace recorded and extracted without interruption (the baseline of
    the record test, the input of the others), and the seconds recording took."""
    root = tmp_path_factory.mktemp("killed")
    ws, log = root / "ws", root / "log.txt"
    seconds = run_ok([*TV, "record", ws, "--task", "toolbox", *SETS], log)
    run_ok([*TV, "extract", ws, "--task", "toolbox", *SETS], log)
    return ws, seconds


@pytest.mark.slow
def test_cli_record_survives_three_kills(recorded, tmp_path):
    ws, _ = recorded
    cut, log = tmp_path / "cut", tmp_path / "log.txt"
    argv = [*TV, "record", cut, "--task", "toolbox", *SETS]
    total = len(list((ws / "recordings").rglob("*.png")))
    rng = np.random.default_rng(21)
    # killed when a random number of frames (in increasing order) is on disk
    thresholds = sorted(rng.choice(np.arange(1, int(0.9 * total)), 3, replace=False))
    n = kills_at_progress(argv, cut, log, rng, thresholds, lambda t0: len(list(cut.rglob("*.png"))))
    assert n >= 1, "no run was still going when it was killed"
    run_ok(argv, log)
    assert tree(cut / "recordings") == tree(ws / "recordings")
    count("record", n)


@pytest.mark.slow
def test_cli_synth_survives_three_kills(recorded, tmp_path):
    ws, _ = recorded
    whole, cut, log = tmp_path / "whole", tmp_path / "cut", tmp_path / "log.txt"
    shutil.copytree(ws, whole)
    shutil.copytree(ws, cut)
    argv = ["--task", "toolbox", "--workers", "1", *SETS]
    run_ok([*TV, "synth", whole, *argv], log)
    images = cut / "synth" / "images"
    total = len(list((whole / "synth" / "images").glob("*.jpg")))
    rng = np.random.default_rng(22)

    def written_since(t0: float) -> int:  # images this run has written
        return sum(p.stat().st_mtime >= t0 for p in images.glob("*.jpg")) if images.exists() else 0

    # each run makes the whole data set again: killed after a random number of images
    thresholds = rng.integers(1, int(0.9 * total), 3)
    n = kills_at_progress([*TV, "synth", cut, *argv], cut, log, rng, thresholds, written_since)
    assert n >= 1, "no run was still going when it was killed"
    run_ok([*TV, "synth", cut, *argv], log)
    skip = ("done.json",)
    assert tree(cut / "synth", skip) == tree(whole / "synth", skip)
    count("synth", n)


@pytest.mark.slow
def test_cli_train_survives_three_kills_and_ends_with_the_same_metrics(recorded, tmp_path):
    ws, _ = recorded
    whole, log = tmp_path / "whole", tmp_path / "log.txt"
    shutil.copytree(ws, whole)
    run_ok([*TV, "synth", whole, "--task", "toolbox", "--workers", "1", *SETS], log)
    cut = tmp_path / "cut"
    shutil.copytree(whole, cut)
    argv = ["--task", "toolbox", *SETS]
    run_ok([*TV, "train", whole, *argv], log)
    models = cut / "models"
    # Three kills at random points of the training: after a random step of the detector or
    # of the regressor (in order), plus a random fraction of a second.
    rng = np.random.default_rng(23)
    points = sorted(rng.choice(14, size=3, replace=False))
    steps, n = [], 0  # detector + regressor steps checkpointed when killed
    for point in points:
        kind, k = ("detector", point + 1) if point < 7 else ("regressor", point - 6)
        proc = spawn([*TV, "train", cut, *argv], log)
        ready = lambda kind=kind, k=k: _step_of(models / kind) >= k  # noqa: E731
        if kill_after(proc, float(rng.uniform(0.0, 0.3)), ready):
            n += 1
            steps.append(sum(_step_of(models / m) for m in ("detector", "regressor")))
        else:
            assert proc.returncode == 0, log.read_text()[-3000:]
        assert corrupt_files(cut) == []
    assert n >= 1, "no run was still going when it was killed"
    assert any(0 < k < 16 for k in steps), steps  # a re-run resumed from a checkpoint
    run_ok([*TV, "train", cut, *argv], log)
    for kind in ("detector", "regressor"):
        assert_same_training(whole / "models" / kind, models / kind)
    a = read_json(whole / "models" / "estimator.json")
    assert read_json(models / "estimator.json") == a
    count("train", n)


# ------------------------------------------------------------------------------ checkpoints
class Killed(BaseException):
    """Stands for SIGKILL at one point of a save (nothing after it runs)."""


def test_a_checkpoint_save_killed_at_any_point_still_loads(tmp_path, monkeypatch):
    """Every rename of a checkpoint save (the atomic writes' and the transaction's own) is
    a point where a kill may land: at each, what is on disk loads, at the old or the new
    step, with the weights of that step."""
    import torch

    from taskverify.models import checkpoint as ckpt

    def net_at(value: float):
        net = torch.nn.Linear(3, 2)
        with torch.no_grad():
            for p in net.parameters():
                p.fill_(value)
        opt = torch.optim.SGD(net.parameters(), lr=0.1, momentum=0.9)
        net(torch.ones(1, 3)).sum().backward()
        opt.step()
        return net, opt

    real_replace = ckpt.os.replace
    n_points = None
    for k in range(12):
        folder = tmp_path / f"k{k}"
        net1, opt1 = net_at(1.0)
        ckpt.save_checkpoint(folder, "regressor", net1, {"step": 1}, opt1)
        net2, opt2 = net_at(2.0)
        calls = [0]

        def replace(src, dst, calls=calls, k=k):
            if calls[0] == k:
                raise Killed
            calls[0] += 1
            return real_replace(src, dst)

        monkeypatch.setattr(ckpt.os, "replace", replace)
        try:
            ckpt.save_checkpoint(folder, "regressor", net2, {"step": 2}, opt2)
            n_points = n_points or k  # the save needed k renames: every point was tried
        except Killed:
            pass
        finally:
            monkeypatch.setattr(ckpt.os, "replace", real_replace)
        step = read_json(folder / "config.json")["step"]
        probe, opt = net_at(0.0)
        ckpt.load_weights(probe, folder / ckpt.MODEL_FILE, step)
        ckpt.load_optimizer(folder, probe, opt, step)
        saved = {1: (net1, opt1), 2: (net2, opt2)}[step]
        assert torch.equal(probe.weight, saved[0].weight), (k, step)
        buf = saved[1].state[saved[0].weight]["momentum_buffer"]
        assert torch.equal(opt.state[probe.weight]["momentum_buffer"], buf), (k, step)
        if n_points is not None:
            break
    assert n_points is not None and n_points >= 4  # model, optimizer, config, 2 renames
