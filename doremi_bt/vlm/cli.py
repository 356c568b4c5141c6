"""``doremi-bt detector dataset|train|eval|finetune``: build, train, judge and adapt the VLM detector.

Heavy imports (torch, transformers, pybullet) happen inside the commands, so ``doremi-bt run``
stays fast.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import fields
from typing import Any

from doremi_bt.vlm.dataset import DEFAULT_IMAGE_SIZE_PX
from doremi_bt.vlm.evaluate import EVAL_DTYPES
from doremi_bt.vlm.recipe import DEFAULT_WORK_DIR
from doremi_bt.vlm.train_config import TrainConfig  # no torch: it is imported when training starts

DEFAULT_TRAIN_SET = "out/vlm/train.npz"  # doremi-bt detector dataset writes here by default
DEFAULT_HELDOUT_SET = "out/vlm/heldout.npz"
TRAIN_DEFAULTS = {field.name: field.default for field in fields(TrainConfig)}  # one recipe: CLI = API


def add_commands(subparsers: Any) -> None:
    detector = subparsers.add_parser("detector", help="build, train, evaluate and fine-tune the VLM detector")
    commands = detector.add_subparsers(dest="detector_command", required=True)

    dataset = commands.add_parser("dataset", help="render labelled scenes with questions (arm or humanoid)")
    dataset.add_argument(
        "--world",
        default="arm",
        help="arm | humanoid: the doremi_bt.scene_sets generator that renders the set",
    )
    dataset.add_argument("--out", default=DEFAULT_TRAIN_SET, help="the .npz to write")
    dataset.add_argument("--scenes", type=int, default=12000, help="random layouts")
    dataset.add_argument(
        "--episode-frames", type=int, default=16000, help="detector-query frames from DoReMi episodes"
    )
    dataset.add_argument(
        "--split", default="train", help="train | heldout (disjoint layouts and colour pairs)"
    )
    dataset.add_argument("--seed", type=int, default=0)
    dataset.add_argument("--image-size-px", type=int, default=DEFAULT_IMAGE_SIZE_PX)
    dataset.add_argument("--questions-per-scene", type=int, default=8)
    dataset.add_argument(
        "--palette",
        default=None,
        help="named | mixed (half the images in random colours) | unseen (held-out split: colours "
        "training never shows); default: mixed for an arm train set, else named",
    )
    dataset.add_argument(
        "--camera-jitter",
        type=float,
        default=None,
        help="share of images seen by a camera moved up to 3 deg and 2 cm; "
        "default: 0.25 for train, 0 for heldout",
    )
    dataset.add_argument("--workers", type=int, default=1, help="processes rendering parts of the set")

    train = commands.add_parser(
        "train",
        help="train the small BLIP-2 from scratch (staged)",
        description="Train the small BLIP-2 from scratch in stages. A run cut off goes on from its "
        "last checkpoint (OUT/resume.pt, every 1000 steps) when the same command is run again, "
        "to the same weights.",
    )
    train.add_argument(
        "--train-set", default=DEFAULT_TRAIN_SET, help="a scene set, or several comma-separated"
    )
    train.add_argument("--heldout-set", default=DEFAULT_HELDOUT_SET, help="evaluated at each checkpoint")
    train.add_argument("--out", default="out/vlm/model", help="model folder to write")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--vision-steps", type=int, default=TRAIN_DEFAULTS["vision_steps"])
    train.add_argument("--language-steps", type=int, default=TRAIN_DEFAULTS["language_steps"])
    train.add_argument("--joint-steps", type=int, default=TRAIN_DEFAULTS["joint_steps"])
    train.add_argument("--batch-images", type=int, default=TRAIN_DEFAULTS["batch_images"])
    train.add_argument("--batch-questions", type=int, default=TRAIN_DEFAULTS["batch_questions"])
    train.add_argument(
        "--threads", type=int, default=TRAIN_DEFAULTS["threads"], help="torch threads (the machine is shared)"
    )
    train.add_argument("--vision-lr", type=float, default=TRAIN_DEFAULTS["vision_lr"])
    train.add_argument("--language-lr", type=float, default=TRAIN_DEFAULTS["language_lr"])
    train.add_argument("--joint-lr", type=float, default=TRAIN_DEFAULTS["joint_lr"])
    train.add_argument(
        "--vision-from", default=None, help="take the vision tower from this model folder and skip stage 1"
    )
    train.add_argument(
        "--resume-from", default=None, help="continue from all weights of this model folder (stage 1 skipped)"
    )
    train.add_argument(
        "--object-targets",
        action="store_true",
        help="humanoid sets: stage 1 also learns which object each patch shows and where it is",
    )
    train.add_argument(
        "--sentence-query-head",
        action="store_true",
        help="humanoid sets: the query tokens are taught each asked sentence's answer (stages 2-3)",
    )
    train.add_argument(
        "--query-tokens",
        type=int,
        default=None,
        help="Q-Former query tokens, 1..64 (default: the model's 8)",
    )
    train.add_argument(
        "--patch-px",
        type=int,
        default=None,
        help="ViT patch size in pixels, dividing the set's image size (default: an 8 x 8 grid, 16 at "
        "128 px); a --resume-from/--vision-from folder of another patch size has its tower resized to it",
    )
    train.add_argument(
        "--kept-patches",
        type=int,
        default=None,
        help="the vision tower reads its class token and this many salient patches, fewer than the "
        "grid's (default: every patch, also when resuming a model that kept fewer)",
    )
    train.add_argument(
        "--shift-px",
        type=int,
        default=TRAIN_DEFAULTS["shift_px"],
        help="image augmentation: random shifts up to this many pixels, 0..8 (default %(default)s)",
    )
    train.add_argument(
        "--tower-questions",
        type=int,
        default=TRAIN_DEFAULTS["tower_questions"],
        help="arm sets: ask every pair of every tower this many times, 0..16 (0: the set's questions)",
    )
    train.add_argument(
        "--question-conditioned",
        action="store_true",
        help="the Q-Former reads the question too (InstructBLIP's form; arm sets: its colour words too)",
    )

    evaluate = commands.add_parser("eval", help="accuracy and TP/FN/FP/TN on a scene set")
    evaluate.add_argument("--model", default=None, help="checkpoint folder (default: the bundled weights)")
    evaluate.add_argument(
        "--scenes", default=DEFAULT_HELDOUT_SET, help="a scene set, or several comma-separated (one table)"
    )
    evaluate.add_argument("--threshold", type=float, default=0.5)
    evaluate.add_argument("--threads", type=int, default=1)
    evaluate.add_argument(
        "--dtype",
        choices=EVAL_DTYPES,
        default=None,
        help="qint8: int8 linear layers, as the detector option (default: qint8 for the bundled "
        "weights, as --detector vlm; else float32)",
    )
    evaluate.add_argument(
        "--views",
        type=int,
        default=None,
        help="1 or 2, as the detector option (default: 2 for the bundled weights, as --detector vlm; else 1)",
    )

    reproduce = commands.add_parser(
        "reproduce",
        help="the bundled arm weights' whole recipe (4 scene sets, 7 training runs; ~3 h on 2 cores)",
    )
    reproduce.add_argument("--work-dir", default=DEFAULT_WORK_DIR, help="where the sets and models go")
    reproduce.add_argument("--workers", type=int, default=2, help="processes rendering the scene sets")
    reproduce.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads of every training run (default: each run's recorded count, which repeats "
        "its weights bit for bit; another count gives comparable weights)",
    )
    reproduce.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="shrink every set and stage by this factor in (0, 1] (a smoke run; 1: the recorded recipe)",
    )
    reproduce.add_argument("--plan", action="store_true", help="print the steps and which are done; run none")

    finetune = commands.add_parser("finetune", help="LoRA-adapt a detector to a new scene set (peft)")
    finetune.add_argument("--model", default=None, help="checkpoint folder (default: the bundled weights)")
    finetune.add_argument(
        "--adapt-set", required=True, help="scene set(s), comma-separated, to draw the pairs from"
    )
    finetune.add_argument(
        "--eval-set", required=True, help="scene set for the before/after confusion matrices"
    )
    finetune.add_argument("--out", default="out/vlm/finetuned")
    finetune.add_argument("--pairs", type=int, default=128)
    finetune.add_argument(
        "--draw",
        default="balanced",
        help="the pairs' answers: balanced (half yes, half no) or as-set (the adapt set's ratio)",
    )
    finetune.add_argument("--steps", type=int, default=150)
    finetune.add_argument("--rank", type=int, default=8)
    finetune.add_argument("--lr", type=float, default=2e-3)
    finetune.add_argument("--seed", type=int, default=0)
    finetune.add_argument("--threads", type=int, default=1)
    finetune.add_argument(
        "--task",
        default=None,
        help="adapt and judge on one task's questions only (humanoid sets: move-box, ...)",
    )


def _dataset(args: argparse.Namespace) -> int:
    from doremi_bt.registry import SCENE_SETS
    from doremi_bt.vlm.dataset import DatasetConfig, generate_scenes

    SCENE_SETS.get(args.world)  # an unknown world is a one-line error naming the known ones, up front
    training = args.split == "train"
    # Random block colours are the arm's; the humanoid world draws its own (named only).
    default_palette = "mixed" if training and args.world == "arm" else "named"
    config = DatasetConfig(
        scenes=args.scenes,
        image_size_px=args.image_size_px,
        seed=args.seed,
        split=args.split,
        questions_per_scene=args.questions_per_scene,
        episode_frames=args.episode_frames,
        palette=args.palette if args.palette is not None else default_palette,
        camera_jitter=args.camera_jitter if args.camera_jitter is not None else (0.25 if training else 0.0),
    )
    start = time.perf_counter()
    scenes = generate_scenes(config, world=args.world, workers=args.workers)
    path = scenes.save(args.out)
    labels = [q.label for q in scenes.questions]
    hard = sum(q.hard for q in scenes.questions)
    print(
        f"wrote {path}: {len(scenes.images)} scenes, {len(labels)} questions ({sum(labels)} yes, "
        f"{len(labels) - sum(labels)} no, {hard} hard negatives) in {time.perf_counter() - start:.1f} s"
    )
    return 0


def _train(args: argparse.Namespace) -> int:
    from doremi_bt.vlm.train import train

    config = TrainConfig(
        train_set=args.train_set,
        heldout_set=args.heldout_set or None,
        out_dir=args.out,
        seed=args.seed,
        vision_steps=args.vision_steps,
        language_steps=args.language_steps,
        joint_steps=args.joint_steps,
        batch_images=args.batch_images,
        batch_questions=args.batch_questions,
        threads=args.threads,
        vision_lr=args.vision_lr,
        language_lr=args.language_lr,
        joint_lr=args.joint_lr,
        vision_from=args.vision_from,
        resume_from=args.resume_from,
        object_targets=args.object_targets,
        sentence_query_head=args.sentence_query_head,
        query_tokens=args.query_tokens,
        patch_px=args.patch_px,
        kept_patches=args.kept_patches,
        shift_px=args.shift_px,
        question_conditioned=args.question_conditioned,
        tower_questions=args.tower_questions,
    )
    train(config)
    return 0


def _model_dir(argument: str | None) -> str:
    from doremi_bt.vlm.detector import BUNDLED_WEIGHTS

    return argument if argument else str(BUNDLED_WEIGHTS)


def _eval(args: argparse.Namespace) -> int:
    from doremi_bt.vlm.dataset import SceneSet
    from doremi_bt.vlm.evaluate import evaluate_model, paper_rows, prepare_evaluation

    setup = prepare_evaluation(_model_dir(args.model), args.views, args.threads, args.threshold, args.dtype)
    scenes = SceneSet.load_many(args.scenes)
    model, tokenizer, processor, qformer_tokenizer = setup.load()
    result = evaluate_model(
        model, tokenizer, processor, scenes, args.threshold, setup.views, qformer_tokenizer
    )
    print(
        f"{setup.folder} on {args.scenes} (threshold {args.threshold}, views {setup.views}, "
        f"{setup.dtype}); "
        "positive = the constraint holds"
    )
    print(result.table())
    beside_paper = paper_rows(result)
    if beside_paper:
        print("per humanoid task, beside the paper's (appendix) before/after-finetune rows:")
        print(beside_paper)
    return 0


def _finetune(args: argparse.Namespace) -> int:
    from doremi_bt.vlm.evaluate import paper_rows
    from doremi_bt.vlm.finetune import FinetuneConfig, finetune

    config = FinetuneConfig(
        model_dir=_model_dir(args.model),
        adapt_set=args.adapt_set,
        eval_set=args.eval_set,
        out_dir=args.out,
        pairs=args.pairs,
        steps=args.steps,
        rank=args.rank,
        lr=args.lr,
        seed=args.seed,
        threads=args.threads,
        task=args.task,
        draw=args.draw,
    )
    result = finetune(config)
    print("before fine-tuning:")
    print(result.before.table())
    print("after fine-tuning:")
    print(result.after.table())
    beside_paper = paper_rows(result.after)
    if beside_paper:
        print("after fine-tuning, per humanoid task, beside the paper's rows:")
        print(beside_paper)
    print(f"wrote {result.out_dir} (merged checkpoint) and {result.out_dir / 'adapter'}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from pathlib import Path

    from doremi_bt.vlm.recipe import plan_lines, reproduce

    if args.plan:
        print(
            "\n".join(
                [
                    f"the bundled weights' recipe in {args.work_dir}:",
                    *plan_lines(Path(args.work_dir), args.scale, args.threads),
                ]
            )
        )
        return 0
    reproduce(args.work_dir, workers=args.workers, threads=args.threads, scale=args.scale)
    return 0


def run(args: argparse.Namespace) -> int:
    command = args.detector_command
    handlers = {
        "dataset": _dataset,
        "train": _train,
        "eval": _eval,
        "finetune": _finetune,
        "reproduce": _reproduce,
    }
    return handlers[command](args)
