"""Typed configuration of every stage, two named profiles, TOML loading, CLI overrides.

``Config.profile("quick")`` runs the whole demo in minutes on two CPU cores;
``Config.profile("paper")`` follows the paper's sizes (section II-III). A TOML file may
override any field by section (``[train]`` then ``detector_iterations = 3000``, over
``profile = "quick"``), and so may the CLI: ``--set train.detector_iterations=3000``. There
is no global config: each stage receives its dataclass (reading and checking a file or an
override: :mod:`taskverify.config_io`). :func:`config_hash` gives a stable hash of a
stage's config, used to skip work already done with the same settings.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from typing import Any

from taskverify.config_io import apply_overrides, read_toml
from taskverify.config_io import parse_set_options as parse_set_options  # the CLI's --set
from taskverify.errors import InputError

PROFILES = ("quick", "paper")


@dataclass(frozen=True)
class RecordConfig:
    """Simulated recording (docs/design.md §4); images are ``width`` x ``height`` pixels."""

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
    condition: str = "same"  # one of taskverify.world.scene.CONDITIONS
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
    # the held object's labelled centre: "hull", the image of its visual hull's centroid
    # (one 3-D point for every camera), or "mask", each mask's own centroid; see
    # extraction.labels.labelled_centres and docs/method.md
    labelled_centre: str = "hull"


@dataclass(frozen=True)
class SynthConfig:
    """Compositing of training images around the demonstrated trajectories.

    See :mod:`taskverify.synth.generator`; pixels are full-resolution image pixels.
    """

    count: int = 1500  # composites written
    position_spread_px: float = 25.0  # object position about its trajectory (std), pixels
    scale_jitter: float = 0.15  # relative scale change (std)
    rotation_jitter_rad: float = 0.35  # rotation about the trajectory's angle (std), radians
    distractors: int = 2  # mean number of distractors per image (half behind, half in front)
    occlusion_probability: float = 0.3  # a hand-like blob over the object this often
    success_fraction: float = 0.35  # images showing the completed task instead of the parts
    demonstration_frames: bool = True  # also train on the labelled demo frames (synth.real)
    image_format: str = ".jpg"


@dataclass(frozen=True)
class TrainConfig:
    """Detector (Faster R-CNN), pose-regressor and success-verifier training (paper II-A).

    Iterations count optimiser steps; ``*_batch`` is images (detector) or crops (regressor,
    verifier) per step. ``*_lr_steps`` are fractions of the iterations where the learning
    rate drops tenfold, after a linear warm-up of ``*_warmup`` steps. Object sizes are
    full-image pixels (the anchors are scaled to the internal resolution). See
    :mod:`taskverify.models`; the departures from the paper are in docs/method.md.
    """

    detector_backbone: str = "small"  # "small" (quick) or "zf" (paper)
    detector_widths: tuple[int, ...] = (16, 32, 48, 64, 96, 96)  # "small" backbone channels
    detector_min_size: int = 160  # internal resolution (shorter side), pixels
    detector_max_size: int = 200  # internal resolution (longer side at most), pixels
    detector_iterations: int = 3000
    detector_batch: int = 4
    detector_lr: float = 0.02
    detector_warmup: int = 100
    detector_lr_steps: tuple[float, ...] = (0.75,)
    detector_object_sizes: tuple[float, ...] = (16.0, 32.0, 64.0, 128.0, 256.0)  # anchors
    detector_aspect_ratios: tuple[float, ...] = (0.5, 1.0, 2.0)  # anchor height / width
    detector_head_dim: int = 256  # box head MLP width (4096 in the paper's ZF net)
    detector_roi_pool: str = "align"  # "align" (RoI-align) or "pool" (max-pooling, the paper)
    detector_roi_size: int = 7  # pooled side (6 in the paper's ZF net)
    detector_rois_per_image: int = 48  # sampled RoIs per image for the box head
    detector_rpn_pre_nms: int = 500  # proposals kept before / after NMS in training
    detector_rpn_post_nms: int = 250
    detector_test_pre_nms: int = 300  # the same at inference (a scene holds a few parts)
    detector_test_post_nms: int = 50
    detector_hflip: bool = True  # random horizontal flips in training
    regressor_backbone: str = "small"  # "small" or "alexnet"
    regressor_crop: int = 64  # crop side, pixels (227 in the paper)
    regressor_square_crop: bool = True  # a square around the box, not it stretched (method.md)
    regressor_crop_context: float = 0.1  # square side: the box's longer side x (1 + this)
    regressor_head_dim: int = 256  # fully connected width (4096 in the paper)
    regressor_iterations: int = 400
    regressor_batch: int = 32
    regressor_lr: float = 0.01
    regressor_warmup: int = 100
    regressor_lr_steps: tuple[float, ...] = (0.75,)
    regressor_hflip: bool = True  # crops (and their poses) mirrored at random in training
    regressor_mirror_average: bool = True  # pose averaged with its mirror image's (method.md)
    regressor_jitter_shift: float = 0.15  # box shift, fraction of its size (uniform +-)
    regressor_jitter_scale: float = 0.2  # box scale factor in exp(+-log(1 + this))
    angle_weight: float = 1.0  # lambda of eq. (1), see taskverify.models.losses
    verifier_steps: int = 1500  # the success verifier (models.verifier, crops: synth.verdicts)
    verifier_batch: int = 64  # crops per step, half done and half not, of one task
    verifier_lr: float = 2e-3  # AdamW, cosine decay
    verifier_bank: int = 2000  # crops rendered per task and label, drawn from at each step
    verifier_widths: tuple[int, ...] = (16, 32, 48, 64)  # channels of its four convolutions
    verifier_context: float = 1.8  # window side / the target box's longer side
    optimizer: str = "sgd"  # "sgd" (momentum, the paper's) or "adamw" (see models.train)
    momentum: float = 0.9
    weight_decay: float = 5e-4
    init_std: float = 0.01  # N(0, 0.01) for new layers
    grad_clip: float = 10.0  # clip the gradient norm to this (0: no clipping)
    val_fraction: float = 0.1  # held-out share of the training images
    val_every: int = 500  # validate every this many steps (and at the end)
    val_images: int = 64  # at most this many validation images per validation
    checkpoint_every: int = 250  # steps
    workers: int = 0  # data-loader worker processes
    threads: int = 0  # torch CPU threads; 0: the cores this process may use (1 on busy cores)
    device: str = "auto"  # "auto", "cpu" or "cuda"


@dataclass(frozen=True)
class StatusConfig:
    """Runtime status estimation (see :class:`taskverify.status.TaskStatusEstimator`)."""

    success_source: str = "detector"  # the paper's success class; "verifier": models.verifier
    success_threshold: float = 0.5  # success claimed above this probability
    detection_threshold: float = 0.3  # object and target detections below this are ignored


@dataclass(frozen=True)
class GuideConfig:
    """Closed-loop guidance (paper II-B, III-C) and the robot trials: how each setting is
    used is in :mod:`taskverify.control`, why in docs/method.md (Guidance). Metres, radians."""

    # the loop
    dk: float = 0.1  # phase step along the plan (paper)
    observation_variance: float = 1e-4  # ProMP conditioning on each observation, m^2 (paper)
    goal_variance: float = 1e-6  # conditioning of the plan's end on the goal estimate, m^2
    max_steps: int = 40  # control steps (commands or holds) before failure is declared
    success_confirmations: int = 1  # consecutive verified observations that end the loop
    static_target: bool = True  # the estimator remembers the resting target (trials)
    min_success_phase: float = 0.5  # a claim before the plan's phase k is this: not believed
    success_gate_m: float = 0.03  # nor while the arm is farther from its goal estimate; 0: off
    success_gate_above_m: float = 0.004  # nor while this far above the goal estimate's height
    align_phase: float = 0.7  # phase by which the tool has the goal orientation
    object_source: str = "robot"  # held object: "robot" (arm's joints, grasp) or "vision"
    one_camera_target: bool = True  # "robot": a target one camera sees at the prior's height
    recalibrate_px: float = 15.0  # "robot": fix a camera turned by this (median px); 0: off
    target_point: str = "box"  # "robot": the target's pixel from its "box" or "regression"
    reference_views: int = 3  # demonstrations' first views to register cameras by; 0: off
    # the goal: cameras fused with the robot's prior, per axis
    goal_window: int = 10  # last visual goal estimates averaged
    vision_std_m: float = 0.002  # noise of one observed relative position (per axis)
    goal_std_m: tuple[float, ...] = (0.001, 0.001, 0.006)  # learned goal vs this instance's
    prior_std_m: tuple[float, ...] = (0.008, 0.008, 0.003)  # spread of the goal prior (x, y, z)
    vision_gate_sigma: float = 3.0  # visual goal this many prior_std_m off: not used; 0: off
    # bad observations: hold and look again
    jump_gate_m: float = 0.03  # observed vs predicted by the robot's own motion
    max_rejections: int = 3  # consecutive jumps after which the new value is accepted
    max_holds: int = 10  # unusable observations in a row after which failure is declared
    # the end: attempts at the goal, then small random motions
    settle_attempts: int = 2  # straight attempts at the goal estimate first
    random_motion_m: float = 0.004  # radius of the random lateral offsets (paper: 1e-4)
    random_yaw_rad: float = 0.04  # range of their turn about the vertical
    # the end: a search by touch around the goal estimate (before the random motions)
    search_radius_m: float = 0.012  # probes within this distance of the goal estimate; 0: off
    search_pitch_m: float = 0.0015  # grid spacing of the probes
    search_yaws_rad: tuple[float, ...] = (0.0, 0.035, -0.035)  # turns tried at each probe
    search_lift_m: float = 0.002  # lift above the touched surface before moving across
    search_drop_m: float = 0.003  # a descent this far below the surface without contact: in
    search_prior_radius_m: float = 0.016  # then a grid this wide around the prior goal; 0: off
    open_loop_search: bool = False  # ablation: the open loop searches by touch too
    lift_m: float = 0.004  # lift before moving across (a jammed peg does not slide)
    press_m: float = 0.003  # descents aim this far below the goal (contact stops them)
    # calibration error of the trials (taskverify.world.calibration), drawn in [e/2, e]:
    # large enough that every task misses open-loop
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
                    detector_roi_pool="pool",  # the paper's RoI max-pool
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
        return read_toml(cls, path, profile, seed)

    def with_overrides(self, overrides: dict[str, Any]) -> Config:
        """A copy with ``{"section.field": value}`` overrides applied and type-checked."""
        return apply_overrides(self, overrides)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def config_hash(section: Any, *extra: Any) -> str:
    """Stable 16-hex-digit hash of a stage's config (and any extra JSON-able inputs)."""
    payload = dataclasses.asdict(section) if dataclasses.is_dataclass(section) else section
    text = json.dumps([payload, *extra], sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
