"""Label map integration speed against its peers (OctoMap, Open3D), on realistic 640x480 frames of a
shelf bin.

Scene: a bin 0.45 m deep, 0.30 m wide and 0.30 m high (the clip box) with a floor, back and side
walls and a ceiling (label 0) whose inner faces lie 1 mm inside the clip box, and five items on
the floor. The camera stands 0.60 m in front of the opening, looking in; its field of view
(fx = fy = 1280 px, 28 x 21 degrees) spans the opening, so nearly all of the 307,200 pixels return
a point in the bin (97 %; the rest hit the walls just outside the clip box). Each frame moves the
camera by up to 1 cm and 1 degree. The probability image is a 40-channel softmax of noise plus a
bump on each pixel's true label, drawn anew per frame.

Ours: ``integrate_frame`` from depth + probabilities + pose, registration included. Peers (see
``map_peers.py``), on the same frames, their inputs prepared outside the timed region (world
points as float64, Open3D images and poses as tensors):

* ``a_target_1mm``: target-only map, 1 mm voxels, no carving, log-odds only (``count_hits``
  off, like OctoMap's tree). Peers: ``OcTree.updateNodes(points, True)``, one binary hit per
  point (a different map), and ``OcTree.updateNode(center, log_odds)`` once per hit voxel with
  our map's own per-voxel increments (``frame_hit_log_odds``, computed outside the timed region):
  the same map as ours, checked (``same_map_max_abs_difference`` over our observed voxels).
  Each with ``lazy_eval`` off and on (then ``updateInnerOccupancy()`` once per frame). Every
  OctoMap tree gets our clamping thresholds and miss probability.
* ``b_labels40_5mm_carve``: 40 labels, 5 mm, projective carving. Peers: ``insertPointCloud``
  (ray casting from the camera origin, one binary occupancy) in seven configurations, fastest
  included (``discretize=True``, the bounding-box limit set to the clip box, the points cropped
  to it), and Open3D's ``VoxelBlockGrid`` (CPU, block resolution 8: TSDF + weight, and the same
  with a 40-channel float32 attribute, which its ``integrate`` allocates but does not fuse).
  Against Open3D's one channel, ours is also timed keeping one (a target-only map, carving):
  ``ours_one_channel_ms_per_frame``, ``one_channel_ratio_vs_open3d_tsdf``.
* ``c_labels40_10mm_carve``: the same at 10 mm.

``ratio`` = peer / ours per frame (median wall time); ``cpu_ratio`` the same in thread CPU time
(``time.thread_time``, which leaves out the time a loaded machine spends running other
processes). Each case reports ``ratio_vs_fastest_peer`` (against the peer configuration of least
wall time), ``ratio_vs_fastest_octomap``, and ``ratio_vs_same_map_octomap`` (a) or
``ratio_vs_open3d_tsdf`` (b, c), with their CPU counterparts. Every process runs OpenMP with one
thread unless ``OMP_NUM_THREADS`` is set (ours is single-threaded; ``process_cpu_ms_per_frame``
shows any peer thread). Ours runs before and after the peers and its median is over both runs,
to even out a drift of the (shared) machine's load. The numba kernels of the map are compiled
(or loaded from numba's disk cache) once per process before the timed frames, like a warm-up
frame, and that time is reported apart (``jit_warmup_ms``). Open3D is optional (the ``bench``
extra): without it the output says so and the rest runs.

Each case runs in its own subprocess. ``peak_rss_mb`` (``resource.getrusage`` max RSS) is read
after our map has taken all frames and before any peer is imported: that case's own peak,
synthetic frames included; ``baseline_rss_mb`` is the same process just before the map is built.
``--ray-sampling-frames K`` also times carving by numpy ray sampling (the alternative to the
projective pass) on K frames.

Run:
    python bench/map_benchmark.py [--json FILE] [--frames N] [--ray-sampling-frames K]
        [--only CASE ...]
"""

import argparse
import dataclasses
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time

import map_peers
import numpy as np

