"""One settled scene of a segmentation dataset, rendered from free camera poses.

:class:`SceneRenderer` builds the pick's world with :func:`shelfpick.systems.world.add_world`
(shelf at identity, the scene's items at their drop poses; no humanoid, floor or tote, so the
images show the shelf alone against the clear color), drops the items to rest with a discrete
MultibodyPlant (``settle_time_s``) and renders color, depth (32F meters) and the raw render-label
image from any camera pose.

* Lighting: each scene gets a new RenderEngineVtk with random lights (a camera-frame headlight
  plus one or two world-frame directional lights of random direction/intensity) and a random
  clear color (:func:`random_render_engine_params`).
* Camera: one ``RgbdSensor`` on the world frame whose ``X_PB`` is set per view
  (``RgbdSensor.SetX_PB``). Color is rendered at ``supersample`` times the stored resolution and
  area-downsampled (like a 640x480 camera frame downsampled by the segmenter); depth and label at
  the stored resolution.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraConfig, CameraInfo, RgbdSensor

from shelfpick.models.items import ITEM_BODY_NAME
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.dataset_sampling import GenerationConfig
from shelfpick.systems.world import PlacedItem, add_world

RENDERER_NAME = "renderer"
CLIPPING_RANGE_M = (0.05, 5.0)
DEPTH_RANGE_M = (0.1, 4.0)


def random_lights(rng: np.random.Generator) -> list[LightParameter]:
    """Returns 2-3 random directional ``LightParameter``s (a headlight plus world lights)."""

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


def random_render_engine_params(rng: np.random.Generator) -> RenderEngineVtkParams:
    """Returns VTK render settings with :func:`random_lights` and a random, slightly tinted gray
    clear color (the draws in that order, so a scene's images depend only on its rng)."""
    lights = random_lights(rng)
    clear_color = np.clip(rng.uniform(0.35, 0.95) * np.array(
        [1.0, rng.uniform(0.9, 1.0), rng.uniform(0.85, 1.05)]), 0, 1)
    return RenderEngineVtkParams(lights=lights, default_clear_color=clear_color)


def pick_render_engine_params() -> RenderEngineVtkParams:
    """The VTK settings of the pick's world: the renderer's default light and the scenario
    camera's default background (``systems/station.py`` builds its engine the same way)."""
    params = RenderEngineVtkParams()
    params.default_clear_color = CameraConfig().background.rgba[:3]
    return params


class SceneRenderer:
    """One settled scene and an RgbdSensor whose pose is set per view.

    Args:
        config: The generation settings (image size, fov, supersampling, plant step, settle time).
        contents: Bin name -> its catalog item names.
        drop_poses: Bin name -> the items' initial poses ``X_WItem``, in ``contents`` order.
        rng: The scene's random source; the lighting and clear color are drawn from it.
        X_WShelf: The shelf's pose (``drop_poses`` are already in world).
        pick_lighting: Light the scene with the renderer's default (the pick's world) instead of
            random lights; then nothing is drawn from ``rng``.

    Attributes:
        config: The generation settings.
        contents: Bin name -> its catalog item names.
        X_WShelf: The shelf's pose.
        bin_boxes_W: Filled bin name -> its inner box in world.
        world: The world's plant, scene graph and item handles.
        plant: Its MultibodyPlant.
        scene_graph: Its SceneGraph.
        sensor: The free RgbdSensor (color at ``supersample`` x the stored size, depth as stored).
        label_camera: The stored-size camera the label image is rendered with.
        diagram: The built diagram.
        simulator: Its Simulator, advanced to ``settle_time_s``.
        context: The simulator's (settled) diagram context.
        sensor_context: The sensor's context inside ``context``.
    """

    def __init__(self, config: GenerationConfig, contents: dict[str, list],
                 drop_poses: dict[str, list], rng: np.random.Generator,
                 X_WShelf: RigidTransform | None = None, pick_lighting: bool = False):
        self.config = config
        self.contents = contents
        self.X_WShelf = RigidTransform() if X_WShelf is None else X_WShelf
        self.bin_boxes_W = {name: bin_inner_box_W(name, self.X_WShelf) for name in contents}
        builder = DiagramBuilder()
        self.world = add_world(
            builder,
            plant_config=MultibodyPlantConfig(time_step=config.time_step_s,
                                              discrete_contact_approximation="lagged"),
            renderer_name=RENDERER_NAME,
            render_engine=MakeRenderEngineVtk(
                pick_render_engine_params() if pick_lighting
                else random_render_engine_params(rng)),
            X_WShelf=self.X_WShelf,
            placed_items={
                bin_name: [PlacedItem(name, X_WItem) for name, X_WItem in
                           zip(names, drop_poses[bin_name], strict=True)]
                for bin_name, names in contents.items()},
            floor=False,
            add_renderer_after_finalize=True,
        )
        self.plant, self.scene_graph = self.world.plant, self.world.scene_graph
        self.sensor, self.label_camera = _add_free_camera(builder, self.scene_graph, config)
        self.diagram = builder.Build()

        self.simulator = Simulator(self.diagram)
        if config.settle_time_s > 0:
            self.simulator.AdvanceTo(config.settle_time_s)
        self.context = self.simulator.get_mutable_context()
        self.sensor_context = self.sensor.GetMyMutableContextFromRoot(self.context)

    def items_outside_bins(self, margin_m: float = 0.03) -> list[str]:
        """Names of items whose center left their bin's inner box (should be none)."""
        world = self.world
        plant_context = self.plant.GetMyContextFromRoot(self.context)
        outside = []
        for instance_name, instance in world.items.items():
            body = self.plant.GetBodyByName(ITEM_BODY_NAME, instance)
            p_WItem = self.plant.EvalBodyPoseInWorld(plant_context, body).translation()
            bin_box_W = self.bin_boxes_W[world.item_bins[instance_name]]
            X_WBin = bin_box_W.X_ShelfBin.GetAsMatrix4()
            p_BinItem = X_WBin[:3, :3].T @ (p_WItem - X_WBin[:3, 3])
            half = 0.5 * np.asarray(bin_box_W.size_m) + margin_m
            if np.any(np.abs(p_BinItem) > half):
                outside.append(world.item_names[instance_name])
        return outside

    def render(self, X_WC: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns (rgb uint8, depth float32 m, raw render-label int) seen from ``X_WC``."""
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


def _add_free_camera(builder: DiagramBuilder, scene_graph,
                     config: GenerationConfig) -> tuple[RgbdSensor, ColorRenderCamera]:
    """Adds the RgbdSensor on the world frame; returns it and the stored-size label camera."""
    fov_y = math.radians(config.fov_y_deg)
    clipping = ClippingRange(*CLIPPING_RANGE_M)
    ss = config.supersample
    color_core = RenderCameraCore(
        RENDERER_NAME, CameraInfo(config.width * ss, config.height * ss, fov_y), clipping,
        RigidTransform())
    depth_core = RenderCameraCore(
        RENDERER_NAME, CameraInfo(config.width, config.height, fov_y), clipping, RigidTransform())
    sensor = builder.AddSystem(RgbdSensor(
        scene_graph.world_frame_id(), RigidTransform(), ColorRenderCamera(color_core, False),
        DepthRenderCamera(depth_core, DepthRange(*DEPTH_RANGE_M))))
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    # The label image must come at the stored resolution: a second sensor would double the
    # render passes, so the label is rendered through the query object with the depth-sized
    # camera instead.
    return sensor, ColorRenderCamera(depth_core, False)


__all__ = [
    "RENDERER_NAME",
    "SceneRenderer",
    "pick_render_engine_params",
    "random_lights",
    "random_render_engine_params",
]
