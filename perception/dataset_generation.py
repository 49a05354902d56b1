"""Rendering a segmentation dataset with Drake: random bin contents, physics drop, head views.

Per scene (``rng = default_rng([seed, scene_index])``, so each scene depends only on the seed and
its index):

1. Contents: ``bins_per_scene`` distinct bins, drawn mostly from the robot's rows G-L (waist/chest
   height) and some from D-F (``row_weights``), each holding 1-8 distinct items drawn from the 39
   (no item twice in a scene). The shelf stands at ``X_WShelf`` = identity: picking face toward +x.
2. Physics: items start at ``sample_drop_poses`` (non-overlapping, a few cm above the bin floor)
   and are dropped to rest by a discrete MultibodyPlant (``settle_time_s``).
3. Lighting: a new RenderEngineVtk per scene with random lights (a camera-frame headlight plus
   one or two world-frame directional lights of random direction/intensity), random clear color.
4. Views (``views_per_scene``): the head camera stands ``standoff_m`` (~0.7 m) in front of the
   picking face at a random standing y; its height is a standing head height of 1.40-1.45 m
   lowered by 0/50/100/150 mm (the look-around heights); it is yawed toward the bin's center and
   pitched to look into it, with one of 3 pitch offsets 15 deg apart (-15, 0, +15) around that
   gaze, plus jitter (a few cm of position, a few deg of yaw/pitch/roll). The view's bin is one of
   the scene's filled bins.
5. Images: color, depth (32F meters) and label are rendered by one ``RgbdSensor`` on the world frame
   whose ``X_PB`` is set per view (``RgbdSensor.SetX_PB``). Color is rendered at
   ``supersample`` times the stored resolution and area-downsampled (like a 640x480 camera frame
   downsampled by the segmenter), then jittered (brightness, white balance, sensor noise). The label
   image is mapped to catalog ids (``catalog_label_image``: 1..39 items, everything else 0).

Images are stored at 320x240 (fov_y 45 deg, fov_x ~58 deg: an Xtion-like head camera; at 640x480
the same fov has twice the focal length), which keeps CPU training feasible. The segmenter runs a
640x480 frame at this scale (see :mod:`shelfpick.perception.segmenter`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from shelfpick.models.catalog import item_names, label_names
from shelfpick.perception.dataset import DatasetWriter

ROBOT_ROWS = ("G", "H", "I", "J", "K", "L")
UPPER_ROWS = ("D", "E", "F")
LOOK_AROUND_LOWERINGS_M = (0.0, 0.05, 0.10, 0.15)
PITCH_OFFSETS_DEG = (-15.0, 0.0, 15.0)
RENDERER_NAME = "renderer"


@dataclasses.dataclass
class GenerationConfig:
    """Everything a generated dataset depends on (recorded in ``meta.json``).

    Attributes:
        num_images: Number of images (the last scene may have fewer views).
        seed: Generation seed.
        views_per_scene: Camera views rendered per settled scene.
        width, height: Stored image size in pixels.
        fov_y_deg: Vertical field of view.
        supersample: Color is rendered this many times larger and area-downsampled.
        bins_per_scene: (min, max) number of filled bins.
        items_per_bin: (min, max) items per filled bin.
        robot_row_probability: Probability that a filled bin is in rows G-L (else D-F).
        settle_time_s: Simulated time for the items to come to rest.
        time_step_s: Discrete plant step.
        standoff_m: Camera distance in front of the picking face.
        head_height_m: (min, max) standing camera height above the floor.
        standing_y_m: (min, max) of the camera's y (the robot's standing point across the shelf).
        position_jitter_m: Uniform jitter of the camera position per axis.
        angle_jitter_deg: Uniform jitter of yaw, pitch and roll.
    """

    num_images: int = 100
    seed: int = 0
    views_per_scene: int = 8
    width: int = 320
    height: int = 240
    fov_y_deg: float = 45.0
    supersample: int = 2
    bins_per_scene: tuple[int, int] = (3, 5)
    items_per_bin: tuple[int, int] = (1, 8)
    robot_row_probability: float = 0.8
    settle_time_s: float = 0.6
    time_step_s: float = 2e-3
    standoff_m: float = 0.7
    head_height_m: tuple[float, float] = (1.40, 1.45)
    standing_y_m: tuple[float, float] = (-0.30, 0.30)
    position_jitter_m: float = 0.03
    angle_jitter_deg: float = 3.0

    def validate(self) -> None:
        """Raises ValueError naming the first bad field."""
        for name in ("num_images", "views_per_scene", "width", "height", "supersample"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.fov_y_deg < 180:
            raise ValueError(f"fov_y_deg must be in (0, 180), got {self.fov_y_deg}")
        low, high = self.items_per_bin
        if not 1 <= low <= high:
            raise ValueError(f"items_per_bin must be 1 <= min <= max, got {self.items_per_bin}")
        low, high = self.bins_per_scene
        if not 1 <= low <= high <= len(ROBOT_ROWS) + len(UPPER_ROWS):
            raise ValueError(f"bins_per_scene must be 1 <= min <= max <= 9, got "
                             f"{self.bins_per_scene}")
        if self.settle_time_s < 0 or self.time_step_s <= 0:
            raise ValueError(f"settle_time_s must be >= 0 and time_step_s > 0, got "
                             f"{self.settle_time_s}, {self.time_step_s}")

    def intrinsics(self) -> dict:
        """Returns fx, fy, cx, cy of the stored images (Drake's CameraInfo convention)."""
        fy = 0.5 * self.height / math.tan(0.5 * math.radians(self.fov_y_deg))
        return {"fx": fy, "fy": fy, "cx": self.width / 2 - 0.5, "cy": self.height / 2 - 0.5}


def look_at_X_WC(p_WC: np.ndarray, p_WTarget: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """Returns the 4x4 pose of a camera optical frame at ``p_WC`` looking at ``p_WTarget``.

    Drake/OpenCV camera convention: +z along the gaze, +x right in the image, +y down, with the
    image upright w.r.t. world +z (then rolled by ``roll_rad`` about the gaze).
    """
    z_C = np.asarray(p_WTarget, float) - np.asarray(p_WC, float)
    norm = np.linalg.norm(z_C)
    if norm < 1e-9:
        raise ValueError("camera position and target coincide")
    z_C /= norm
    x_C = np.cross(z_C, [0.0, 0.0, 1.0])
    if np.linalg.norm(x_C) < 1e-6:
        raise ValueError("gaze is vertical; the image up direction is undefined")
    x_C /= np.linalg.norm(x_C)
    y_C = np.cross(z_C, x_C)
    cos_r, sin_r = math.cos(roll_rad), math.sin(roll_rad)
    x_rolled = cos_r * x_C + sin_r * y_C
    y_rolled = -sin_r * x_C + cos_r * y_C
    X_WC = np.eye(4)
    X_WC[:3, 0], X_WC[:3, 1], X_WC[:3, 2], X_WC[:3, 3] = x_rolled, y_rolled, z_C, p_WC
    return X_WC


def pitch_about_camera_x(X_WC: np.ndarray, pitch_rad: float, yaw_rad: float = 0.0) -> np.ndarray:
    """Returns X_WC tilted by ``pitch_rad`` (positive looks down) and panned by ``yaw_rad`` (about
    world z, positive turns left)."""
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    # Rotation about the camera's +x: positive turns +z toward +y, i.e. the gaze goes down.
    R_CC2 = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    R_yaw_W = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    out = X_WC.copy()
    out[:3, :3] = R_yaw_W @ X_WC[:3, :3] @ R_CC2
    return out


def sample_scene_contents(rng: np.random.Generator, config: GenerationConfig) -> dict[str, list]:
    """Returns ``{bin_name: [item names]}`` for one scene (no item twice)."""
    num_bins = int(rng.integers(config.bins_per_scene[0], config.bins_per_scene[1] + 1))
    robot_bins = [f"bin_{r}" for r in ROBOT_ROWS]
    upper_bins = [f"bin_{r}" for r in UPPER_ROWS]
    chosen: list[str] = []
    while len(chosen) < num_bins:
        pool = robot_bins if rng.random() < config.robot_row_probability else upper_bins
        pool = [b for b in pool if b not in chosen] or [
            b for b in robot_bins + upper_bins if b not in chosen]
        chosen.append(pool[int(rng.integers(len(pool)))])
    names = list(item_names())
    order = [names[i] for i in rng.permutation(len(names))]
    contents: dict[str, list] = {}
    for bin_name in sorted(chosen):
        count = int(rng.integers(config.items_per_bin[0], config.items_per_bin[1] + 1))
        count = min(count, len(order))
        contents[bin_name] = [order.pop() for _ in range(count)]
    return {k: v for k, v in contents.items() if v}


def sample_scene(rng: np.random.Generator, config: GenerationConfig
                 ) -> tuple[dict[str, list], dict[str, list]]:
    """Returns the scene's ``{bin: [item names]}`` and ``{bin: [initial X_WItem]}``.

    A bin too full for ``sample_drop_poses`` loses its last item until the rest fit.
    """
    from pydrake.math import RigidTransform

    from shelfpick.models.scene import sample_drop_poses
    from shelfpick.models.shelf import bin_inner_box_W

    contents = sample_scene_contents(rng, config)
    poses: dict[str, list] = {}
    for bin_name in list(contents):
        names = contents[bin_name]
        box = bin_inner_box_W(bin_name, RigidTransform())
        while True:
            try:
                poses[bin_name] = sample_drop_poses(rng, box, names)
                break
            except ValueError:
                if len(names) == 1:
                    raise
                names = names[:-1]
        contents[bin_name] = names
    return contents, poses


def random_lights(rng: np.random.Generator) -> list:
    """Returns 2-3 random directional ``LightParameter``s (a headlight plus world lights)."""
    from pydrake.geometry import LightParameter, Rgba

    def warmth() -> Rgba:
        # Slightly warm (less blue) or cold (less red) white.
        tint = rng.uniform(-0.06, 0.06)
        return Rgba(1.0 - max(-tint, 0.0), 1.0 - abs(tint) * 0.5, 1.0 - max(tint, 0.0), 1.0)

    lights = [LightParameter(type="directional", frame="camera", color=warmth(),
                             intensity=float(rng.uniform(0.45, 0.95)),
                             direction=np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2),
                                                 1.0]))]
    for _ in range(int(rng.integers(1, 3))):
        # From above and in front of the shelf (toward -x, downward), with random spread.
        direction = np.array([-rng.uniform(0.2, 1.0), rng.uniform(-0.6, 0.6),
                              -rng.uniform(0.3, 1.0)])
        lights.append(LightParameter(type="directional", frame="world", color=warmth(),
                                     intensity=float(rng.uniform(0.15, 0.6)),
                                     direction=direction))
    return lights