from shelfpick.perception._map_kernels import compile_kernels
from shelfpick.perception.camera_model import (
    CameraIntrinsics,
    SceneBox,
    depth_image_to_points_W,
    look_at,
    points_in_box_mask,
    render_boxes,
)
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.map_integrator import frame_hit_log_odds, integrate_frame

TARGET_LABEL = 5
CASES = {
    "a_target_1mm": {
        "config": {
            "voxel_size_m": 0.001,
            "target_only": True,
            "carve_free_space": False,
            # Log-odds alone, as OctoMap's tree keeps them (hit counting adds one random memory
            # access per hit voxel, about 10 % here).
            "count_hits": False,
        },
        "peers": "update",
    },
    "b_labels40_5mm_carve": {"config": {"voxel_size_m": 0.005}, "peers": "insert"},
    "c_labels40_10mm_carve": {"config": {"voxel_size_m": 0.01}, "peers": "insert"},
}
# What each peer does, against ours (see map_peers.py).
PEER_WORK = {
    "updateNodes": "OctoMap updateNodes: one binary hit per point (a different map)",
    "updateNodes_lazy": "the same, lazy_eval + updateInnerOccupancy per frame",
    "same_map_updateNode": "OctoMap updateNode per hit voxel with our log-odds (the same map)",
    "same_map_updateNode_lazy": "the same, lazy_eval + updateInnerOccupancy per frame",
    "insertPointCloud_default": "OctoMap insertPointCloud: a ray per point, binary occupancy",
    "insertPointCloud_lazy": "the same, lazy_eval + updateInnerOccupancy per frame",
    "insertPointCloud_discretize": "discretize=True: a ray per distinct end voxel",
    "insertPointCloud_discretize_lazy": "discretize=True, lazy_eval + updateInnerOccupancy",
    "insertPointCloud_discretize_bbx": "discretize=True, bounding-box limit = the clip box",
    "insertPointCloud_discretize_bbx_lazy": "discretize=True, the box limit, lazy_eval",
    "insertPointCloud_discretize_crop": "discretize=True, points cropped to the clip box",
    "open3d_tsdf": "Open3D VoxelBlockGrid TSDF + weight (one channel, a band of 8 voxels)",
    "open3d_tsdf_label40": "the same with a 40-channel attribute allocated, not fused",
}

NUM_LABELS = 40
BIN_SIZE_M = (0.45, 0.30, 0.30)
INTRINSICS = CameraIntrinsics(width=640, height=480, fx=1280.0, fy=1280.0, cx=319.5, cy=239.5)


def pose(p, yaw=0.0, pitch=0.0):
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    X = np.eye(4)
    X[:3, :3] = Rz @ Ry
    X[:3, 3] = p
    return X


def bin_scene():
    """The clip box pose and the boxes of the scene (bin opening at x = 0, floor at z = 0)."""
    depth_m, width_m, height_m = BIN_SIZE_M
    X_WBin = pose([depth_m / 2, 0.0, height_m / 2])
    inset_m, wall_m = 0.001, 0.02
    x_center = depth_m / 2
    half_wall_m = wall_m / 2
    walls = [
        # Floor, ceiling, back, left and right.
        SceneBox(pose([x_center, 0, inset_m - half_wall_m]), (depth_m, width_m, wall_m), 0),
        SceneBox(
            pose([x_center, 0, height_m - inset_m + half_wall_m]), (depth_m, width_m, wall_m), 0
        ),
        SceneBox(
            pose([depth_m - inset_m + half_wall_m, 0, height_m / 2]), (wall_m, width_m, height_m), 0
        ),
        SceneBox(
            pose([x_center, width_m / 2 - inset_m + half_wall_m, height_m / 2]),
            (depth_m, wall_m, height_m),
            0,
        ),
        SceneBox(
            pose([x_center, -width_m / 2 + inset_m - half_wall_m, height_m / 2]),
            (depth_m, wall_m, height_m),
            0,
        ),
    ]
    floor_z = inset_m
    items = [
        SceneBox(pose([0.25, 0.04, floor_z + 0.05], yaw=0.4), (0.12, 0.09, 0.10), TARGET_LABEL),
        SceneBox(pose([0.15, -0.08, floor_z + 0.04], yaw=-0.2), (0.08, 0.06, 0.08), 12),
        SceneBox(pose([0.36, -0.03, floor_z + 0.06]), (0.06, 0.20, 0.12), 22),
        SceneBox(pose([0.10, 0.09, floor_z + 0.015], yaw=0.1), (0.20, 0.10, 0.03), 19),
        SceneBox(pose([0.30, 0.10, floor_z + 0.11]), (0.07, 0.07, 0.22), 29),
    ]
    return X_WBin, walls + items


