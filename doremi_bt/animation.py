"""``run --record FILE.gif|.mp4``: the camera frames a run kept (``frames.jsonl``, see
``doremi_bt.frames``) written as an animation with imageio (mp4 through imageio-ffmpeg)."""

from __future__ import annotations

import base64
import itertools
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from doremi_bt.errors import DoremiError
from doremi_bt.frames import FRAMES_FILE, read_frames

RECORD_SUFFIXES = (".gif", ".mp4")
MIN_FRAME_S = 0.02  # [s] GIF players round shorter frame durations up


def check_record_target(path: str) -> Path:
    """The ``--record`` path, or a ``DoremiError`` naming the suffixes accepted."""
    target = Path(path)
    if target.suffix.lower() not in RECORD_SUFFIXES:
        raise DoremiError(
            f"--record {path!r} has an unknown suffix; "
            f"accepted: a file ending in {' or '.join(RECORD_SUFFIXES)}"
        )
    return target


def write_animation(run_dir: str | Path, target: str | Path) -> int:
    """Write the frames of ``RUN_DIR/frames.jsonl`` to ``target`` (.gif or .mp4), each shown for
    the sim time until the next frame; returns the number of frames written."""
    out = check_record_target(str(target))
    frames = read_frames(Path(run_dir) / FRAMES_FILE)
    if not frames:
        raise DoremiError(f"no camera frames in {str(run_dir)!r} to record; accepted: a run with --frames")
    images = [iio.imread(base64.b64decode(f["jpeg_base64"]), extension=".jpg") for f in frames]
    times = [float(f.get("t_s", 0.0)) for f in frames]
    gaps = [max(b - a, MIN_FRAME_S) for a, b in itertools.pairwise(times)]
    typical = float(np.median(gaps)) if gaps else 0.1
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".gif":
        durations_ms = [round(1000 * g) for g in [*gaps, typical]]
        iio.imwrite(out, np.stack(images), extension=".gif", duration=durations_ms, loop=0)
    else:
        fps = max(1.0, min(30.0, 1.0 / typical))
        # yuv420p needs even sizes: crop an odd row or column
        even = [im[: im.shape[0] // 2 * 2, : im.shape[1] // 2 * 2] for im in images]
        import imageio.v2 as iio2  # the FFMPEG plugin (imageio-ffmpeg)

        with iio2.get_writer(out, format="FFMPEG", fps=fps, macro_block_size=1) as writer:
            for image in even:
                writer.append_data(image)  # type: ignore[attr-defined]
    return len(images)
