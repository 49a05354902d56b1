"""The peers of ``map_benchmark.py``: OctoMap's calls and Open3D's ``VoxelBlockGrid``, timed on
the benchmark's frames.

Each timer returns a :class:`PeerTimes` of per-frame wall and CPU seconds; the benchmark calls
them after our map's peak memory is read, so the optional modules (``octomap``, a dev dependency;
``open3d``, the ``bench`` extra) are imported inside them.

OctoMap's ``insertPointCloud`` configurations (:data:`INSERT_CONFIGS`), all with ``maxrange=-1``
(whole beams, as our carving has no range limit below ``max_depth_m``):

* ``default``: the default call, one ray per point, ``lazy_eval=False``.
* ``lazy``: ``lazy_eval=True`` followed by ``updateInnerOccupancy()``.
* ``discretize``: ``discretize=True``, one ray per distinct end voxel.
* ``discretize_lazy``: both.
* ``discretize_bbx``: ``discretize=True`` with the tree's bounding-box limit set to the clip box
  (``useBBXLimit``; the binding exposes it): end points outside the box are dropped and each
  ray's free cells are kept only inside it.
* ``discretize_bbx_lazy``: that and ``lazy_eval``.
* ``discretize_crop``: ``discretize=True`` on the points cropped to the clip box before the call
  (cropping outside the timed region).

Every tree gets our map's clamping thresholds and miss probability (``new_tree``; they matter
to speed, as OctoMap skips an update that would push a clamped voxel further) and OctoMap's
default prob_hit, 0.7. Every configuration leaves the tree query-ready after each frame, as our
map is.
"""

import dataclasses
import time

import numpy as np

from shelfpick.perception.camera_model import depth_image_to_points_W, points_in_box_mask

INSERT_CONFIGS = {
    "default": {"discretize": False, "lazy_eval": False},
    "lazy": {"discretize": False, "lazy_eval": True},
    "discretize": {"discretize": True, "lazy_eval": False},
    "discretize_lazy": {"discretize": True, "lazy_eval": True},
    "discretize_bbx": {"discretize": True, "lazy_eval": False, "bbx": True},
    "discretize_bbx_lazy": {"discretize": True, "lazy_eval": True, "bbx": True},
    "discretize_crop": {"discretize": True, "lazy_eval": False, "crop": True},
}
OPEN3D_BLOCK_RESOLUTION = 8
# Blocks preallocated in Open3D's hash map: over 3x what the bin's frames touch at 5 mm (about
# 600), so that no frame pays a rehash; a 40-channel block is 82 KB.
OPEN3D_BLOCK_COUNT = 2000


@dataclasses.dataclass
class PeerTimes:
    """Per-frame seconds: wall (``perf_counter``), thread CPU (``thread_time``) and process CPU
    (``process_time``, all threads: above the thread CPU only where the peer ran threads)."""

    wall_s: list = dataclasses.field(default_factory=list)
    cpu_s: list = dataclasses.field(default_factory=list)
    process_cpu_s: list = dataclasses.field(default_factory=list)

    def call(self, function, *args, **kwargs):
        """Calls ``function`` and records its times; returns its result."""
        process_start = time.process_time()
        start, cpu_start = time.perf_counter(), time.thread_time()
        result = function(*args, **kwargs)
        self.process_cpu_s.append(time.process_time() - process_start)
        self.cpu_s.append(time.thread_time() - cpu_start)
        self.wall_s.append(time.perf_counter() - start)
        return result


def new_tree(map_config):
    """An ``octomap.OcTree`` at the map's resolution, clamping thresholds and miss probability."""
    import octomap

    tree = octomap.OcTree(map_config.voxel_size_m)
    tree.setClampingThresMin(map_config.p_min)
    tree.setClampingThresMax(map_config.p_max)
    tree.setProbMiss(map_config.p_miss)
    return tree


def world_points(frames, intrinsics, X_WBin=None, size_m=None):
    """Each frame's world points as float64 (cropped to the clip box when it is given)."""
    clouds = []
    for depth, X_WC in zip(frames.depths, frames.poses, strict=True):
        points_W, _ = depth_image_to_points_W(depth, intrinsics, X_WC)
        if X_WBin is not None:
            points_W = points_W[points_in_box_mask(points_W, X_WBin, size_m)]
        clouds.append(np.ascontiguousarray(points_W, dtype=np.float64))
    return clouds


def time_octomap_insert(config_name, map_config, frames, intrinsics, X_WBin, size_m):
    """``OcTree.insertPointCloud`` in one of :data:`INSERT_CONFIGS` on every frame."""
    config = INSERT_CONFIGS[config_name]
    crop = config.get("crop", False)
    clouds = world_points(frames, intrinsics, *((X_WBin, size_m) if crop else ()))
    tree = new_tree(map_config)
    if config.get("bbx", False):
        if not np.allclose(X_WBin[:3, :3], np.eye(3)):
            raise ValueError("OctoMap's bounding box is world-aligned; the clip box is not")
        center = X_WBin[:3, 3]
        tree.setBBXMin(np.asarray(center - 0.5 * np.asarray(size_m), dtype=np.float64))
        tree.setBBXMax(np.asarray(center + 0.5 * np.asarray(size_m), dtype=np.float64))
        tree.useBBXLimit(True)
    lazy_eval = config["lazy_eval"]
    times = PeerTimes()

    def insert(points_W, origin):
        tree.insertPointCloud(
            points_W, origin, maxrange=-1.0, lazy_eval=lazy_eval,
            discretize=config["discretize"],
        )
        if lazy_eval:
            tree.updateInnerOccupancy()  # query-ready after each frame, as our map is

    for points_W, X_WC in zip(clouds, frames.poses, strict=True):
        times.call(insert, points_W, np.ascontiguousarray(X_WC[:3, 3], dtype=np.float64))
    return times