def camera_poses(num_frames, seed=0):
    """Camera 0.60 m in front of the opening at mid height, jittered by 1 cm and 1 degree."""
    rng = np.random.default_rng(seed)
    X_WC_nominal = look_at([-0.60, 0.0, BIN_SIZE_M[2] / 2], [0.0, 0.0, BIN_SIZE_M[2] / 2])
    poses = []
    for _ in range(num_frames):
        angles = rng.uniform(-math.radians(1.0), math.radians(1.0), 2)
        jitter = pose(rng.uniform(-0.01, 0.01, 3), *angles)
        X_WC = X_WC_nominal.copy()
        X_WC[:3, :3] = jitter[:3, :3] @ X_WC[:3, :3]
        X_WC[:3, 3] += jitter[:3, 3]
        poses.append(X_WC)
    return poses


class ProbabilityImages:
    """Softmax of fixed noise plus a bump of 5 on each pixel's true label, into one buffer."""

    def __init__(self, seed=0):
        rng = np.random.default_rng(seed)
        shape = (INTRINSICS.height, INTRINSICS.width, NUM_LABELS)
        self._noise = rng.standard_normal(shape, dtype=np.float32)
        self.buffer = np.empty(shape, dtype=np.float32)

    def make(self, label_image, shift):
        np.copyto(self.buffer, np.roll(self._noise, shift, axis=1))
        np.put_along_axis(self.buffer, label_image[..., np.newaxis].astype(np.int64), 5.0, -1)
        self.buffer -= self.buffer.max(axis=2, keepdims=True)
        np.exp(self.buffer, out=self.buffer)
        self.buffer /= self.buffer.sum(axis=2, keepdims=True)
        return self.buffer


def ray_sampling_free_voxels(grid, points_W, p_WOrigin, margin_m, chunk=16384):
    """The alternative to projective carving, timed for comparison only: the voxels crossed by
    each camera-to-return segment (up to a margin before the return), found by sampling every
    segment inside the clip box at half-voxel steps, vectorized over chunks of rays."""
    X_BoxW = np.linalg.inv(grid.X_WBox)
    half = 0.5 * grid.size_m
    origin = X_BoxW[:3, :3] @ p_WOrigin + X_BoxW[:3, 3]
    direction = points_W.astype(np.float64) @ X_BoxW[:3, :3].T + X_BoxW[:3, 3] - origin
    length = np.linalg.norm(direction, axis=1)
    safe = np.where(np.abs(direction) < 1e-12, 1e-12, direction)
    t_low, t_high = (-half - origin) / safe, (half - origin) / safe
    t_near = np.clip(np.max(np.minimum(t_low, t_high), axis=1), 0.0, 1.0)
    t_far = np.clip(np.min(np.maximum(t_low, t_high), axis=1), 0.0, 1.0 - margin_m / length)
    rays = np.flatnonzero(t_near < t_far)
    step_m = 0.5 * grid.voxel_size_m
    free = np.zeros(grid.num_voxels, dtype=bool)
    shape = np.array(grid.shape)
    for begin in range(0, rays.size, chunk):
        ray = rays[begin : begin + chunk]
        steps = np.arange(int(np.ceil(np.max((t_far[ray] - t_near[ray]) * length[ray]) / step_m)))
        t = t_near[ray, np.newaxis] + steps * (step_m / length[ray, np.newaxis])
        inside = t < t_far[ray, np.newaxis]
        samples = origin + t[..., np.newaxis] * direction[ray, np.newaxis, :]
        ijk = np.floor((samples[inside] + half) / grid.voxel_size_m).astype(np.int64)
        ijk = np.clip(ijk, 0, shape - 1)
        free[np.ravel_multi_index(ijk.T, grid.shape)] = True
    return free


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclasses.dataclass
class Frames:
    """The synthetic frames of a case: camera poses, depth images and label images."""

    poses: list
    depths: list
    label_images: list


