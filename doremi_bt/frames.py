"""Camera frames for the episode viewer: the image the detector was shown at each of its queries,
kept as small JPEGs in ``frames.jsonl`` beside ``events.jsonl`` (one JSON line per frame: ``t_s``
and ``jpeg_base64``). Off by default and capped, so a run's folder stays small."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import IO, Any

import imageio.v3 as iio
import numpy as np

from doremi_bt.errors import ConfigError
from doremi_bt.events import EventLog

FRAMES_FILE = "frames.jsonl"
JPEG_QUALITY = 80
DEFAULT_FRAMES = 400  # about 3 MB of view.html at the arm camera's size


def encode_jpeg(rgb: np.ndarray) -> str:
    """An (H, W, 3) uint8 image as base64 JPEG text."""
    data = iio.imwrite("<bytes>", np.ascontiguousarray(rgb), extension=".jpg", quality=JPEG_QUALITY)
    return base64.b64encode(data).decode("ascii")


def require_camera(world: Any, max_frames: int) -> None:
    """A ``ConfigError`` unless ``world`` renders a camera image and ``max_frames`` >= 1."""
    if not callable(getattr(world, "render_rgb", None)):
        raise ConfigError(
            f"--frames needs a world with a camera; {type(world).__name__} has none "
            "(accepted: the arm and humanoid tasks)"
        )
    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise ConfigError(f"--frames must be an integer >= 1, got {max_frames!r}")


class FrameRecordingLog(EventLog):
    """An event log that also saves the world's camera image at each detector query (the oracle's
    checks are not the detector's view, so they are skipped), up to ``max_frames``."""

    def __init__(self, path: str | Path, world: Any, max_frames: int) -> None:
        require_camera(world, max_frames)
        super().__init__(path)
        self.world = world
        self.max_frames = max_frames
        self.frames = 0
        assert self.path is not None
        self._frames_file: IO[str] | None = (self.path.parent / FRAMES_FILE).open("w", encoding="utf-8")

    def emit(self, kind: str, **fields: Any) -> dict[str, Any]:
        event = super().emit(kind, **fields)
        wanted = kind == "detector_query" and fields.get("source") == "detector"
        if wanted and self._frames_file is not None and self.frames < self.max_frames:
            frame = {"t_s": fields.get("t_s", 0.0), "jpeg_base64": encode_jpeg(self.world.render_rgb())}
            self._frames_file.write(json.dumps(frame) + "\n")
            self._frames_file.flush()
            self.frames += 1
        return event

    def close(self) -> None:
        super().close()
        if self._frames_file is not None:
            self._frames_file.close()
            self._frames_file = None


def read_frames(path: str | Path) -> list[dict[str, Any]]:
    """The frames of ``frames.jsonl`` (none when the file is absent); a cut-off last line is ignored."""
    target = Path(path)
    if not target.is_file():
        return []
    frames = []
    for raw in target.read_text(encoding="utf-8").splitlines():
        try:
            frames.append(json.loads(raw))
        except json.JSONDecodeError:
            break
    return frames