def sample_view_X_WC(rng: np.random.Generator, config: GenerationConfig, bin_box_W,
                     face_x_W: float) -> tuple[np.ndarray, dict]:
    """Returns a random head-camera pose looking into ``bin_box_W`` and how it was drawn."""
    X_WBin = _as_matrix(_bin_pose(bin_box_W))
    size = np.asarray(bin_box_W.size_m, float)
    p_WBinCenter = X_WBin[:3, 3]
    lowering = float(LOOK_AROUND_LOWERINGS_M[int(rng.integers(len(LOOK_AROUND_LOWERINGS_M)))])
    pitch_offset = float(PITCH_OFFSETS_DEG[int(rng.integers(len(PITCH_OFFSETS_DEG)))])
    jitter = config.position_jitter_m
    head_height = float(rng.uniform(*config.head_height_m))
    p_WC = np.array([
        face_x_W + config.standoff_m + rng.uniform(-jitter, jitter),
        rng.uniform(*config.standing_y_m),
        head_height - lowering + rng.uniform(-jitter, jitter) / 3,
    ])
    # Gaze at the bin's lower middle (items lie on the floor), a little jittered inside the bin.
    p_WGaze = p_WBinCenter + X_WBin[:3, :3] @ np.array([
        rng.uniform(-0.15, 0.15) * size[0], rng.uniform(-0.2, 0.2) * size[1],
        rng.uniform(-0.25, 0.05) * size[2]])
    angle_jitter = math.radians(config.angle_jitter_deg)
    X_WC = look_at_X_WC(p_WC, p_WGaze, roll_rad=rng.uniform(-angle_jitter, angle_jitter) / 2)
    X_WC = pitch_about_camera_x(
        X_WC, math.radians(pitch_offset) + rng.uniform(-angle_jitter, angle_jitter),
        yaw_rad=rng.uniform(-angle_jitter, angle_jitter))
    return X_WC, {"lowering_m": lowering, "pitch_offset_deg": pitch_offset,
                  "head_height_m": head_height}


