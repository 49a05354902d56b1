"""The simulated world every Drake diagram of shelfpick renders: plant, scene graph, shelf, items.

:func:`add_world` adds to a DiagramBuilder the MultibodyPlant + SceneGraph with a render engine,
the shelf, the items at their default poses and, optionally, the humanoid, the floor and the tote
(the ordered place). :func:`shelfpick.systems.station.build_station` builds the pick's world with
it and adds the head camera; :mod:`shelfpick.systems.dataset_renderer` builds a dataset scene's
world with it (no humanoid, floor or tote) and adds a free camera. :func:`place_items` resolves a
scenario's ``bin_contents`` (given poses or a seeded drop) to the items' initial poses.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    HalfSpace,
    ProximityProperties,
    RenderEngine,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.catalog import item_by_name
from shelfpick.models.items import ITEM_BODY_NAME, add_item
from shelfpick.models.render_labels import assign_render_labels
from shelfpick.models.scene import sample_drop_poses
from shelfpick.models.scene_config import ItemPlacement, OrderedPlace, RobotStance
from shelfpick.models.shelf import add_shelf, bin_inner_box_W

FLOOR_SIZE_M = (6.0, 6.0, 0.1)
FLOOR_FRICTION = CoulombFriction(static_friction=0.8, dynamic_friction=0.6)
FLOOR_POINT_CONTACT_STIFFNESS_N_PER_M = 3.0e4
FLOOR_HUNT_CROSSLEY_DISSIPATION_S_PER_M = 5.0
FLOOR_RGBA = Rgba(0.55, 0.52, 0.48, 1.0)
TOTE_RGBA = Rgba(0.15, 0.35, 0.75, 1.0)
TOTE_FLOOR_COLLISION_THICKNESS_M = 0.04
PEDESTAL_RGBA = Rgba(0.45, 0.42, 0.40, 1.0)


@dataclasses.dataclass
class PlacedItem:
    """One item of the world and where it starts.

    Attributes:
        name: The catalog item name.
        X_WItem: The item body's initial (default) pose in world.
    """

    name: str
    X_WItem: RigidTransform


@dataclasses.dataclass
class World:
    """The handles :func:`add_world` returns.

    Attributes:
        plant: The finalized MultibodyPlant (named ``plant``).
        scene_graph: Its SceneGraph (named ``scene_graph``), holding the renderer.
        shelf: The shelf's model instance.
        humanoid: The humanoid's model instance, or None when the world has none.
        items: Item instance name -> model instance, in sorted bin order.
        item_names: Item instance name -> catalog item name.
        item_bins: Item instance name -> the bin it was put in.
        initial_item_poses: Item instance name -> its default pose ``X_WItem``.
    """

    plant: MultibodyPlant
    scene_graph: SceneGraph
    shelf: ModelInstanceIndex
    humanoid: ModelInstanceIndex | None
    items: dict[str, ModelInstanceIndex]
    item_names: dict[str, str]
    item_bins: dict[str, str]
    initial_item_poses: dict[str, RigidTransform]


def add_world(
    builder: DiagramBuilder,
    *,
    plant_config: MultibodyPlantConfig,
    renderer_name: str,
    render_engine: RenderEngine,
    X_WShelf: RigidTransform,
    placed_items: dict[str, list[PlacedItem]],
    robot: RobotStance | None = None,
    ordered_place: OrderedPlace | None = None,
    floor: bool = True,
    add_renderer_after_finalize: bool = False,
) -> World:
    """Adds the simulated world to ``builder`` and finalizes its plant.

    The world is the MultibodyPlant + SceneGraph with ``render_engine``, the shelf welded at
    ``X_WShelf``, optionally the humanoid in its nominal posture, the items at their default poses,
    optionally the floor and the tote, and the render labels of :func:`assign_render_labels`.
    Model instances are added in that order (shelf, humanoid, items by sorted bin), which fixes
    body indices and so the simulation: callers that must reproduce a run must not reorder them.

    Args:
        builder: The DiagramBuilder to add the plant and scene graph to.
        plant_config: The MultibodyPlant settings.
        renderer_name: The name the render engine is registered under.
        render_engine: The RenderEngine (e.g. ``MakeRenderEngineVtk(params)``).
        X_WShelf: The shelf's pose in world.
        placed_items: Bin name -> its items and their initial poses (see :func:`place_items`).
        robot: Where the humanoid stands; None leaves the humanoid out.
        ordered_place: The tote; None leaves it out.
        floor: Whether to add the floor (a box whose top face is z = 0).
        add_renderer_after_finalize: Add ``render_engine`` after ``plant.Finalize()``, not first.
            Coplanar shelf faces z-fight, and the winner depends on the order geometries reach
            the engine: the dataset renderer adds it late, as it always did, to keep its images.

    Returns:
        The World.
    """
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    if not add_renderer_after_finalize:
        scene_graph.AddRenderer(renderer_name, render_engine)

    shelf = add_shelf(plant, X_WShelf)
    humanoid = humanoid_model.add_humanoid(plant) if robot is not None else None
    items, item_names, item_bins, initial_item_poses = _add_items(plant, placed_items)
    if floor:
        _add_floor(plant)
    if ordered_place is not None:
        _add_ordered_place(plant, ordered_place)
    for instance_name, X_WItem in initial_item_poses.items():
        body = plant.GetBodyByName(ITEM_BODY_NAME, items[instance_name])
        plant.SetDefaultFloatingBaseBodyPose(body, X_WItem)

    plant.Finalize()
    if add_renderer_after_finalize:
        scene_graph.AddRenderer(renderer_name, render_engine)
    if humanoid is not None:
        plant.SetDefaultPositions(
            humanoid,
            humanoid_model.nominal_positions(plant, humanoid, base_xy_yaw=robot.base_xy_yaw()),
        )
    assign_render_labels(
        plant,
        scene_graph,
        item_instances={
            instance: item_by_name(item_names[name]).label for name, instance in items.items()
        },
        robot_instances=(humanoid,) if humanoid is not None else (),
        shelf_instances=(shelf,),
    )
    return World(
        plant=plant,
        scene_graph=scene_graph,
        shelf=shelf,
        humanoid=humanoid,
        items=items,
        item_names=item_names,
        item_bins=item_bins,
        initial_item_poses=initial_item_poses,
    )


def place_items(
    bin_contents: dict[str, list[ItemPlacement]], random_seed: int, X_WShelf: RigidTransform
) -> dict[str, list[PlacedItem]]:
    """Returns each bin's items with their initial poses ``X_WItem``, in placement order.

    Given poses are taken as they are; the others are drawn per bin (in sorted bin order) from
    one rng seeded with ``random_seed``, so the draw depends only on the seed and the contents.

    Args:
        bin_contents: Bin name -> its items (given poses, or None for a seeded drop pose).
        random_seed: Seeds the drop poses of the items without a given pose.
        X_WShelf: The shelf's pose in world.

    Returns:
        Bin name -> its placed items, bins in sorted order.
    """
    rng = np.random.default_rng(random_seed)
    placed: dict[str, list[PlacedItem]] = {}
    for bin_name in sorted(bin_contents):
        bin_box_W = bin_inner_box_W(bin_name, X_WShelf)
        placements = bin_contents[bin_name]
        sampled = iter(
            sample_drop_poses(rng, bin_box_W, [p.name for p in placements if p.X_BinItem is None])
        )
        placed[bin_name] = [
            PlacedItem(
                placement.name,
                next(sampled)
                if placement.X_BinItem is None
                else bin_box_W.X_ShelfBin @ placement.X_BinItem.GetDeterministicValue(),
            )
            for placement in placements
        ]
    return placed


def _add_items(plant: MultibodyPlant, placed_items: dict[str, list[PlacedItem]]):
    items: dict[str, ModelInstanceIndex] = {}
    item_names: dict[str, str] = {}
    item_bins: dict[str, str] = {}
    poses: dict[str, RigidTransform] = {}
    for bin_name in sorted(placed_items):
        for placed in placed_items[bin_name]:
            instance = add_item(plant, placed.name)
            instance_name = plant.GetModelInstanceName(instance)
            items[instance_name] = instance
            item_names[instance_name] = placed.name
            item_bins[instance_name] = bin_name
            poses[instance_name] = placed.X_WItem
    return items, item_names, item_bins, poses


def _add_floor(plant: MultibodyPlant) -> None:
    # The floor is a room-sized rigid-hydroelastic box (top face z = 0), as the shelf and the
    # tote are: an item knocked onto it rests on its face. An item fast enough to pass the box's
    # top face in one step (it gets no hydroelastic force from inside the box), or thrown past
    # the room, lands on a point-contact half-space at the box's bottom, and stays finite there.
    # The floor was that box with default point contact: items sank through it, fell forever
    # and drove the plant non-finite. (A hydroelastic box much wider than the room goes
    # non-finite under an item landing far from its center: its faces are single triangles.)
    plant.RegisterCollisionGeometry(
        plant.world_body(), RigidTransform([0.0, 0.0, -FLOOR_SIZE_M[2]]), HalfSpace(),
        "floor_net", _floor_point_contact(),
    )
    X_WFloor = RigidTransform([0.0, 0.0, -FLOOR_SIZE_M[2] / 2])
    plant.RegisterCollisionGeometry(
        plant.world_body(), X_WFloor, Box(*FLOOR_SIZE_M), "floor", _rigid_hydroelastic()
    )
    plant.RegisterVisualGeometry(
        plant.world_body(), X_WFloor, Box(*FLOOR_SIZE_M), "floor_visual", FLOOR_RGBA.rgba
    )


class _NoDeformableHalfSpaceWarning(logging.Filter):
    """Drops Drake's warning that a rigid half-space gets no deformable contact: the world has
    no deformable body, and the warning would open every run."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Rigid (non-deformable) half spaces")


