"""Segmenter inference latency on a 640x480 head-camera frame (prints figures, asserts nothing).

Usage:
    python bench/segmenter_latency.py [--checkpoint CKPT] [--frames 30] [--threads 2]
        [--inference-scale S] [--image DATASET_COLOR_PNG]

Reports the median and 90th percentile over ``--frames`` timed calls of ``Segmenter.predict``
(after 3 warm-up calls), for the whole call: resize to the inference scale, network, bilinear
upsampling of the scores to 640x480 and the softmax. Goal: median <= 150 ms on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from shelfpick.perception.segmenter import Segmenter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="default: the shipped checkpoint")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--inference-scale", type=float, default=None)
    parser.add_argument("--image", default=None, help="an RGB image to upscale to 640x480")
    args = parser.parse_args()
    if args.frames < 20:
        parser.error(f"--frames must be >= 20, got {args.frames}")

    segmenter = Segmenter(args.checkpoint, num_threads=args.threads,
                          inference_scale=args.inference_scale)
    if args.image:
        bgr = cv2.imread(args.image, cv2.IMREAD_COLOR)
        if bgr is None:
            parser.error(f"cannot read --image {args.image}")
        rgb = cv2.resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), (640, 480))
    else:
        rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for _ in range(3):
        segmenter.predict(rgb)
    times_ms = []
    for _ in range(args.frames):
        start = time.perf_counter()
        probabilities = segmenter.predict(rgb)
        times_ms.append(1000.0 * (time.perf_counter() - start))
    config = segmenter.config
    print(f"checkpoint: {segmenter.checkpoint_path} ({config['model']}, width {config['width']})")
    print(f"input 640x480 -> network at scale {segmenter.scale_for(640):.3f}, "
          f"output {probabilities.shape}, {args.threads} threads")
    print(f"latency over {args.frames} frames: median {np.median(times_ms):.1f} ms, "
          f"p90 {np.percentile(times_ms, 90):.1f} ms, min {np.min(times_ms):.1f} ms")


if __name__ == "__main__":
    main()