def time_octomap_update_nodes(map_config, frames, intrinsics, lazy_eval):
    """``OcTree.updateNodes(points, True)``: one binary hit per point (not our map: ours updates
    each voxel once with its points' mean probability)."""
    tree = new_tree(map_config)
    times = PeerTimes()

    def update(points_W):
        tree.updateNodes(points_W, True, lazy_eval=lazy_eval)
        if lazy_eval:
            tree.updateInnerOccupancy()

    for points_W in world_points(frames, intrinsics):
        times.call(update, points_W)
    return times


def time_octomap_same_map(map_config, frame_updates, lazy_eval):
    """``OcTree.updateNode(center, log_odds)`` once per hit voxel and frame, with our map's own
    per-voxel increments: the same map as ours (see :func:`same_map_difference`).

    Args:
        map_config: Our map's settings (the tree's resolution, clamps and miss probability).
        frame_updates: Per frame, ``(centers_W (U, 3) float64, log_odds (U,))``: the world
            centers of the frame's hit voxels and their increments. Each frame's are made into
            Python lists of rows and floats before its timed call.
        lazy_eval: Whether inner nodes are updated once per frame instead of per call.

    Returns:
        ``(PeerTimes, tree)``.
    """
    tree = new_tree(map_config)
    times = PeerTimes()

    def update(centers, log_odds):
        for center, value in zip(centers, log_odds, strict=True):
            tree.updateNode(center, value, lazy_eval)
        if lazy_eval:
            tree.updateInnerOccupancy()

    for centers_W, log_odds in frame_updates:
        times.call(update, list(centers_W), [float(value) for value in log_odds])
    return times, tree


def same_map_difference(tree, label_map):
    """``(largest |log-odds difference|, observed voxels without a node)`` between an OcTree and
    a one-channel map, over the map's observed voxels."""
    import octomap

    observed = np.flatnonzero(label_map.observed)
    centers_W = label_map.grid.centers_W(observed).astype(np.float64)
    ours = label_map.log_odds[observed, 0]
    largest, missing = 0.0, 0
    for center, value in zip(centers_W, ours, strict=True):
        try:
            largest = max(largest, abs(tree.search(center).getLogOdds() - float(value)))
        except octomap.NullPointerException:
            missing += 1
    return largest, missing


def open3d_status():
    """``(module, None)`` when Open3D imports, else ``(None, why)``."""
    try:
        import open3d
    except Exception as error:  # ImportError, or OSError for a missing shared library
        return None, f"open3d is not importable ({type(error).__name__}: {error})"
    return open3d, None


def time_open3d(open3d, voxel_size_m, frames, intrinsics, label_channels=0):
    """Open3D's ``VoxelBlockGrid`` (CPU, block resolution 8) integrating every depth frame:
    ``compute_unique_block_coordinates`` then ``integrate`` (TSDF + weight, its defaults: a band
    of 8 voxels around each return, depth_max 10 m as our map's).

    With ``label_channels``, the grid also holds a float32 attribute of that many channels per
    voxel; Open3D's ``integrate`` fuses only ``tsdf``, ``weight`` and ``color``, so the attribute
    is allocated with each block and left untouched (``label_attribute_max_abs`` reads it back).

    Returns:
        ``(PeerTimes, {"blocks": allocated blocks, "label_attribute_max_abs": ... or None})``.
    """
    core = open3d.core
    names, dtypes, channels = ["tsdf", "weight"], [core.float32, core.float32], [[1], [1]]
    if label_channels:
        names.append("label")
        dtypes.append(core.float32)
        channels.append([label_channels])
    grid = open3d.t.geometry.VoxelBlockGrid(
        names, dtypes, channels, voxel_size=voxel_size_m,
        block_resolution=OPEN3D_BLOCK_RESOLUTION, block_count=OPEN3D_BLOCK_COUNT,
        device=core.Device("CPU:0"),
    )
    K = core.Tensor(
        np.array([[intrinsics.fx, 0.0, intrinsics.cx], [0.0, intrinsics.fy, intrinsics.cy],
                  [0.0, 0.0, 1.0]]),
        core.float64,
    )
    images, extrinsics = [], []
    for depth, X_WC in zip(frames.depths, frames.poses, strict=True):
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        images.append(open3d.t.geometry.Image(core.Tensor(depth)))
        extrinsics.append(core.Tensor(np.linalg.inv(X_WC), core.float64))
    times = PeerTimes()

    def integrate(image, extrinsic):
        blocks = grid.compute_unique_block_coordinates(image, K, extrinsic, 1.0, 10.0)
        grid.integrate(blocks, image, K, extrinsic, 1.0, 10.0)

    for image, extrinsic in zip(images, extrinsics, strict=True):
        times.call(integrate, image, extrinsic)
    label_max = grid.attribute("label").abs().max().item() if label_channels else None
    return times, {"blocks": int(grid.hashmap().size()), "label_attribute_max_abs": label_max}