def render_frames(scene, num_frames):
    """Renders the scene from the jittered camera poses."""
    frames = Frames(camera_poses(num_frames), [], [])
    for X_WC in frames.poses:
        frame = render_boxes(
            scene, INTRINSICS, X_WC, num_labels=NUM_LABELS, make_probabilities=False
        )
        frames.depths.append(frame.depth)
        frames.label_images.append(frame.label_image)
    return frames


def time_ours(X_WBin, config, frames, probabilities):
    """Fuses every frame into a new map; returns it and the per-frame wall and CPU times."""
    label_map = LabelOccupancyMap(X_WBin, BIN_SIZE_M, config, target_label=TARGET_LABEL)
    times, cpu_times = [], []
    for index, X_WC in enumerate(frames.poses):
        image = probabilities.make(frames.label_images[index], index)
        start, cpu_start = time.perf_counter(), time.thread_time()
        integrate_frame(label_map, frames.depths[index], image, INTRINSICS, X_WC)
        cpu_times.append(time.thread_time() - cpu_start)
        times.append(time.perf_counter() - start)
    return label_map, times, cpu_times


def time_ray_sampling(label_map, frames, num_frames):
    """Seconds per frame of carving by numpy ray sampling, on the first ``num_frames``."""
    config = label_map.config
    if not config.carve_free_space:
        return []
    margin_m = config.carve_margin_voxels * config.voxel_size_m
    seconds = []
    for index in range(num_frames):
        points_W, _ = depth_image_to_points_W(frames.depths[index], INTRINSICS, frames.poses[index])
        start = time.perf_counter()
        ray_sampling_free_voxels(label_map.grid, points_W, frames.poses[index][:3, 3], margin_m)
        seconds.append(time.perf_counter() - start)
    return seconds


def time_peers(name, config, frames, X_WBin):
    """Every peer configuration of a case; returns ``(PeerTimes by peer, notes)``."""
    peers, notes = {}, {}
    if CASES[name]["peers"] == "update":
        for suffix, lazy_eval in (("", False), ("_lazy", True)):
            peers["updateNodes" + suffix] = map_peers.time_octomap_update_nodes(
                config, frames, INTRINSICS, lazy_eval
            )
        # Our map's own per-voxel increments, computed (not applied) by a map of the case.
        binning_map = LabelOccupancyMap(X_WBin, BIN_SIZE_M, config, target_label=TARGET_LABEL)
        probabilities = ProbabilityImages()
        frame_updates = []
        for index, X_WC in enumerate(frames.poses):
            image = probabilities.make(frames.label_images[index], index)
            voxels, delta = frame_hit_log_odds(
                binning_map, frames.depths[index], image, INTRINSICS, X_WC
            )
            centers_W = binning_map.grid.centers_W(voxels).astype(np.float64)
            frame_updates.append((centers_W, delta[:, 0]))
        del binning_map
        for suffix, lazy_eval in (("", False), ("_lazy", True)):
            peers["same_map_updateNode" + suffix], tree = map_peers.time_octomap_same_map(
                config, frame_updates, lazy_eval
            )
        notes["same_map_tree"] = tree
        return peers, notes
    for config_name in map_peers.INSERT_CONFIGS:
        peers["insertPointCloud_" + config_name] = map_peers.time_octomap_insert(
            config_name, config, frames, INTRINSICS, X_WBin, BIN_SIZE_M
        )
    open3d, why = map_peers.open3d_status()
    notes["open3d"] = why or f"open3d {open3d.__version__}"
    if open3d is not None:
        for suffix, channels in (("", 0), ("_label40", NUM_LABELS)):
            peers["open3d_tsdf" + suffix], notes["open3d_tsdf" + suffix] = map_peers.time_open3d(
                open3d, config.voxel_size_m, frames, INTRINSICS, channels
            )
    return peers, notes


