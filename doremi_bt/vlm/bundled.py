"""``--detector vlm``: the small BLIP-2 detectors trained here, one per world, bundled with the package.

The arm's (``doremi_bt/vlm/weights``) and the humanoid's (``doremi_bt/vlm/weights_humanoid``):
``vlm`` takes the task's world's (``Task.world_name``), so the same flag serves both worlds. The
humanoid folder holds the detector before fine-tuning and, under ``adapters/<task>``, a LoRA
adapter per task (the paper's fine-tune) where it helped; ``vlm`` merges the task's adapter when
it has one (the default), ``vlm:finetuned=0`` keeps the detector as it was before,
and ``vlm:finetuned=1`` insists on the adapter (an error when the task has none).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

from doremi_bt.errors import ConfigError, DetectorError
from doremi_bt.vlm.detector import (
    BUNDLED_CONFIRM,
    BUNDLED_RELEASE,
    BUNDLED_WEIGHTS,
    Blip2Detector,
    DetectorOptions,
    ThresholdedDetector,
    default_dtype,
    default_views,
    knows_the_task,
    load_detector,
    reads_the_cameras_frames,
)
from doremi_bt.vlm.model import quantize_linear_layers

HUMANOID_WEIGHTS = Path(__file__).parent / "weights_humanoid"
ADAPTERS = "adapters"  # HUMANOID_WEIGHTS / ADAPTERS / <task name>: that task's LoRA adapter
_MERGED: dict[tuple[str, DetectorOptions, str], Blip2Detector] = {}


def vocabulary(folder: Path) -> frozenset[str]:
    """The words of a bundled folder's word-level tokenizer (empty when there is none)."""
    path = folder / "tokenizer.json"
    if not path.is_file():
        return frozenset()
    model = json.loads(path.read_text(encoding="utf-8")).get("model", {})
    return frozenset(model.get("vocab", {}))


def folder_for(task: Any) -> Path:
    """The bundled folder of the task's world: the humanoid's for a humanoid task, else the arm's
    (``knows_the_task`` then names any word of the task that folder's vocabulary lacks)."""
    return HUMANOID_WEIGHTS if getattr(task, "world_name", "") == "humanoid" else BUNDLED_WEIGHTS


def _split_finetuned(argument: str) -> tuple[bool | None, str]:
    """``finetuned=0|1`` is this detector's own option (None: not given); the rest are
    DetectorOptions."""
    finetuned: bool | None = None
    rest = []
    for part in filter(None, (p.strip() for p in argument.split(","))):
        key, _, value = part.partition("=")
        if key.strip() != "finetuned":
            rest.append(part)
        elif value.strip() in ("0", "1"):
            finetuned = value.strip() == "1"
        else:
            raise ConfigError(f"detector option {part!r}; accepted: finetuned=0 or finetuned=1")
    return finetuned, ",".join(rest)


def _with_adapter(folder: Path, options: DetectorOptions, task: str) -> Blip2Detector:
    """The folder's detector with the task's LoRA adapter merged in (loaded once per process)."""
    key = (str(folder.resolve()), options, task)
    if key not in _MERGED:
        from peft import PeftModel

        quantized = options.dtype == "qint8"  # merged in float32, then quantized
        detector = Blip2Detector(folder, replace(options, dtype="float32") if quantized else options)
        adapted = PeftModel.from_pretrained(detector.model, str(folder / ADAPTERS / task))
        merged = adapted.merge_and_unload().eval()
        if quantized:
            merged = quantize_linear_layers(merged)
            detector.options = options
        detector.swap_model(merged)
        _MERGED[key] = detector
    return _MERGED[key]


def make_bundled_detector(argument: str, *, task: Any = None, world: Any = None, rng: Any = None) -> Any:
    """``--detector vlm[:device=...,threshold=P,finetuned=0|1]``: the small BLIP-2 trained here."""
    finetuned, rest = _split_finetuned(argument)
    options = DetectorOptions.parse(rest)
    folder = folder_for(task)
    if "threads=" not in rest:  # the bundled models are small: one thread each leaves cores for workers
        options = replace(options, threads=1)
    if "confirm=" not in rest:
        options = replace(options, confirm=BUNDLED_CONFIRM)
    if "views=" not in rest:  # the arm's: the shifts were chosen on its frames
        options = replace(options, views=default_views(folder))
    if "dtype=" not in rest and options.device == "cpu":  # int8 runs on the CPU only
        options = replace(options, dtype=default_dtype(folder))
    if "release=" not in rest and folder == BUNDLED_WEIGHTS:  # measured in the arm's loop only
        options = replace(options, release=min(BUNDLED_RELEASE, options.threshold))
    if not (folder / "config.json").is_file():
        raise DetectorError(
            f"no bundled weights in {str(folder)!r}; train them with 'doremi-bt detector train' "
            "or use --detector blip2:DIR"
        )
    name = str(getattr(task, "name", ""))
    has_adapter = folder == HUMANOID_WEIGHTS and (folder / ADAPTERS / name).is_dir()
    if finetuned and not has_adapter:
        raise ConfigError(
            f"finetuned=1: the bundled weights have no fine-tuned adapter for the task {name!r}; "
            "accepted: finetuned=0, or no finetuned option"
        )
    if finetuned is not False and has_adapter:
        detector = knows_the_task(_with_adapter(folder, options, name), task)
    else:
        detector = knows_the_task(load_detector(folder, options), task)
    return ThresholdedDetector(reads_the_cameras_frames(detector, world))
