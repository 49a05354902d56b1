"""The segmentation subcommands of ``shelfpick``: ``dataset``, ``train`` and ``eval``.

``scenarios/cli.py`` registers them with ``add_<name>_arguments(subparser)`` and dispatches to
``run_<name>(args)`` (each returns a process exit code). ``main(argv)`` runs them standalone:
``python -m shelfpick.scenarios.segmentation_cli train --data ... --out ...``. The work is
perception's (:mod:`~shelfpick.scenarios.dataset_generation`, :mod:`~shelfpick.perception.train`,
:mod:`~shelfpick.perception.evaluation`); this module is the command line around it.
"""

import argparse
import json
import sys
from pathlib import Path

from shelfpick.perception.dataset import SPLITS
from shelfpick.perception.dataset_sampling import GenerationConfig, benchmark_like_config
from shelfpick.perception.evaluation import evaluate_checkpoint, format_metrics_table
from shelfpick.perception.fcn import DEFAULT_WIDTH, model_names
from shelfpick.perception.seg_bootstrap import MIN_CLASS_PIXELS, MIN_CLASS_SCENES, NUM_RESAMPLES
from shelfpick.perception.train import TrainConfig, train
from shelfpick.scenarios.dataset_generation import generate_dataset


def add_dataset_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``dataset`` options (render a segmentation dataset with Drake)."""
    defaults = GenerationConfig()
    parser.add_argument("--out", required=True, help="output directory (must not hold a dataset)")
    parser.add_argument("--num", type=int, required=True, help="number of images")
    parser.add_argument("--seed", type=int, default=0, help="generation seed")
    parser.add_argument("--views-per-scene", type=int, default=defaults.views_per_scene)
    parser.add_argument("--image-width", type=int, default=defaults.width)
    parser.add_argument("--image-height", type=int, default=defaults.height)
    parser.add_argument("--settle-time-s", type=float, default=defaults.settle_time_s)
    parser.add_argument(
        "--like-benchmark", action="store_true",
        help="draw scenes the way the pick benchmark does (every bin of rows D-L, 1-7 items, the "
             "shelf displaced) with domain randomization (native and supersampled color, the "
             "pick's lighting and random lights, hue, saturation and blur jitter)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run_dataset(args: argparse.Namespace) -> int:
    """Generates the dataset; prints images/s."""
    settings = dict(views_per_scene=args.views_per_scene, width=args.image_width,
                    height=args.image_height, settle_time_s=args.settle_time_s)
    if args.like_benchmark:
        config = benchmark_like_config(args.num, args.seed, **settings)
    else:
        config = GenerationConfig(num_images=args.num, seed=args.seed, **settings)
    summary = generate_dataset(args.out, config, progress=not args.no_progress)
    print(f"wrote {summary['num_images']} images ({summary['num_scenes']} scenes) to {args.out} "
          f"in {summary['wall_time_s']:.1f} s: {summary['images_per_s']:.2f} images/s")
    return 0


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``train`` options."""
    defaults = TrainConfig()
    parser.add_argument("--data", required=True, nargs="+", metavar="DIR",
                        help="dataset directory; several are concatenated (their splits joined)")
    parser.add_argument("--out", required=True, help="output directory for checkpoints and logs")
    parser.add_argument("--model", default=defaults.model, choices=model_names())
    parser.add_argument("--width", type=float, default=DEFAULT_WIDTH,
                        help="channel-width multiplier (1.0 = VGG16)")
    parser.add_argument("--iters", type=int, default=defaults.iters)
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument("--crop", type=int, nargs=2, metavar=("HEIGHT", "WIDTH"),
                        default=list(defaults.crop_size), help="random training crop")
    parser.add_argument("--no-crop", action="store_true", help="train on whole images")
    parser.add_argument("--lr", type=float, default=defaults.lr)
    parser.add_argument("--lr-schedule", default=defaults.lr_schedule, choices=("poly", "constant"))
    parser.add_argument("--weight-decay", type=float, default=defaults.weight_decay)
    parser.add_argument("--fc6-kernel-size", type=int, default=defaults.fc6_kernel_size)
    parser.add_argument("--no-batch-norm", action="store_true", help="the paper's plain VGG")
    parser.add_argument("--dropout", type=float, default=defaults.dropout)
    parser.add_argument("--val-every", type=int, default=defaults.val_every)
    parser.add_argument("--max-val-images", type=int, default=defaults.max_val_images)
    parser.add_argument("--max-wall-s", type=float, default=defaults.max_wall_s,
                        help="stop after this much wall time (0 = no limit)")
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--num-threads", type=int, default=defaults.num_threads)
    parser.add_argument("--init-checkpoint", default="",
                        help="continue from this checkpoint's weights with a fresh schedule")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run_train(args: argparse.Namespace) -> int:
    """Trains; prints the best validation metrics and checkpoint path."""
    config = TrainConfig(
        data_dir=args.data[0], extra_data_dirs=list(args.data[1:]), out_dir=args.out,
        model=args.model, width=args.width,
        fc6_kernel_size=args.fc6_kernel_size, batch_norm=not args.no_batch_norm,
        dropout=args.dropout, iters=args.iters, batch_size=args.batch_size,
        crop_size=None if args.no_crop else tuple(args.crop), lr=args.lr,
        lr_schedule=args.lr_schedule, weight_decay=args.weight_decay, val_every=args.val_every,
        max_val_images=args.max_val_images, max_wall_s=args.max_wall_s, seed=args.seed,
        num_threads=args.num_threads, init_checkpoint=args.init_checkpoint,
    )
    summary = train(config, progress=not args.no_progress)
    best = summary["best_val"]
    print(f"best checkpoint {summary['best_checkpoint']} (iteration {summary['best_iteration']}): "
          f"val pixel accuracy {best['pixel_accuracy']:.4f}, mean IU {best['mean_iu']:.4f}; "
          f"{summary['iterations']} iterations in {summary['wall_time_s']:.0f} s")
    return 0