def peer_summaries(peers, ms_per_frame, cpu_ms_per_frame):
    """Each peer's median times and ratios (peer / ours)."""
    summaries = {}
    for peer, times in peers.items():
        wall_ms = 1e3 * statistics.median(times.wall_s)
        cpu_ms = 1e3 * statistics.median(times.cpu_s)
        summaries[peer] = {
            "ms_per_frame": wall_ms,
            "cpu_ms_per_frame": cpu_ms,
            "process_cpu_ms_per_frame": 1e3 * statistics.median(times.process_cpu_s),
            "ratio": wall_ms / ms_per_frame,
            "cpu_ratio": cpu_ms / cpu_ms_per_frame,
            "work": PEER_WORK[peer],
        }
    return summaries


def comparison_ratios(name, summaries):
    """The case's headline ratios: against the fastest peer, the fastest OctoMap call, and the
    same-map OctoMap call (a) or Open3D's TSDF-only integration (b, c). Each names the peer
    configuration of least wall time, and of least CPU time for the CPU ratio."""
    groups = {
        "fastest_peer": lambda peer: True,
        "fastest_octomap": lambda peer: not peer.startswith("open3d"),
    }
    if CASES[name]["peers"] == "update":
        groups["same_map_octomap"] = lambda peer: peer.startswith("same_map")
    else:
        groups["open3d_tsdf"] = lambda peer: peer == "open3d_tsdf"
    ratios = {}
    for group, member in groups.items():
        candidates = [peer for peer in summaries if member(peer)]
        if not candidates:
            ratios[group] = None
            continue
        by_wall = min(candidates, key=lambda peer: summaries[peer]["ms_per_frame"])
        by_cpu = min(candidates, key=lambda peer: summaries[peer]["cpu_ms_per_frame"])
        ratios[group] = by_wall
        ratios["ratio_vs_" + group] = summaries[by_wall]["ratio"]
        ratios[group + "_by_cpu"] = by_cpu
        ratios["cpu_ratio_vs_" + group] = summaries[by_cpu]["cpu_ratio"]
    return ratios