def _bin_pose(bin_box_W):
    for name in ("X_WBin", "X_ShelfBin", "X_WB", "pose"):
        if hasattr(bin_box_W, name):
            return getattr(bin_box_W, name)
    raise AttributeError(f"bin box {bin_box_W!r} has no pose attribute")


def _as_matrix(X) -> np.ndarray:
    return X.GetAsMatrix4() if hasattr(X, "GetAsMatrix4") else np.asarray(X, float)


def jitter_color(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Returns ``rgb`` with random brightness, white balance and Gaussian sensor noise."""
    image = rgb.astype(np.float32)
    gains = rng.uniform(0.85, 1.15) * rng.uniform(0.95, 1.05, size=3)
    image = image * gains.astype(np.float32)
    noise_sigma = rng.uniform(0.0, 3.0)
    image += rng.normal(0.0, noise_sigma, size=image.shape).astype(np.float32)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


class SceneRenderer:
    """One settled scene and an RgbdSensor whose pose is set per view."""

    def __init__(self, config: GenerationConfig, contents: dict[str, list],
                 drop_poses: dict[str, list], rng: np.random.Generator):
        from pydrake.geometry import (
            ClippingRange,
            ColorRenderCamera,
            DepthRange,
            DepthRenderCamera,
            MakeRenderEngineVtk,
            RenderCameraCore,
            RenderEngineVtkParams,
        )
        from pydrake.math import RigidTransform
        from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.sensors import CameraInfo, RgbdSensor

        from shelfpick.models.catalog import item_by_name
        from shelfpick.models.items import add_item
        from shelfpick.models.render_labels import assign_render_labels
        from shelfpick.models.shelf import add_shelf, bin_inner_box_W

        self.config = config
        self.contents = contents
        self.X_WShelf = RigidTransform()
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(
            MultibodyPlantConfig(time_step=config.time_step_s,
                                 discrete_contact_approximation="lagged"), builder)
        shelf = add_shelf(plant, self.X_WShelf)
        self.bin_boxes_W = {name: bin_inner_box_W(name, self.X_WShelf) for name in contents}
        item_instances = {}
        self.item_bodies = []
        for bin_name, names in contents.items():
            for name in names:
                instance = add_item(plant, name)
                item_instances[instance] = item_by_name(name).label
                self.item_bodies.append((bin_name, name, instance))
        plant.Finalize()
        params = RenderEngineVtkParams(
            lights=random_lights(rng),
            default_clear_color=np.clip(rng.uniform(0.35, 0.95) * np.array(
                [1.0, rng.uniform(0.9, 1.0), rng.uniform(0.85, 1.05)]), 0, 1))
        scene_graph.AddRenderer(RENDERER_NAME, MakeRenderEngineVtk(params))
        assign_render_labels(plant, scene_graph, item_instances, shelf_instances=(shelf,))

        fov_y = math.radians(config.fov_y_deg)
        clipping = ClippingRange(0.05, 5.0)
        ss = config.supersample
        color_core = RenderCameraCore(
            RENDERER_NAME, CameraInfo(config.width * ss, config.height * ss, fov_y), clipping,
            RigidTransform())
        depth_core = RenderCameraCore(
            RENDERER_NAME, CameraInfo(config.width, config.height, fov_y), clipping,
            RigidTransform())
        self.sensor = builder.AddSystem(RgbdSensor(
            scene_graph.world_frame_id(), RigidTransform(), ColorRenderCamera(color_core, False),
            DepthRenderCamera(depth_core, DepthRange(0.1, 4.0))))
        builder.Connect(scene_graph.get_query_output_port(), self.sensor.query_object_input_port())
        # The label image must come at the stored resolution: a second sensor would double the
        # render passes, so the label is rendered by the depth-sized camera below.
        self.label_camera = ColorRenderCamera(depth_core, False)
        self.scene_graph = scene_graph
        self.diagram = builder.Build()
        self.plant = plant

        self.simulator = Simulator(self.diagram)
        context = self.simulator.get_mutable_context()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        for bin_name in contents:
            poses = drop_poses[bin_name]
            bodies = [b for b in self.item_bodies if b[0] == bin_name]
            for (_, _, instance), X_WItem in zip(bodies, poses, strict=True):
                body = plant.get_body(plant.GetBodyIndices(instance)[0])
                plant.SetFreeBodyPose(plant_context, body, X_WItem)
        if config.settle_time_s > 0:
            self.simulator.AdvanceTo(config.settle_time_s)
        self.context = context
        self.sensor_context = self.sensor.GetMyMutableContextFromRoot(context)

    def items_outside_bins(self, margin_m: float = 0.03) -> list[str]:
        """Names of items whose center left their bin's inner box (should be none)."""
        plant_context = self.plant.GetMyContextFromRoot(self.context)
        outside = []
        for bin_name, name, instance in self.item_bodies:
            body = self.plant.get_body(self.plant.GetBodyIndices(instance)[0])
            p_WItem = self.plant.EvalBodyPoseInWorld(plant_context, body).translation()
            X_WBin = _as_matrix(_bin_pose(self.bin_boxes_W[bin_name]))
            p_BinItem = X_WBin[:3, :3].T @ (p_WItem - X_WBin[:3, 3])
            half = 0.5 * np.asarray(self.bin_boxes_W[bin_name].size_m) + margin_m
            if np.any(np.abs(p_BinItem) > half):
                outside.append(name)
        return outside

    def render(self, X_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns (rgb uint8, depth float32 m, raw render-label int) seen from ``X_WC``."""
        from pydrake.math import RigidTransform

        self.sensor.SetX_PB(self.sensor_context, RigidTransform(X_WC))
        color = self.sensor.color_image_output_port().Eval(self.sensor_context).data[:, :, :3]
        if self.config.supersample > 1:
            color = cv2.resize(np.ascontiguousarray(color), (self.config.width, self.config.height),
                               interpolation=cv2.INTER_AREA)
        depth = self.sensor.depth_image_32F_output_port().Eval(self.sensor_context).data[:, :, 0]
        query = self.scene_graph.get_query_output_port().Eval(
            self.scene_graph.GetMyContextFromRoot(self.context))
        label = query.RenderLabelImage(self.label_camera, self.scene_graph.world_frame_id(),
                                       RigidTransform(X_WC))
        return (np.array(color, dtype=np.uint8), np.array(depth, dtype=np.float32),
                np.array(label.data[:, :, 0]))


def generate_dataset(out_dir: str | Path, config: GenerationConfig, progress: bool = True) -> dict:
    """Renders ``config.num_images`` samples into ``out_dir`` (see :mod:`.dataset` for the format).

    Returns:
        ``{"num_images", "num_scenes", "wall_time_s", "images_per_s", "items_outside_bins"}``.
    """
    from shelfpick.models.catalog import item_by_name
    from shelfpick.models.render_labels import catalog_label_image
    from shelfpick.models.shelf import bin_inner_box_W

    config.validate()
    generator_record = dataclasses.asdict(config)
    generator_record["renderer"] = "RenderEngineVtk"
    writer = DatasetWriter(out_dir, config.seed, (config.width, config.height),
                           config.intrinsics(), label_names(), generator=generator_record)
    from pydrake.math import RigidTransform

    face_x_W = _picking_face_x(bin_inner_box_W, RigidTransform())
    start = time.monotonic()
    num_scenes = math.ceil(config.num_images / config.views_per_scene)
    outside_total = 0
    index = 0
    bar = tqdm(total=config.num_images, desc="dataset", disable=not progress, dynamic_ncols=True)
    for scene_index in range(num_scenes):
        rng = np.random.default_rng([config.seed, scene_index])
        contents, drop_poses = sample_scene(rng, config)
        scene = SceneRenderer(config, contents, drop_poses, rng)
        outside = scene.items_outside_bins()
        outside_total += len(outside)
        all_items = [name for names in contents.values() for name in names]
        filled_bins = sorted(contents)
        robot_bins = [b for b in filled_bins if b[-1] in ROBOT_ROWS]
        for view_index in range(config.views_per_scene):
            if index >= config.num_images:
                break
            pool = robot_bins if robot_bins and rng.random() < 0.8 else filled_bins
            view_bin = pool[int(rng.integers(len(pool)))]
            X_WC, view_record = sample_view_X_WC(rng, config, scene.bin_boxes_W[view_bin],
                                                 face_x_W)
            color, depth, raw_label = scene.render(X_WC)
            label = catalog_label_image(raw_label)
            writer.write_sample(index, jitter_color(color, rng), depth, label, {
                "scene_index": scene_index,
                "view_index": view_index,
                "bin": view_bin,
                "bin_contents": contents,
                "item_names": all_items,
                "item_labels": [item_by_name(n).label for n in all_items],
                "items_outside_bins": outside,
                "view": view_record,
                "X_WC": X_WC,
                "X_WShelf": np.eye(4).tolist(),
            })
            index += 1
            bar.update(1)
    bar.close()
    writer.finalize()
    wall = time.monotonic() - start
    return {"num_images": index, "num_scenes": num_scenes, "wall_time_s": wall,
            "images_per_s": index / max(wall, 1e-9), "items_outside_bins": outside_total}


def _picking_face_x(bin_inner_box_W, X_WShelf) -> float:
    """World x of the shelf's picking face: the front plane of the bins' inner boxes."""
    box = bin_inner_box_W("bin_H", X_WShelf)
    X_WBin = _as_matrix(_bin_pose(box))
    # The inner box's x extent is the bin depth; its +x face is the front opening.
    return float(X_WBin[0, 3] + 0.5 * np.asarray(box.size_m)[0])
