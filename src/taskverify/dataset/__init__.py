"""On-disk recordings, annotations and workspace layout: read, write, validate."""

from taskverify.dataset.cameras import read_cameras, write_cameras
from taskverify.dataset.coco import coco_bbox, read_coco, validate_coco, write_coco, xyxy
from taskverify.dataset.episode import Episode, EpisodeWriter, find_episodes, validate_episode
from taskverify.dataset.io import (
    atomic_path,
    read_image,
    read_json,
    safe_relpath,
    write_bytes,
    write_image,
    write_json,
    write_text,
)
from taskverify.dataset.workspace import Workspace

__all__ = [
    "Episode",
    "EpisodeWriter",
    "Workspace",
    "atomic_path",
    "coco_bbox",
    "find_episodes",
    "read_cameras",
    "read_coco",
    "read_image",
    "read_json",
    "safe_relpath",
    "validate_coco",
    "validate_episode",
    "write_bytes",
    "write_cameras",
    "write_coco",
    "write_image",
    "write_json",
    "write_text",
    "xyxy",
]