def run_case(name, num_frames, ray_sampling_frames=0):
    """Runs one case; returns its figures (see the module docstring)."""
    case = CASES[name]
    X_WBin, scene = bin_scene()
    frames = render_frames(scene, num_frames)
    probabilities = ProbabilityImages()
    probabilities.make(frames.label_images[0], 0)
    points_W, _ = depth_image_to_points_W(frames.depths[0], INTRINSICS, frames.poses[0])
    fraction_in_box = float(points_in_box_mask(points_W, X_WBin, BIN_SIZE_M).mean())
    num_points = int(points_W.shape[0])
    del points_W
    config = LabelMapConfig(**case["config"])
    baseline_rss = peak_rss_mb()
    # The kernels' JIT compilation (or disk-cache load) happens once per process, like a
    # warm-up frame: timed here and kept out of the per-frame figures.
    start = time.perf_counter()
    compile_kernels()
    jit_warmup_s = time.perf_counter() - start

    # Ours first, alone: its peak memory is read before any peer is even imported.
    label_map, ours_s, ours_cpu_s = time_ours(X_WBin, config, frames, probabilities)
    ours_rss = peak_rss_mb()
    target_voxels = int(label_map.occupied_flat_indices(TARGET_LABEL).size)
    ray_sampling_s = time_ray_sampling(label_map, frames, ray_sampling_frames)
    del label_map

    # Against Open3D's one channel, ours also keeps one (the target's), carving as before.
    one_channel = dataclasses.replace(config, target_only=True)
    measure_one_channel = case["peers"] == "insert"
    if measure_one_channel:
        one_channel_times = time_ours(X_WBin, one_channel, frames, probabilities)[1:]
    peers, notes = time_peers(name, config, frames, X_WBin)
    # Ours again after the peers: the median over both runs evens out a drift of the load.
    if measure_one_channel:
        again = time_ours(X_WBin, one_channel, frames, probabilities)[1:]
        one_channel_times = [a + b for a, b in zip(one_channel_times, again, strict=True)]
    label_map, ours_again_s, ours_again_cpu_s = time_ours(X_WBin, config, frames, probabilities)
    ours_s += ours_again_s
    ours_cpu_s += ours_again_cpu_s

    ms_per_frame = 1e3 * statistics.median(ours_s)
    cpu_ms_per_frame = 1e3 * statistics.median(ours_cpu_s)
    summaries = peer_summaries(peers, ms_per_frame, cpu_ms_per_frame)
    result = {
        "ms_per_frame": ms_per_frame,
        "cpu_ms_per_frame": cpu_ms_per_frame,
        **comparison_ratios(name, summaries),
        "peers": summaries,
        "peak_rss_mb": ours_rss,
        "baseline_rss_mb": baseline_rss,
        "peers_peak_rss_mb": peak_rss_mb(),
        "frames": num_frames,
        "points_per_frame": num_points,
        "fraction_points_in_clip_box": fraction_in_box,
        "voxels": int(label_map.grid.num_voxels),
        "target_voxels_occupied": target_voxels,
        "ours_ms_first_frame": 1e3 * ours_s[0],
        "jit_warmup_ms": 1e3 * jit_warmup_s,
        "ray_sampling_carve_ms": (
            1e3 * statistics.median(ray_sampling_s) if ray_sampling_s else None
        ),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
    }
    if "same_map_tree" in notes:
        largest, missing = map_peers.same_map_difference(notes["same_map_tree"], label_map)
        result["same_map_max_abs_difference"] = largest
        result["same_map_observed_voxels_without_node"] = missing
        result["same_map_voxels_compared"] = int(np.count_nonzero(label_map.observed))
    for key in ("open3d", "open3d_tsdf", "open3d_tsdf_label40"):
        if key in notes:
            result[key if key == "open3d" else key + "_grid"] = notes[key]
    if measure_one_channel:
        result.update(one_channel_figures(*one_channel_times, summaries))
    return result


def one_channel_figures(wall_s, cpu_s, summaries):
    """Our one-channel map's median times, and its ratios to Open3D's TSDF when it ran."""
    figures = {
        "ours_one_channel_ms_per_frame": 1e3 * statistics.median(wall_s),
        "ours_one_channel_cpu_ms_per_frame": 1e3 * statistics.median(cpu_s),
    }
    if "open3d_tsdf" in summaries:
        tsdf = summaries["open3d_tsdf"]
        figures["one_channel_ratio_vs_open3d_tsdf"] = (
            tsdf["ms_per_frame"] / figures["ours_one_channel_ms_per_frame"]
        )
        figures["one_channel_cpu_ratio_vs_open3d_tsdf"] = (
            tsdf["cpu_ms_per_frame"] / figures["ours_one_channel_cpu_ms_per_frame"]
        )
    return figures


