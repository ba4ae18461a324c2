"""The compositing generator: one synthetic training image and its labels per index.

Deterministic per ``(seed, index)``, so it can run on the fly inside a data loader or be
written to disk with the same results. What goes into an image (docs/design.md §1 "synth"):

* a background: an empty-scene capture (the arm in varied poses, other cloths and lights),
  a procedural cloth, or a user image;
* either the *completed task* (a success cut-out where a target stands) or the *target* at a
  pose from its track plus the *object* at a pose sampled around the demonstrated image-plane
  trajectory (position spread, scale jitter, rotation about the trajectory's theta), both
  moved together by a placement shift, since targets move between episodes;
* distractors: parts of other tasks (labelled with their own classes), random shapes and
  arm-like bars (unlabelled); a hand-like occluder over the object; truncation at the borders;
* a blend per paste (:data:`taskverify.synth.compose.BLENDS`) and photometric jitter
  (albumentations).

Labels per part: category, role, instance, box of the *visible* mask, the true centre and
theta (also when partly hidden), phase, visible fraction. A part whose visible fraction is
below ``MIN_VISIBLE`` (or whose visible box is under ``MIN_BOX_PX`` on a side) is not
labelled: it counts as clutter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from taskverify.config import SynthConfig
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.synth.backgrounds import fit_to_size, procedural_background
from taskverify.synth.compose import BLENDS, Cutout, mask_box, paste
from taskverify.synth.sources import TaskSources

MIN_VISIBLE = 0.3
MIN_BOX_PX = 4.0
OBJECT_MAX_PHASE = 0.9  # the end of a demo is the completed task: the success class's job


@dataclass
class Sample:
    """One synthetic image, (H, W, 3) uint8 RGB, and its labels (dicts, see module doc)."""

    image: np.ndarray
    labels: list[dict]


def _photometric():
    import albumentations as A

    from taskverify.synth.noise import BankedGaussNoise

    return A.Compose(
        [
            A.ColorJitter(brightness=0.25, contrast=0.25, saturation=0.25, hue=0.03, p=0.8),
            # = A.GaussNoise(std_range=(0.01, 0.04), noise_scale_factor=0.5, p=0.5), faster
            BankedGaussNoise(std_range=(0.01, 0.04), grain=0.5, p=0.5),
            A.OneOf([A.GaussianBlur(blur_limit=(3, 5)), A.MotionBlur(blur_limit=(3, 5))], p=0.3),
            A.ImageCompression(quality_range=(60, 95), p=0.3),
        ],
        seed=0,
    )


class SynthGenerator:
    """Composes training images from the tasks' sources.

    Parameters
    ----------
    sources : sequence of TaskSources
    categories : list of str
        ``"<task>/<class>"`` names; category id is index + 1.
    cfg : SynthConfig
    scene_backgrounds, user_backgrounds : lists of (H, W, 3) uint8 images
    seed : int
    size : (width, height)
    """

    def __init__(
        self,
        sources: Sequence[TaskSources],
        categories: list[str],
        cfg: SynthConfig,
        scene_backgrounds: Sequence[np.ndarray] = (),
        user_backgrounds: Sequence[np.ndarray] = (),
        seed: int = 0,
        size: tuple[int, int] = (400, 320),
    ):
        if not sources:
            raise ValueError("no task sources to synthesise from")
        self.sources = list(sources)
        self.categories = list(categories)
        self.cfg = cfg
        self.scene_bg = list(scene_backgrounds)
        self.user_bg = list(user_backgrounds)
        self.seed = int(seed)
        self.width, self.height = size
        self._jitter = _photometric()
        self._cloths: dict[int, np.ndarray] = {}

    N_CLOTHS = 48  # procedural cloths per generator, made on first use, then varied

    def _cloth(self, rng: np.random.Generator) -> np.ndarray:
        """A procedural cloth from a fixed pool, varied by flips, shifts and colour gains.

        Making a cloth costs ~15 ms, varying one ~1 ms: the pool keeps the generator fast
        while the variation keeps backgrounds from repeating. Cloth ``j`` depends only on
        ``(seed, j)``, so every worker process makes the same pool.
        """
        j = int(rng.integers(self.N_CLOTHS))
        if j not in self._cloths:  # 1.5 x the image size, so that crops differ
            crng = np.random.default_rng([self.seed, 7919, j])
            self._cloths[j] = procedural_background(crng, self.width * 3 // 2, self.height * 3 // 2)
        big = self._cloths[j]
        y0 = int(rng.integers(big.shape[0] - self.height + 1))
        x0 = int(rng.integers(big.shape[1] - self.width + 1))
        img = big[y0 : y0 + self.height, x0 : x0 + self.width]
        if rng.random() < 0.5:
            img = img[:, ::-1]
        if rng.random() < 0.5:
            img = img[::-1]
        gain = rng.uniform(0.75, 1.25, 3).astype(np.float32)
        lut = np.clip(np.arange(256, dtype=np.float32)[:, None] * gain, 0, 255).astype(np.uint8)
        return cv2.merge([cv2.LUT(img[..., c], lut[:, c]) for c in range(3)])

    # ------------------------------------------------------------------ helpers
    def _category(self, src: TaskSources, role: str) -> int:
        return self.categories.index(f"{src.spec.name}/{src.spec.classes[role]}") + 1

    def _background(self, rng: np.random.Generator) -> np.ndarray:
        r = rng.random()
        if self.scene_bg and r < 0.55:
            img = self.scene_bg[rng.integers(len(self.scene_bg))]
            img = fit_to_size(img, self.width, self.height)
            return img[:, ::-1].copy() if rng.random() < 0.5 else img.copy()
        if self.user_bg and r < 0.8:
            return fit_to_size(
                self.user_bg[rng.integers(len(self.user_bg))], self.width, self.height, rng
            )
        return self._cloth(rng)

    @staticmethod
    def _pick_cut(src: TaskSources, role: str, cam: str, rng) -> Cutout | None:
        cuts = src.cutouts.get((role, cam))
        if not cuts:  # another camera's cut-out of the same part is better than none
            cuts = [c for (r, _), cs in src.cutouts.items() if r == role for c in cs]
        return cuts[rng.integers(len(cuts))] if cuts else None

    def _blend(self, rng) -> str:
        return BLENDS[rng.integers(len(BLENDS))]

    # ------------------------------------------------------------------ main
    def sample(self, index: int, with_masks: bool = False) -> Sample:
        """The image and labels of ``index`` (the same for the same seed, always).

        Parameters
        ----------
        index : int
        with_masks : bool
            Each label also carries ``"mask"``: its visible pixels, (H, W) bool (for checks
            and previews; not written to disk).

        Returns
        -------
        Sample
            The (H, W, 3) uint8 RGB image and one label dict per labelled part (see the
            module docstring; ``box`` xyxy and ``center`` in pixels, ``theta`` radians).
        """
        cfg = self.cfg
        rng = np.random.default_rng([self.seed, int(index)])
        src = self.sources[rng.integers(len(self.sources))]
        cams = sorted(src.tracks)
        cam = cams[rng.integers(len(cams))]
        track = src.tracks[cam]
        image = self._background(rng)
        H, W = image.shape[:2]
        owner = np.zeros((H, W), np.int16)  # which paste owns each pixel (0: background)
        # (paste id, label, pasted area, image region the paste touched)
        parts: list[tuple[int, dict, int, tuple[slice, slice]]] = []
        next_id = [1]

        def put(cut: Cutout, x, y, rot, scale, label: dict | None):
            res = paste(
                image,
                cut,
                x,
                y,
                rot,
                scale,
                self._blend(rng),
                rng,
                brightness=float(rng.uniform(0.85, 1.15)),
            )
            pid = next_id[0]
            next_id[0] += 1
            owner[res.region][res.local] = pid if label is not None else -1
            if label is not None:
                label["center"] = [float(res.center[0]), float(res.center[1])]
                label["theta"] = float(wrap_to_symmetry(res.theta, src.spec.symmetry_order))
                parts.append((pid, label, res.area, res.region))
            return res

        for _ in range(rng.poisson(cfg.distractors / 2)):  # behind the task
            self._distractor(image, owner, rng, put, src)

        shift = rng.normal(0.0, cfg.position_spread_px * 1.5, 2)
        tx, ty, tth, ts = track.target[rng.integers(len(track.target))]
        t_rot = rng.normal(0.0, cfg.rotation_jitter_rad)
        t_scale = ts * (1.0 + rng.normal(0.0, cfg.scale_jitter / 2))
        tx, ty = tx + shift[0], ty + shift[1]
        succ_cut = self._pick_cut(src, "success", cam, rng)
        if succ_cut is not None and rng.random() < cfg.success_fraction:
            # The completed task stands where a target stands.
            c = succ_cut
            sx, sy = tx + rng.normal(0, 4), ty + rng.normal(0, 4)
            if cam in src.success_poses and len(src.success_poses[cam]):
                sxy = src.success_poses[cam][rng.integers(len(src.success_poses[cam]))]
                sx, sy = sxy[0] + shift[0], sxy[1] + shift[1]
            put(
                c,
                sx,
                sy,
                t_rot,
                t_scale / c.scale,
                {
                    "category_id": self._category(src, "success"),
                    "role": "success",
                    "task": src.spec.name,
                    "instance": c.instance,
                    "phase": 1.0,
                },
            )
        else:
            c = self._pick_cut(src, "target", cam, rng)
            put(
                c,
                tx,
                ty,
                tth + t_rot - c.theta,
                t_scale / c.scale,
                {
                    "category_id": self._category(src, "target"),
                    "role": "target",
                    "task": src.spec.name,
                    "instance": c.instance,
                    "phase": None,
                },
            )
            rows = track.object[track.object[:, 4] <= OBJECT_MAX_PHASE]
            rows = rows if len(rows) else track.object
            ox, oy, oth, os_, ph = rows[rng.integers(len(rows))]
            ox += shift[0] + rng.normal(0, cfg.position_spread_px)
            oy += shift[1] + rng.normal(0, cfg.position_spread_px)
            oth += rng.normal(0, cfg.rotation_jitter_rad)
            oscale = os_ * (1.0 + rng.normal(0, cfg.scale_jitter))
            c = self._pick_cut(src, "object", cam, rng)
            obj = put(
                c,
                ox,
                oy,
                oth - c.theta,
                max(oscale, 0.3) / c.scale,
                {
                    "category_id": self._category(src, "object"),
                    "role": "object",
                    "task": src.spec.name,
                    "instance": c.instance,
                    "phase": float(ph),
                },
            )
            if rng.random() < cfg.occlusion_probability:
                self._hand(image, owner, obj, rng)

        for _ in range(rng.poisson(cfg.distractors / 2)):  # in front
            self._distractor(image, owner, rng, put, src)

        self._jitter.set_random_seed(int(rng.integers(2**31)))
        image = self._jitter(image=image)["image"]
        labels = []
        for pid, label, area, (rows, cols) in parts:
            # a part's visible pixels lie in the region its paste touched
            visible = owner[rows, cols] == pid
            n = int(visible.sum())
            box = mask_box(visible)
            if box is None or area == 0 or n / area < MIN_VISIBLE:
                continue
            c0, r0 = cols.start, rows.start
            box = [box[0] + c0, box[1] + r0, box[2] + c0, box[3] + r0]
            if box[2] - box[0] < MIN_BOX_PX or box[3] - box[1] < MIN_BOX_PX:
                continue
            label["box"] = box
            label["visible_fraction"] = round(n / area, 4)
            label["camera"] = cam
            if with_masks:
                full = np.zeros((H, W), bool)
                full[rows, cols] = visible
                label["mask"] = full
            labels.append(label)
        return Sample(image, labels)

    # ------------------------------------------------------------------ clutter
    def _distractor(self, image, owner, rng, put, src: TaskSources) -> None:
        H, W = image.shape[:2]
        kind = rng.random()
        others = [s for s in self.sources if s is not src] or [src]
        if kind < 0.35:  # a part of another task (or another part), labelled as itself
            o = others[rng.integers(len(others))]
            role = ("object", "target")[rng.integers(2)]
            cam = sorted(o.tracks)[rng.integers(len(o.tracks))]
            c = self._pick_cut(o, role, cam, rng)
            if c is None:
                return
            sx, sy = rng.uniform(0, W), rng.uniform(0, H)
            put(
                c,
                sx,
                sy,
                rng.uniform(-np.pi, np.pi),
                rng.uniform(0.7, 1.3),
                {
                    "category_id": self._category(o, role),
                    "role": role,
                    "task": o.spec.name,
                    "instance": c.instance,
                    "phase": None,
                },
            )
            return
        color = tuple(int(v) for v in rng.integers(0, 256, 3))
        mask = np.zeros((H, W), np.uint8)
        cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        if kind < 0.7:  # random polygon
            n = int(rng.integers(3, 8))
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            rad = rng.uniform(8, 45, n)
            pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1)
            cv2.fillPoly(mask, [pts.astype(np.int32)], 1)
        else:  # arm-like bar: a long grey or orange link with a rounded end
            grey = rng.random() < 0.6
            color = (int(rng.integers(150, 235)),) * 3 if grey else (230, 120, 30)
            a = rng.uniform(0, np.pi)
            L, w = rng.uniform(60, 200), rng.uniform(14, 34)
            p0 = np.array([cx, cy])
            p1 = p0 + L * np.array([np.cos(a), np.sin(a)])
            cv2.line(mask, tuple(p0.astype(int)), tuple(p1.astype(int)), 1, int(w))
            cv2.circle(mask, tuple(p1.astype(int)), int(w * 0.6), 1, -1)
        self._fill(image, owner, mask.astype(bool), color, rng)

    def _hand(self, image, owner, obj, rng) -> None:
        """A skin-coloured hand-like blob over part of the object (as in the demos)."""
        ys, xs = np.nonzero(obj.local)
        if xs.size == 0:
            return
        ys, xs = ys + obj.region[0].start, xs + obj.region[1].start
        H, W = image.shape[:2]
        i = rng.integers(xs.size)
        cx, cy = xs[i], ys[i]
        size = max(8.0, np.sqrt(xs.size) * rng.uniform(0.4, 0.8))
        mask = np.zeros((H, W), np.uint8)
        cv2.ellipse(
            mask,
            (int(cx), int(cy)),
            (int(size), int(size * 0.7)),
            float(rng.uniform(0, 180)),
            0,
            360,
            1,
            -1,
        )
        for _ in range(4):  # fingers
            a = rng.uniform(0, 2 * np.pi)
            end = (int(cx + 1.6 * size * np.cos(a)), int(cy + 1.6 * size * np.sin(a)))
            cv2.line(mask, (int(cx), int(cy)), end, 1, max(2, int(size * 0.3)))
        skin = np.array([224, 172, 140]) * rng.uniform(0.6, 1.1)
        self._fill(image, owner, mask.astype(bool), tuple(np.clip(skin, 0, 255)), rng)

    @staticmethod
    def _fill(image, owner, mask, color, rng) -> None:
        """Paint ``mask`` (H, W) bool with a flat shaded colour; it occludes what is below."""
        shade = rng.uniform(0.85, 1.1)
        rows = np.flatnonzero(mask.any(axis=1))
        if rows.size == 0:
            return
        cols = np.flatnonzero(mask.any(axis=0))
        sl = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        m = mask[sl]
        image[sl][m] = np.clip(np.asarray(color, float) * shade, 0, 255).astype(np.uint8)
        owner[sl][m] = -1