logging.getLogger("drake").addFilter(_NoDeformableHalfSpaceWarning())


def _add_ordered_place(plant: MultibodyPlant, place: OrderedPlace) -> None:
    """Adds the tote (an open box) and its pedestal as static world geometry."""
    p_WBottom = np.asarray(place.p_WToteBottom_m, dtype=float)
    size_x, size_y, _ = place.size_m
    wall = place.wall_thickness_m
    for name, (size, p_WBox) in place.wall_boxes_W().items():
        _register_static_box(plant, name, tuple(size), p_WBox, TOTE_RGBA)
    # The tote stands on its pedestal, so its floor can collide as a thicker slab below the floor's
    # top face: an item released over the tote lands on it without tunneling through a thin floor
    # in one time step.
    if p_WBottom[2] > 0:
        thickness = min(TOTE_FLOOR_COLLISION_THICKNESS_M, p_WBottom[2] + wall)
        plant.RegisterCollisionGeometry(
            plant.world_body(),
            RigidTransform(p_WBottom + np.array([0.0, 0.0, wall - thickness / 2])),
            Box(size_x, size_y, thickness), "tote_floor_slab", _rigid_hydroelastic(),
        )
    if p_WBottom[2] > 0:
        _register_static_box(
            plant,
            "tote_pedestal",
            (size_x * 0.9, size_y * 0.9, p_WBottom[2]),
            p_WBottom - np.array([0.0, 0.0, p_WBottom[2] / 2]),
            PEDESTAL_RGBA,
        )