def print_case(name, result):
    """One case's table: ours, then every peer configuration."""
    print(f"\n{name}: {result['voxels']} voxels")
    header = f"{'':<38}{'ms':>9}{'cpu ms':>9}{'ratio':>9}{'cpu ratio':>11}  work"
    print(header)
    print("-" * 110)
    print(f"{'ours':<38}{result['ms_per_frame']:>9.1f}{result['cpu_ms_per_frame']:>9.1f}")
    for peer, summary in result["peers"].items():
        print(
            f"{peer:<38}{summary['ms_per_frame']:>9.1f}{summary['cpu_ms_per_frame']:>9.1f}"
            f"{summary['ratio']:>8.1f}x{summary['cpu_ratio']:>10.1f}x  {summary['work']}"
        )
    for group in ("fastest_peer", "fastest_octomap", "same_map_octomap", "open3d_tsdf"):
        if result.get(group):
            print(
                f"  vs {group}: {result['ratio_vs_' + group]:.1f}x ({result[group]}), cpu "
                f"{result['cpu_ratio_vs_' + group]:.1f}x ({result[group + '_by_cpu']})"
            )
    if "same_map_max_abs_difference" in result:
        print(
            f"  same map: OctoMap's log-odds differ from ours by at most "
            f"{result['same_map_max_abs_difference']:.2e} over {result['same_map_voxels_compared']}"
            f" observed voxels ({result['same_map_observed_voxels_without_node']} without a node)"
        )
    if "ours_one_channel_ms_per_frame" in result:
        line = (
            f"  ours with one channel (target only, carving): "
            f"{result['ours_one_channel_ms_per_frame']:.1f} ms, cpu "
            f"{result['ours_one_channel_cpu_ms_per_frame']:.1f} ms"
        )
        if "one_channel_ratio_vs_open3d_tsdf" in result:
            line += (
                f"; vs open3d_tsdf {result['one_channel_ratio_vs_open3d_tsdf']:.1f}x, cpu "
                f"{result['one_channel_cpu_ratio_vs_open3d_tsdf']:.1f}x"
            )
        print(line)
    if "open3d" in result:
        print(f"  Open3D: {result['open3d']}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the results to this file")
    parser.add_argument("--frames", type=int, default=12, help="frames per case (>= 10)")
    parser.add_argument(
        "--ray-sampling-frames",
        type=int,
        default=0,
        help="also time a numpy ray-sampling carve (the alternative to projective carving) on "
        "this many frames of the carving cases",
    )
    parser.add_argument("--case", choices=sorted(CASES), help=argparse.SUPPRESS)
    parser.add_argument("--only", nargs="+", choices=sorted(CASES), help="run only these cases")
    args = parser.parse_args()

    if args.case:
        result = run_case(args.case, args.frames, args.ray_sampling_frames)
        print(json.dumps(result))
        return

    # The peers' OpenMP loops on one thread, as ours runs, unless the caller says otherwise.
    environment = dict(os.environ)
    environment.setdefault("OMP_NUM_THREADS", "1")
    results = {}
    for name in args.only or CASES:
        command = [sys.executable, __file__, "--case", name, "--frames", str(args.frames)]
        command += ["--ray-sampling-frames", str(args.ray_sampling_frames)]
        output = subprocess.run(
            command, check=True, capture_output=True, text=True, env=environment
        ).stdout
        results[name] = json.loads(output.strip().splitlines()[-1])

    any_result = next(iter(results.values()))
    print(
        f"{any_result['points_per_frame']} points/frame "
        f"({100 * any_result['fraction_points_in_clip_box']:.1f}% in the clip box), "
        f"median over {args.frames} frames; ratio = peer / ours (wall), cpu ratio the same in "
        f"thread CPU time; OMP_NUM_THREADS={any_result['omp_num_threads']}"
    )
    for name, result in results.items():
        print_case(name, result)
    print(
        "\nPeak RSS (our map's process after all frames, before any peer; synthetic frames "
        "included): "
        + ", ".join(
            f"{name} {result['peak_rss_mb']:.0f} MB (from {result['baseline_rss_mb']:.0f})"
            for name, result in results.items()
        )
    )
    print(
        "JIT warm-up (numba compile, or load from its disk cache), once per process before the "
        "timed frames and excluded from them: "
        + ", ".join(f"{name} {result['jit_warmup_ms']:.0f} ms" for name, result in results.items())
    )
    for name, result in results.items():
        if result["ray_sampling_carve_ms"] is not None:
            print(
                f"{name}: carving by numpy ray sampling {result['ray_sampling_carve_ms']:.0f} ms "
                f"per frame (free-space part only) vs the whole projective frame "
                f"{result['ms_per_frame']:.1f} ms"
            )
    if args.json:
        with open(args.json, "w") as file:
            json.dump(results, file, indent=2)


if __name__ == "__main__":
    main()
