"""The success verifier on a toy task whose success differs from a near miss by a few
pixels, its calibration, its files, and the estimator's use of it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.evaluation.metrics import calibration_error, roc_auc
from taskverify.geometry.windows import crop, target_window
from taskverify.models.verifier import SuccessVerifier, VerifierModel, train_verifier

SIZE = 32  # toy crop side


@dataclass
class Toy:
    """A toy scene: a grey block with a dark hole and a red peg ``offset`` px from it."""

    label: int
    offset: tuple[float, float]
    task: str = "toy"
    instance: str = "a"
    kind: str = ""


def draw(s: Toy, rng: np.random.Generator) -> np.ndarray:
    img = np.full((SIZE, SIZE, 3), rng.integers(90, 170), np.uint8)
    img += rng.integers(0, 12, img.shape, dtype=np.uint8)
    c = SIZE // 2 + rng.integers(-2, 3, 2)
    grey = int(rng.integers(180, 230))
    img[c[1] - 8 : c[1] + 8, c[0] - 8 : c[0] + 8] = grey
    img[c[1] - 2 : c[1] + 2, c[0] - 2 : c[0] + 2] = 40
    x, y = int(round(c[0] + s.offset[0])), int(round(c[1] + s.offset[1]))
    peg = (int(rng.integers(150, 255)), int(rng.integers(0, 60)), int(rng.integers(0, 60)))
    img[y - 2 : y + 2, x - 2 : x + 2] = peg
    return img


def toy_set(rng, n, directions, magnitude=(4, 7), instance="a"):
    """Half successes (the peg in its hole), half near misses along ``directions``."""
    out = []
    for i in range(n):
        if i % 2 == 0:
            out.append(Toy(1, (0.0, 0.0), instance=instance))
        else:
            a = directions[rng.integers(len(directions))]
            m = rng.uniform(*magnitude)
            out.append(Toy(0, (m * np.cos(a), m * np.sin(a)), instance=instance))
    return out


DIAGONALS = [np.pi / 4 + k * np.pi / 2 for k in range(4)]
AXES = [k * np.pi / 2 for k in range(4)]


@pytest.fixture(scope="module")
def toy_model():
    rng = np.random.default_rng(0)
    train = toy_set(rng, 600, DIAGONALS)
    model, stats = train_verifier(train, draw, ["toy"], steps=300, batch=32, seed=0, crop=SIZE)
    return model, stats


def _scores(model, items, seed=1):
    rng = np.random.default_rng(seed)
    return np.array([model.probability("toy", [draw(s, rng)]) for s in items])


def test_the_verifier_tells_a_few_pixels_apart_and_refuses_an_unseen_near_miss(toy_model):
    model, _ = toy_model
    rng = np.random.default_rng(5)
    done = [Toy(1, (0.0, 0.0)) for _ in range(60)]
    # near misses along directions training never showed (the axes, not the diagonals)
    unseen = [Toy(0, (4.0 * np.cos(a), 4.0 * np.sin(a))) for a in AXES for _ in range(15)]
    p_done, p_miss = _scores(model, done), _scores(model, unseen)
    assert np.mean(p_done >= 0.5) >= 0.9
    assert np.mean(p_miss < 0.5) >= 0.9
    assert roc_auc(np.r_[p_done, p_miss], np.r_[np.ones(60), np.zeros(60)]) > 0.95
    del rng


def test_its_probability_is_calibrated_on_held_out_data(toy_model):
    model, stats = toy_model
    assert stats["sources"]["toy"] == {"": 600}
    rng = np.random.default_rng(9)
    items = toy_set(rng, 300, DIAGONALS + AXES, magnitude=(3, 8))
    p = _scores(model, items, seed=3)
    truth = np.array([s.label for s in items], bool)
    assert calibration_error(p, truth) < 0.1


def test_no_crop_means_nothing_judged():
    model = VerifierModel(SuccessVerifier(["toy"], crop=SIZE))
    assert model.probability("toy", []) is None
    with pytest.raises(InputError, match="not 'other'"):
        model.probability("other", [np.zeros((SIZE, SIZE, 3), np.uint8)])


def test_a_saved_verifier_loads_with_the_same_answers_and_foreign_files_are_refused(
    tmp_path, toy_model
):
    model, _ = toy_model
    model.save(tmp_path / "v")
    again = VerifierModel.load(tmp_path / "v")
    rng = np.random.default_rng(2)
    crops = [draw(Toy(1, (0, 0)), rng), draw(Toy(0, (5, 0)), rng)]
    assert again.context == model.context and again.net.widths == model.net.widths
    np.testing.assert_allclose(again.logits("toy", crops), model.logits("toy", crops), atol=1e-5)
    (tmp_path / "v" / "model.safetensors").write_bytes(b"not weights")
    with pytest.raises(InputError, match="model.safetensors"):
        VerifierModel.load(tmp_path / "v")
    (tmp_path / "v" / "verifier.json").write_text('{"format": "other"}')
    with pytest.raises(InputError, match="verifier.json"):
        VerifierModel.load(tmp_path / "v")


def test_windows_and_crops_follow_the_box_also_at_the_image_border():
    assert target_window([10, 20, 30, 60], context=2.0) == (20.0, 40.0, 80.0)
    img = np.zeros((100, 120, 3), np.uint8)
    img[40:60, 50:70] = 255  # a white square, centre (60, 50)
    c = crop(img, (60, 50, 40), 16)
    assert c.shape == (16, 16, 3)
    assert c[8, 8].min() == 255 and c[0, 0].max() == 0
    edge = crop(img, (0, 0, 50), 16)  # mostly outside: the border repeats, no error
    assert edge.shape == (16, 16, 3)


def test_auc_matches_the_rank_statistic_with_ties():
    s = [0.1, 0.4, 0.35, 0.8, 0.4]
    t = [0, 0, 1, 1, 1]
    # pairs (pos, neg): (0.35,0.1)=1 (0.35,0.4)=0 (0.8,.)=1,1 (0.4,0.1)=1 (0.4,0.4)=0.5
    assert roc_auc(s, t) == pytest.approx(4.5 / 6)
    assert np.isnan(roc_auc([0.2, 0.3], [1, 1]))
    assert calibration_error([0.0, 1.0], [False, True]) == 0.0
    assert calibration_error([0.9] * 10, [True] * 5 + [False] * 5) == pytest.approx(0.4)
