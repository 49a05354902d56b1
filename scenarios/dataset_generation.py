"""Rendering a segmentation dataset with Drake: random bin contents, physics drop, head views.

Per scene (``rng = default_rng([seed, scene_index])``, so each scene depends only on the seed and
its index), in this order of draws:

1. Contents and drop poses (:func:`~shelfpick.perception.dataset_sampling.sample_scene`), then
   the world's draws the config asks for (the shelf's displacement, native color, the pick's
   lighting: :func:`~shelfpick.perception.dataset_sampling.sample_scene_world`).
2. Lighting and clear color (unless the pick's lighting), then the drop to rest
   (:class:`~shelfpick.systems.dataset_renderer.SceneRenderer`, on the pick's world).
3. Per view (``views_per_scene``): the viewed bin, one of the scene's filled bins
   (:func:`~shelfpick.perception.dataset_sampling.sample_view_bin`), the head camera pose
   (:func:`~shelfpick.perception.dataset_sampling.sample_view_X_WC`), then the color jitter
   (:func:`~shelfpick.perception.dataset_sampling.jitter_color`). The label image is mapped to
   catalog ids (``catalog_label_image``: 1..39 items, everything else 0).

The samples are written by :class:`~shelfpick.perception.dataset.DatasetWriter` (see
:mod:`shelfpick.perception.dataset` for the format).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from shelfpick.models.catalog import item_by_name, label_names
from shelfpick.models.render_labels import catalog_label_image
from shelfpick.perception.dataset import DatasetWriter
from shelfpick.perception.dataset_sampling import (
    GenerationConfig,
    jitter_color,
    picking_face_x_W,
    sample_scene,
    sample_scene_world,
    sample_view_bin,
    sample_view_X_WC,
)
from shelfpick.progress import Progress
from shelfpick.systems.dataset_renderer import SceneRenderer


def generate_dataset(out_dir: str | Path, config: GenerationConfig, progress: bool = True) -> dict:
    """Renders ``config.num_images`` samples into ``out_dir`` (see :mod:`.dataset` for the format).

    Args:
        out_dir: The output directory (must not hold a dataset).
        config: The generation settings (validated here).
        progress: Whether to show a progress bar.

    Returns:
        ``{"num_images", "num_scenes", "wall_time_s", "images_per_s", "items_outside_bins"}``.
    """
    config.validate()
    generator_record = dataclasses.asdict(config)
    generator_record["renderer"] = "RenderEngineVtk"
    writer = DatasetWriter(out_dir, config.seed, (config.width, config.height),
                           config.intrinsics(), label_names(), generator=generator_record)
    start = time.monotonic()
    num_scenes = math.ceil(config.num_images / config.views_per_scene)
    outside_total = 0
    index = 0
    with Progress(config.num_images, "dataset", "image", enabled=progress) as bar:
        for scene_index in range(num_scenes):
            num_views = min(config.views_per_scene, config.num_images - index)
            outside = _write_scene(writer, config, scene_index, index, num_views, bar)
            outside_total += len(outside)
            index += num_views
    writer.finalize()
    wall = time.monotonic() - start
    return {"num_images": index, "num_scenes": num_scenes, "wall_time_s": wall,
            "images_per_s": index / max(wall, 1e-9), "items_outside_bins": outside_total}


def _write_scene(writer: DatasetWriter, config: GenerationConfig, scene_index: int,
                 first_index: int, num_views: int, bar: Progress) -> list[str]:
    """Renders and writes one scene's ``num_views`` samples; returns the items that left a bin."""
    rng = np.random.default_rng([config.seed, scene_index])
    contents, drop_poses = sample_scene(rng, config)
    world = sample_scene_world(rng, config)
    # The drop poses are drawn in the nominal shelf's bins; the displaced shelf carries them.
    drop_poses = {bin_name: [world.X_WShelf @ X_WItem for X_WItem in poses]
                  for bin_name, poses in drop_poses.items()}
    scene_config = dataclasses.replace(config, supersample=1) if world.native_color else config
    scene = SceneRenderer(scene_config, contents, drop_poses, rng, X_WShelf=world.X_WShelf,
                          pick_lighting=world.pick_lighting)
    face_x_W = picking_face_x_W(world.X_WShelf)
    outside = scene.items_outside_bins()
    all_items = [name for names in contents.values() for name in names]
    for view_index in range(num_views):
        view_bin = sample_view_bin(rng, contents)
        X_WC, view_record = sample_view_X_WC(rng, config, scene.bin_boxes_W[view_bin], face_x_W)
        color, depth, raw_label = scene.render(X_WC)
        label = catalog_label_image(raw_label)
        writer.write_sample(first_index + view_index, jitter_color(color, rng, config), depth,
                            label, {
            "scene_index": scene_index,
            "view_index": view_index,
            "bin": view_bin,
            "bin_contents": contents,
            "item_names": all_items,
            "item_labels": [item_by_name(n).label for n in all_items],
            "items_outside_bins": outside,
            "view": view_record,
            "X_WC": X_WC,
            "X_WShelf": world.X_WShelf.GetAsMatrix4().tolist(),
            "native_color": world.native_color,
            "pick_lighting": world.pick_lighting,
        })
        bar.update(1)
    return outside


__all__ = ["generate_dataset"]