def add_eval_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``eval`` options."""
    parser.add_argument("--data", required=True, help="dataset directory")
    parser.add_argument("--checkpoint", default=None, help="checkpoint (default: the shipped one)")
    parser.add_argument("--split", default="val", choices=SPLITS)
    parser.add_argument("--json", default=None, help="write the metrics to this JSON file")
    parser.add_argument("--max-images", type=int, default=0, help="evaluate at most N (0 = all)")
    parser.add_argument("--num-threads", type=int, default=2)
    parser.add_argument("--flip-average", action="store_true",
                        help="average each frame's probabilities with its mirror's")
    parser.add_argument("--bin-contents-prior", action="store_true",
                        help="restrict each frame to the items the shelf holds (every bin's "
                             "contents, per the sample's meta: a view sees neighbouring bins "
                             "too) and the background before the argmax, as a task file lets "
                             "the picker do")
    parser.add_argument("--min-class-pixels", type=int, default=MIN_CLASS_PIXELS,
                        help="a class with fewer ground-truth pixels is flagged and left out of "
                             "the headline mean IU")
    parser.add_argument("--min-class-scenes", type=int, default=MIN_CLASS_SCENES,
                        help="a class occurring in fewer scenes is flagged likewise")
    parser.add_argument("--bootstrap-resamples", type=int, default=NUM_RESAMPLES,
                        help="resamples of the scenes for the 95 %% intervals")
    parser.add_argument("--bootstrap-seed", type=int, default=0)
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run_eval(args: argparse.Namespace) -> int:
    """Prints the metrics table and optionally writes the JSON."""
    metrics = evaluate_checkpoint(args.data, args.checkpoint, args.split, args.max_images,
                                  args.num_threads, progress=not args.no_progress,
                                  flip_average=args.flip_average,
                                  bin_contents_prior=args.bin_contents_prior,
                                  min_class_pixels=args.min_class_pixels,
                                  min_class_scenes=args.min_class_scenes,
                                  num_resamples=args.bootstrap_resamples,
                                  bootstrap_seed=args.bootstrap_seed)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(metrics, indent=1) + "\n")
    print(format_metrics_table(metrics))
    return 0


SUBCOMMANDS = {
    "dataset": (add_dataset_arguments, run_dataset, "render a segmentation dataset with Drake"),
    "train": (add_train_arguments, run_train, "train FCN-32s/FCN-8s from scratch"),
    "eval": (add_eval_arguments, run_eval, "pixel accuracy / mean IU of a checkpoint"),
}


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point with the three subcommands."""
    parser = argparse.ArgumentParser(prog="shelfpick-segmentation")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name, (add_arguments, _, help_text) in SUBCOMMANDS.items():
        add_arguments(subparsers.add_parser(name, help=help_text))
    args = parser.parse_args(argv)
    try:
        return SUBCOMMANDS[args.command][1](args)
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