def _floor_point_contact() -> ProximityProperties:
    """Stiff point contact with the floor's friction, for the net below the floor (point contact
    pushes out an item however deep it went)."""
    properties = ProximityProperties()
    AddContactMaterial(
        dissipation=FLOOR_HUNT_CROSSLEY_DISSIPATION_S_PER_M,
        point_stiffness=FLOOR_POINT_CONTACT_STIFFNESS_N_PER_M,
        friction=FLOOR_FRICTION, properties=properties,
    )
    return properties


def _rigid_hydroelastic() -> ProximityProperties:
    """Rigid-hydroelastic contact with the floor's friction, as the shelf has: the compliant items
    landing in the tote get area contact, not a point pushed deep into a thin wall."""
    properties = ProximityProperties()
    AddContactMaterial(friction=FLOOR_FRICTION, properties=properties)
    AddRigidHydroelasticProperties(properties=properties)
    return properties


def _register_static_box(plant, name, size, p_WBox, rgba: Rgba) -> None:
    X_WBox = RigidTransform(p_WBox)
    shape = Box(*size)
    plant.RegisterCollisionGeometry(plant.world_body(), X_WBox, shape, name, _rigid_hydroelastic())
    plant.RegisterVisualGeometry(plant.world_body(), X_WBox, shape, f"{name}_visual", rgba.rgba)


__all__ = ["PlacedItem", "World", "add_world", "place_items"]
