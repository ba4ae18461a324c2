"""Typed configuration of every stage, two named profiles, TOML loading, CLI overrides.

``Config.profile("quick")`` is sized so that the whole demo runs in minutes on two CPU
cores; ``Config.profile("paper")`` follows the paper's sizes (section II-III). A TOML file
may override any field, by section::

    profile = "quick"
    [train]
    detector_iterations = 3000
    [guide]
    max_steps = 40

and so may the CLI: ``--set train.detector_iterations=3000``. There is no global config:
each stage receives its dataclass. :func:`config_hash` gives a stable hash of a stage's
config, used to skip work already done with the same settings.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from taskverify.errors import InputError

PROFILES = ("quick", "paper")

# Integer settings are counts or sizes: >= 0, or at least this (an override below is an
# InputError).
STR_CHOICES = {
    "object_source": ("vision", "robot"),
    "labelled_centre": ("hull", "mask"),
    "target_point": ("regression", "box"),
    "success_source": ("verifier", "detector"),
}  # text fields with fixed values
UNIT_SUFFIXES = ("_probability", "_fraction")  # number fields that must lie in [0, 1]
NUMBER_RANGE = {"verifier_context": (1.0, 10.0), "verifier_lr": (1e-8, 1.0)}  # inclusive
INT_MINIMUM = {
    "frames_of_trial": -1,
    **dict.fromkeys(
        (
            "width",
            "height",
            "count",
            "detector_min_size",
            "detector_max_size",
            "detector_batch",
            "detector_head_dim",
            "detector_roi_size",
            "detector_rois_per_image",
            "detector_rpn_pre_nms",
            "detector_rpn_post_nms",
            "regressor_crop",
            "regressor_batch",
            "regressor_head_dim",
            "verifier_steps",
            "verifier_batch",
            "verifier_bank",
            "val_every",
            "checkpoint_every",
            "goal_window",
        ),
        1,
    ),
}


@dataclass(frozen=True)
class RecordConfig:
    """Simulated recording (docs/design.md §4)."""

    demos_per_instance: int = 1
    demo_frames: int = 30  # frames per demonstration episode
    success_captures: int = 8  # completed-assembly captures per instance
    background_episodes: int = 4  # empty-scene captures per task (synthesis backgrounds)
    background_frames: int = 3  # frames per empty-scene capture
    eval_episodes_per_instance: int = 1
    eval_frames: int = 20  # frames per evaluation episode
    width: int = 400
    height: int = 320
    workers: int = 2  # processes
    condition: str = "same"
    image_format: str = ".jpg"  # RGB frames (label masks are always PNG)


@dataclass(frozen=True)
class ExtractConfig:
    """Trajectory extraction (appearance model + probabilistic pose tracking).

    See :mod:`taskverify.extraction`. Scores are kernel correlations normalised by the
    model's self-match (1 = perfect); pixels are full-resolution image pixels.
    """

    particles: int = 200  # particles per part and camera (tracking and refinement)
    proposals: int = 200  # Hough proposals scored per global search
    scales: tuple[float, ...] = (0.7, 0.8, 0.9, 1.0, 1.12, 1.25, 1.4)  # global search
    reseed_fraction: float = 0.2  # particles re-seeded from fresh proposals per frame
    lost_score: float = 0.3  # normalised detection score below which a frame is "lost"
    seed: int = 0  # subsampling and particle noise
    edge_points: int = 120  # model budget: edge points (undirected orientation)
    gradient_points: int = 60  # model budget: interior gradient points (directed)
    color_points: int = 60  # model budget: Lab colour points
    min_edge_points: int = 12  # fewer edge points in a mask: InputError
    canny_low: float = 20.0  # Canny hysteresis on the Lab colour gradient (Sobel units)
    canny_high: float = 50.0
    motion_px: float = 3.0  # object diffusion per frame, pixels
    target_motion_px: float = 1.0  # target diffusion per frame (it rests), pixels
    search_radius_px: float = 32.0  # re-seeding window around the prediction
    prior_weight: float = 0.005  # score given up 1 motion-sigma away from the prediction
    max_reprojection_px: float = 8.0  # triangulated centres above this RMS error: rejected
    max_jump_m: float = 0.02  # 3-D points this far from where their neighbours put them: rejected
    cutouts_per_demo: int = 4  # extra cut-outs per part and camera from tracked frames
    cutout_min_score: float = 0.75  # a tracked frame gives a cut-out above this score
    # The held object's labelled centre in its model views: "hull", the image of the
    # centroid of the visual hull of its masks in all cameras (one 3-D point for every
    # camera), or "mask", each mask's own centroid (each camera then labels another 3-D
    # point); see extraction.pipeline.labelled_centres
    labelled_centre: str = "hull"


@dataclass(frozen=True)
class SynthConfig:
    """Compositing of training images around the demonstrated trajectories."""

    count: int = 1500
    position_spread_px: float = 25.0
    scale_jitter: float = 0.15
    rotation_jitter_rad: float = 0.35
    distractors: int = 2
    occlusion_probability: float = 0.3
    success_fraction: float = 0.35
    demonstration_frames: bool = True  # also train on the labelled demo frames (synth.real)
    image_format: str = ".jpg"


@dataclass(frozen=True)
class TrainConfig:
    """Detector (Faster R-CNN) and pose-regressor training (paper II-A).

    Iterations count SGD steps; ``*_batch`` is images (detector) or crops (regressor) per
    step. ``*_lr_steps`` are fractions of the iterations where the learning rate drops
    tenfold, after a linear warm-up of ``*_warmup`` steps. Object sizes are full-image
    pixels (the anchors are scaled to the internal resolution). See ``taskverify.models``.
    """

    detector_backbone: str = "small"  # "small" (quick) or "zf" (paper)
    # "small" backbone layers, 1.8x cheaper per step than (32, 48, 64, 96, 128, 128); at 1000
    # steps they reached a synth-val recall of 0.39 (the wider ones 0.32, measured on the
    # earlier synthetic-only set, so not a like-for-like comparison)
    detector_widths: tuple[int, ...] = (16, 32, 48, 64, 96, 96)
    # Internal resolution. At 320 / 400 (the full image; the same images, seed and 3000
    # steps) the detector took 1238 s instead of 408 and the success F1 over all frames
    # came out no better: insertion / plier_strip / toolbox 0.76 / 0.69 / 0.57 against
    # 0.83 / 0.72 / 0.58 on make demo's evaluation set, 0.82 / 0.71 / 0.67 against 0.91 /
    # 0.75 / 0.60 on a second (record --seed 1), 0.56 / 0.50 / 0.10 against 0.63 / 0.63 /
    # 0.42 on a background one (--seed 2 --condition background)
    detector_min_size: int = 160  # internal resolution (shorter side), pixels
    detector_max_size: int = 200  # internal resolution (longer side at most), pixels
    # 1500 -> 3000 steps (RoI max-pooling): insertion F1 0.18 -> 0.54 (quick eval set); with
    # RoI-align, 48 RoIs per image and 500/250 proposals, 2400 steps cost as much as those
    # 3000 and took the insertion box-centre error from 10.6 to 5.7 px (F1 alike). With
    # RoI-align's faster backward (models.detector.FastTrainRoIAlign) 3000 steps cost less
    # than 2250 did: on the same images, validation recall 0.60 -> 0.65, success F1
    # (insertion / plier_strip / toolbox) 0.38 / 0.65 / 0.00 -> 0.50 / 0.64 / 0.44.
    # 9000 steps (996 s against 408, past the quick profile's 10 minutes; the same images
    # and seed): validation recall 0.65 -> 0.76; success F1 over all frames 0.79 / 0.71 /
    # 0.70 against 0.83 / 0.72 / 0.58 on make demo's evaluation set, 0.78 / 0.73 / 0.72
    # against 0.91 / 0.75 / 0.60 on a second (record --seed 1), 0.49 / 0.71 / 0.62 against
    # 0.63 / 0.63 / 0.42 on a background one: toolbox better, insertion worse (on the
    # second set 29 true successes refused against 0, 21 of them because its object class
    # now fires on a peg in its hole), the novel toolbox still never a success
    detector_iterations: int = 3000
    detector_batch: int = 4
    detector_lr: float = 0.02
    detector_warmup: int = 100
    detector_lr_steps: tuple[float, ...] = (0.75,)
    detector_object_sizes: tuple[float, ...] = (16.0, 32.0, 64.0, 128.0, 256.0)
    detector_aspect_ratios: tuple[float, ...] = (0.5, 1.0, 2.0)
    detector_head_dim: int = 256  # box head MLP width (4096 in the paper's ZF net)
    detector_roi_pool: str = "align"  # "align" (RoI-align) or "pool" (max-pooling, the paper)
    detector_roi_size: int = 7  # pooled side (6 in the paper's ZF net)
    detector_rois_per_image: int = 48  # sampled RoIs per image for the box head
    detector_rpn_pre_nms: int = 500  # proposals kept before / after NMS in training
    detector_rpn_post_nms: int = 250
    # At inference: a scene holds a few parts, and the box head's cost grows with the
    # proposals: 250 -> 50 took `assess` of a frame pair from 0.38 s to 0.064 s (1 thread).
    detector_test_pre_nms: int = 300
    detector_test_post_nms: int = 50
    detector_hflip: bool = True  # random horizontal flips in training
    regressor_backbone: str = "small"  # "small" or "alexnet"
    regressor_crop: int = 64  # crop side, pixels (227 in the paper)
    # The crop is a square around the box (side: the box's longer side x (1 + context))
    # rather than the box itself stretched to a square (the paper): stretching makes an
    # object that fills its box look the same at every angle (a peg's orientation error was
    # 0.63 rad on its own training images).
    regressor_square_crop: bool = True
    regressor_crop_context: float = 0.1  # on the quick eval set 0.1 and 0.25 came out alike
    regressor_head_dim: int = 256  # fully connected width (4096 in the paper)
    # 1200 steps (167 s; on the 9000-step detector, against 400 steps on it): regression
    # error (px) insertion / plier_strip / toolbox 9.5 / 7.6 / 23.8 against 10.0 / 9.8 /
    # 19.9 on make demo's evaluation set, 8.5 / 9.7 / 21.6 against 8.0 / 10.0 / 17.8 on a
    # second (record --seed 1): the regression's error is not a matter of its steps
    regressor_iterations: int = 400
    regressor_batch: int = 32
    regressor_lr: float = 0.01
    regressor_warmup: int = 100
    regressor_lr_steps: tuple[float, ...] = (0.75,)
    # Crops mirrored left-right at random in training (the pose mirrored with them), and
    # at inference the pose averaged over the crop and its mirror image
    # (models.regressor.PoseRegressor): the demonstrations see each part from one side
    # only, and a regressor trained on them turned every upright peg the same way (by
    # 0.16 rad, median, in the base camera; as much the other way in its mirror image)
    regressor_hflip: bool = True
    regressor_mirror_average: bool = True
    regressor_jitter_shift: float = 0.15  # box shift, fraction of its size (uniform +-)
    regressor_jitter_scale: float = 0.2  # box scale factor in exp(+-log(1 + this))
    angle_weight: float = 1.0  # lambda of eq. (1), see taskverify.models.losses
    # "sgd" (momentum, the paper's) or "adamw" (see models.train). AdamW at learning rate
    # 1e-3 for both networks (make demo's images, 3000 detector steps): validation recall
    # 0.66, success F1 mean over 3 tasks x 3 evaluation sets 0.641 (SGD: 0.640-0.674 over
    # three seeds). Its regressor on SGD's detector, seeds 0 / 1 / 2: insertion position
    # 5.3 / 5.2 / 4.6 px against 5.8 (SGD, seed 0) on make demo's evaluation set, and 5.5 /
    # 5.4 / 5.0 against 6.5 on a second (record --seed 1); but toolbox 13.8 / 15.6 / 19.0
    # against 14.8 and 16.1 / 16.6 / 20.2 against 17.0, plier_strip orientation 0.06 /
    # 0.30 / 0.07 rad against 0.10: not a gain over seeds
    # the success verifier (models.verifier; its crops: synth.verdicts)
    verifier_steps: int = 1500
    verifier_batch: int = 64  # crops per step, half done and half not, of one task
    verifier_lr: float = 2e-3  # AdamW, cosine decay
    verifier_bank: int = 2000  # crops rendered per task and label, drawn from at each step
    verifier_widths: tuple[int, ...] = (16, 32, 48, 64)
    verifier_context: float = 1.8  # window side / the target box's longer side
    optimizer: str = "sgd"
    momentum: float = 0.9
    weight_decay: float = 5e-4
    init_std: float = 0.01  # N(0, 0.01) for new layers
    grad_clip: float = 10.0  # clip the gradient norm to this (0: no clipping)
    val_fraction: float = 0.1  # held-out share of the training images
    val_every: int = 500  # validate every this many steps (and at the end)
    val_images: int = 64  # at most this many validation images per validation
    checkpoint_every: int = 250  # steps
    workers: int = 0  # data-loader worker processes
    threads: int = 0  # torch CPU threads; 0: the cores this process may use (use 1
    # when other work shares the cores: 2 threads on 2 busy cores ran 8x slower than 1)
    device: str = "auto"  # "auto", "cpu" or "cuda"


@dataclass(frozen=True)
class StatusConfig:
    """Runtime status estimation."""

    success_source: str = "detector"  # the paper's success class; "verifier": models.verifier
    success_threshold: float = 0.5  # more likely than not (0.7 before, see README)
    detection_threshold: float = 0.3


@dataclass(frozen=True)
class GuideConfig:
    """Closed-loop guidance (paper II-B, III-C) and the robot trials; see
    :mod:`taskverify.control` for how each setting is used. Metres, radians, m^2."""

    # the loop
    dk: float = 0.1  # phase step along the plan (paper)
    observation_variance: float = 1e-4  # ProMP conditioning on each observation (paper)
    goal_variance: float = 1e-6  # conditioning of the plan's end on the goal estimate
    max_steps: int = 40  # control steps (commands or holds) before failure is declared
    success_confirmations: int = 1  # consecutive verified observations that end the loop
    static_target: bool = True  # the estimator remembers the resting target (trials)
    min_success_phase: float = 0.5  # a success claim before the plan's phase k reaches this
    # is not believed (its poses are used as an observation): 0 believes any claim
    success_gate_m: float = 0.03  # nor is a claim while the arm is farther than this from
    # its goal estimate (a peg hovering over its hole was claimed 6-9 cm above it); 0: off
    success_gate_above_m: float = 0.004  # nor while it is this far above the goal estimate's
    # height (a plier claimed 1-2 cm above its strip, and 9 mm: its depth tolerance is 8 mm)
    align_phase: float = 0.7  # phase by which the tool has the goal orientation
    object_source: str = "robot"  # the held object's position: "robot", the arm's own
    # (joints and grasp) minus the cameras' target, exact where the cameras' calibration is
    # (the estimator's held-object centre is biased by 1-2 cm in robot trials); or "vision",
    # the estimator's relative position (the paper's), which cancels a camera's calibration
    # error (a bumped camera: the `camera` condition). See taskverify.control.controller.
    one_camera_target: bool = True  # with "robot": a target one camera sees is placed at
    # the height the prior implies (2 of 20 insertion `background` trials never started)
    recalibrate_px: float = 15.0  # with "robot": a camera whose view of the held object
    # says it turned from its calibration by more than moves it this far (median, pixels;
    # 2 degrees: about 18 px) is corrected (0: off; see taskverify.control.recalibration)
    target_point: str = "box"  # with "robot": the target's image position from the centre
    # of the detector's target box, remembered over the trial ("box"; a camera without one
    # keeps the regression) or the regression ("regression", the estimator's target_pose);
    # see taskverify.control.controller
    reference_views: int = 3  # with recalibrate_px > 0: demonstrations whose first frame per
    # camera (views taken with the calibration) the loop's first view is registered
    # against; a camera whose scene matches is judged by it, not by the held object (0: off)
    # the goal: cameras fused with the robot's prior, per axis
    goal_window: int = 10  # last visual goal estimates averaged
    vision_std_m: float = 0.002  # noise of one observed relative position (per axis)
    goal_std_m: tuple[float, ...] = (0.001, 0.001, 0.006)  # learned goal vs this instance's
    prior_std_m: tuple[float, ...] = (0.008, 0.008, 0.003)  # spread of the goal prior (x, y, z)
    vision_gate_sigma: float = 3.0  # a visual goal farther across than this many prior_std_m
    # from the prior is set aside for the prior (the target misplaced 2-10 cm in clutter or
    # on a novel block, see README); 0: off
    # bad observations: hold and look again
    jump_gate_m: float = 0.03  # observed vs predicted by the robot's own motion
    max_rejections: int = 3  # consecutive jumps after which the new value is accepted
    max_holds: int = 10  # unusable observations in a row after which failure is declared
    # the end: attempts at the goal, then small random motions
    settle_attempts: int = 2  # straight attempts at the goal estimate first
    random_motion_m: float = 0.004  # radius of the random lateral offsets (paper: 1e-4);
    # it spans the learned goal's ~3 mm lateral offset (see taskverify.control.controller)
    random_yaw_rad: float = 0.04  # range of their turn about the vertical
    # the end: a search by touch around the goal estimate (before the random motions)
    search_radius_m: float = 0.012  # probes within this distance of the goal estimate; 0: off
    search_pitch_m: float = 0.0015  # grid spacing of the probes (a 1 mm clearance catches 1 mm)
    search_yaws_rad: tuple[float, ...] = (0.0, 0.035, -0.035)  # turns tried at each probe
    # (objects that are not round); they span the prior's yaw error of up to 0.05 rad
    search_lift_m: float = 0.002  # lift above the touched surface before moving across
    search_drop_m: float = 0.003  # a descent this far below the surface without contact: in
    search_prior_radius_m: float = 0.016  # then a grid this wide around the prior goal, where
    # the first did not reach (2 prior_std_m: the calibration error is up to 15 mm); 0: off
    open_loop_search: bool = False  # ablation: the open loop searches by touch too
    lift_m: float = 0.004  # lift before moving across (a jammed peg does not slide)
    press_m: float = 0.003  # descents aim this far below the goal (contact stops them)
    # calibration error of the trials (taskverify.world.calibration): drawn in [e/2, e]; 15 mm
    # so that the plier (8 mm tolerance) misses open-loop too, as the peg (1 mm clearance) does
    calibration_error_m: float = 0.015
    calibration_error_rad: float = 0.05
    # safety limits (taskverify.control.safety), checked before every command
    max_step_m: float = 0.05
    max_rotation_rad: float = 0.3
    joint_margin_rad: float = 0.05
    workspace_min: tuple[float, ...] = (0.25, -0.45, 0.0)  # box around the table workspace
    workspace_max: tuple[float, ...] = (0.95, 0.45, 0.40)
    # trials
    trials: int = 5  # per task and condition (the paper profile runs 20; `guide --trials N`)
    frames_of_trial: int = 0  # the trial whose frames are saved as PNGs (-1: none)


@dataclass(frozen=True)
class Config:
    """All stages' settings; build with :meth:`profile`, :meth:`from_toml`."""

    profile_name: str = "quick"
    seed: int = 0
    record: RecordConfig = field(default_factory=RecordConfig)
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    synth: SynthConfig = field(default_factory=SynthConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    status: StatusConfig = field(default_factory=StatusConfig)
    guide: GuideConfig = field(default_factory=GuideConfig)

    @classmethod
    def profile(cls, name: str = "quick", seed: int = 0) -> Config:
        """The named profile: ``quick`` (minutes on a CPU) or ``paper`` (the paper's sizes)."""
        if name == "quick":
            return cls(profile_name="quick", seed=seed)
        if name == "paper":
            return cls(
                profile_name="paper",
                seed=seed,
                record=RecordConfig(
                    demos_per_instance=1,
                    demo_frames=80,
                    success_captures=40,
                    background_episodes=20,
                    eval_episodes_per_instance=10,
                    eval_frames=170,
                ),
                extract=ExtractConfig(particles=400, proposals=400),
                synth=SynthConfig(count=11000),
                train=TrainConfig(
                    detector_backbone="zf",
                    detector_min_size=320,
                    detector_max_size=400,
                    detector_iterations=20000,
                    detector_batch=2,
                    detector_lr=0.001,
                    detector_warmup=500,
                    detector_lr_steps=(0.5,),
                    detector_head_dim=4096,
                    detector_roi_size=6,
                    detector_roi_pool="pool",  # the paper's RoI max-pooling
                    detector_rois_per_image=128,
                    detector_rpn_pre_nms=6000,
                    detector_rpn_post_nms=2000,
                    regressor_backbone="alexnet",
                    regressor_crop=227,
                    regressor_head_dim=4096,
                    regressor_iterations=20000,
                    regressor_batch=64,
                    regressor_lr=1e-3,
                    regressor_warmup=500,
                    regressor_lr_steps=(0.5,),
                    val_every=1000,
                    checkpoint_every=1000,
                    val_images=200,
                    workers=4,
                ),
                guide=GuideConfig(trials=20),
            )
        raise InputError(None, f"unknown profile {name!r}; profiles are {PROFILES}", "profile")

    @classmethod
    def from_toml(
        cls, path: str | os.PathLike, profile: str | None = None, seed: int | None = None
    ) -> Config:
        """Load a TOML file of overrides on top of its ``profile`` (or the given one)."""
        path = Path(path)
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError as exc:
            raise InputError(path, "config file not found") from exc
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise InputError(path, f"not valid TOML: {exc}") from exc
        except OSError as exc:
            raise InputError(path, f"cannot read: {exc}") from exc
        try:
            prof = raw.pop("profile", "quick")
            if profile is not None:
                prof = profile
            if not isinstance(prof, str):
                raise InputError(None, f"expected a profile name, got {prof!r}", "profile")
            file_seed = raw.pop("seed", 0)
            if isinstance(file_seed, bool) or not isinstance(file_seed, int):
                raise InputError(None, f"expected an integer, got {file_seed!r}", "seed")
            base = cls.profile(prof, seed if seed is not None else file_seed)
            return base.with_overrides(_flatten(raw))
        except InputError as exc:
            raise InputError(path, exc.problem, exc.field) from exc

    def with_overrides(self, overrides: dict[str, Any]) -> Config:
        """A copy with ``{"section.field": value}`` overrides applied and type-checked."""
        cfg = self
        for dotted, value in overrides.items():
            section, _, name = dotted.partition(".")
            sub = getattr(cfg, section, None)
            if not name or not dataclasses.is_dataclass(sub):
                raise InputError(
                    None,
                    "unknown config section (sections: record, extract, "
                    "synth, train, status, guide)",
                    dotted,
                )
            fields = {f.name: f for f in dataclasses.fields(sub)}
            if name not in fields:
                raise InputError(None, f"unknown field (fields: {sorted(fields)})", dotted)
            hint = typing.get_type_hints(type(sub))[name]
            value = _coerce(value, hint, dotted)
            if name in STR_CHOICES and value not in STR_CHOICES[name]:
                raise InputError(
                    None, f"expected one of {STR_CHOICES[name]}, got {value!r}", dotted
                )
            low = INT_MINIMUM.get(name, 0)
            if hint is int and value < low:
                raise InputError(None, f"expected an integer >= {low}, got {value}", dotted)
            if name.endswith(UNIT_SUFFIXES) and not 0.0 <= value <= 1.0:
                raise InputError(None, f"expected a number from 0 to 1, got {value}", dotted)
            lo, hi = NUMBER_RANGE.get(name, (0.0, 0.0))
            if name in NUMBER_RANGE and not lo <= value <= hi:
                raise InputError(None, f"expected a number from {lo} to {hi}, got {value}", dotted)
            if name == "verifier_widths" and not (
                len(value) == 4 and all(isinstance(w, int) and 1 <= w <= 1024 for w in value)
            ):
                raise InputError(None, f"expected four channel counts, got {value}", dotted)
            sub = dataclasses.replace(sub, **{name: value})
            cfg = dataclasses.replace(cfg, **{section: sub})
        return cfg

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def parse_set_options(items: list[str] | None) -> dict[str, Any]:
    """``["train.detector_iterations=300", ...]`` -> overrides (values parsed as TOML)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise InputError("--set", f"expected SECTION.FIELD=VALUE, got {item!r}")
        try:
            out[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = text.strip()  # a bare word is a string
    return out


def config_hash(section: Any, *extra: Any) -> str:
    """Stable 16-hex-digit hash of a stage's config (and any extra JSON-able inputs)."""
    payload = dataclasses.asdict(section) if dataclasses.is_dataclass(section) else section
    text = json.dumps([payload, *extra], sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flatten(raw: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for section, table in raw.items():
        if not isinstance(table, dict):
            raise InputError(None, "expected a [section] table", section)
        for k, v in table.items():
            out[f"{section}.{k}"] = v
    return out


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise InputError(None, f"expected true or false, got {value!r}", where)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(None, f"expected an integer, got {value!r}", where)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(None, f"expected a number, got {value!r}", where)
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise InputError(None, f"expected a finite number, got {value!r}", where)
        return x
    if hint is str:
        if not isinstance(value, str):
            raise InputError(None, f"expected a string, got {value!r}", where)
        return value
    if origin is tuple:
        (inner, _) = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            raise InputError(None, f"expected a list, got {value!r}", where)
        return tuple(_coerce(v, inner, where) for v in value)
    if origin in (typing.Union, types.UnionType):
        return value
    return value
