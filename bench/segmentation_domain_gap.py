"""How much the segmenter loses on images rendered the way the pick renders them.

A dataset drawn with ``shelfpick dataset --like-benchmark`` records per sample whether its color
was rendered natively at the stored size (as the pick's 320x240 head camera renders it) or
supersampled (as the training sets were), and whether it was lit as the pick's world is or by
random lights. This script segments every sample once and reports pixel accuracy and mean IU per
group, so the gap between the training renders and the pick's is a measured figure:

    python bench/segmentation_domain_gap.py --data DIR [--split all|val|train] [--checkpoint CKPT]
        [--json F]
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from shelfpick.perception.dataset import read_dataset_meta, read_sample_meta, split_indices
from shelfpick.perception.evaluation import class_names, scene_confusion_matrices
from shelfpick.perception.seg_metrics import mean_iu, pixel_accuracy
from shelfpick.perception.segmenter import Segmenter
from shelfpick.progress import Progress

GROUPS = {
    "supersampled, random lights": (False, False),
    "supersampled, pick lighting": (False, True),
    "native, random lights": (True, False),
    "native, pick lighting (as the pick renders)": (True, True),
}


def measure(data_dir: Path, checkpoint: str | None, num_threads: int, progress: bool,
            split: str = "all") -> dict:
    """Segments every sample of ``data_dir``'s ``split`` and returns the measures per render
    group."""
    header = read_dataset_meta(data_dir)
    indices = split_indices(header, split)
    if not indices:
        raise ValueError(f"split {split!r} of {data_dir} is empty")
    by_key = {key: name for name, key in GROUPS.items()}
    grouped = {name: [] for name in GROUPS}
    for index in indices:
        meta = read_sample_meta(data_dir, index)
        if "native_color" not in meta:
            raise ValueError(
                f"sample {index} of {data_dir} does not record how it was rendered: "
                "render the dataset with `shelfpick dataset --like-benchmark`")
        grouped[by_key[(bool(meta["native_color"]), bool(meta["pick_lighting"]))]].append(index)
    segmenter = Segmenter(checkpoint, num_threads=num_threads)
    names = class_names(header, segmenter.num_classes)
    matrices = {}
    with Progress(len(indices), "domain gap", unit="images", enabled=progress) as bar:
        for name, group in grouped.items():
            scenes = scene_confusion_matrices(data_dir, group, segmenter, names, bar=bar)
            matrices[name] = sum((m.matrix for m in scenes.values()),
                                 np.zeros((segmenter.num_classes,) * 2, dtype=np.int64))

    def row(images: int, matrix: np.ndarray) -> dict:
        return {"images": images,
                "pixel_accuracy": pixel_accuracy(matrix) if images else None,
                "mean_iu": mean_iu(matrix) if images else None}

    return {"data": str(data_dir), "split": split, "checkpoint": str(segmenter.checkpoint_path),
            "groups": {name: row(len(grouped[name]), matrices[name]) for name in GROUPS},
            "all": row(len(indices), sum(matrices.values()))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, type=Path)
    parser.add_argument("--split", default="all", choices=("all", "train", "val"))
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--num-threads", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()
    try:
        result = measure(args.data, args.checkpoint, args.num_threads, not args.no_progress,
                         args.split)
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"checkpoint {result['checkpoint']}, data {result['data']} ({args.split})")
    print(f"{'render':<46} {'images':>6} {'pixel acc':>9} {'mean IU':>8}")
    for name, row in [*result["groups"].items(), ("all", result["all"])]:
        acc = "-" if row["pixel_accuracy"] is None else f"{row['pixel_accuracy']:.4f}"
        miu = "-" if row["mean_iu"] is None else f"{row['mean_iu']:.4f}"
        print(f"{name:<46} {row['images']:>6} {acc:>9} {miu:>8}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
