"""The one place that maps Drake render labels to catalog label ids.

Drake's MultibodyPlant gives every perception geometry the render label
``RenderLabel(int(body_index))`` when it registers the geometry (at parse time), so out of the box a
label image holds body indices, which would collide with the catalog ids 1..39. Call
:func:`assign_render_labels` once after all models are parsed and before any Context is created
(before or after ``plant.Finalize()``; both work). It relabels:

* item geometries to ``RenderLabel(catalog label)`` (1..39),
* robot geometries to :data:`ROBOT_RENDER_LABEL` (100),
* shelf geometries to :data:`SHELF_RENDER_LABEL` (101),
* every other perception geometry the plant registered to ``RenderLabel.kDontCare``.

SceneGraph refuses ``RoleAssign.kReplace`` for perception properties, so each geometry's
perception role is removed and assigned anew with the updated ``("label", "id")`` property.
:func:`catalog_label_image` then turns a rendered label image into a catalog class image.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from pydrake.geometry import PerceptionProperties, RenderLabel, Role, RoleAssign, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from shelfpick.models.catalog import BACKGROUND_LABEL, NUM_CLASSES

ROBOT_RENDER_LABEL = RenderLabel(100)
SHELF_RENDER_LABEL = RenderLabel(101)


def _relabel_instance(
    plant: MultibodyPlant,
    scene_graph: SceneGraph,
    instance: ModelInstanceIndex,
    label: RenderLabel,
) -> int:
    inspector = scene_graph.model_inspector()
    source_id = plant.get_source_id()
    count = 0
    for body_index in plant.GetBodyIndices(instance):
        frame_id = plant.GetBodyFrameIdIfExists(body_index)
        if frame_id is None:
            continue
        for geometry_id in inspector.GetGeometries(frame_id, Role.kPerception):
            properties = PerceptionProperties(inspector.GetPerceptionProperties(geometry_id))
            properties.UpdateProperty("label", "id", label)
            scene_graph.RemoveRole(source_id, geometry_id, Role.kPerception)
            scene_graph.AssignRole(source_id, geometry_id, properties, RoleAssign.kNew)
            count += 1
    return count


def assign_render_labels(
    plant: MultibodyPlant,
    scene_graph: SceneGraph,
    item_instances: Mapping[ModelInstanceIndex, int],
    robot_instances: Iterable[ModelInstanceIndex] = (),
    shelf_instances: Iterable[ModelInstanceIndex] = (),
) -> None:
    """Sets the render label of every perception geometry of ``plant``.

    Args:
        plant: The plant whose geometries were registered with ``scene_graph``.
        scene_graph: The SceneGraph (the system, not a context: call before creating Contexts).
        item_instances: Item model instance -> catalog label id (1..39).
        robot_instances: Robot model instances (label 100).
        shelf_instances: Shelf model instances (label 101).

    Raises:
        ValueError: for a catalog label outside 1..39 or an instance listed twice.
    """
    labels: dict[ModelInstanceIndex, RenderLabel] = {}
    for instance, catalog_label in item_instances.items():
        if not 1 <= int(catalog_label) < NUM_CLASSES:
            raise ValueError(
                f"item_instances[{plant.GetModelInstanceName(instance)!r}] = {catalog_label!r}: "
                f"catalog labels are 1..{NUM_CLASSES - 1}"
            )
        labels[instance] = RenderLabel(int(catalog_label))
    for group, label in (
        (robot_instances, ROBOT_RENDER_LABEL),
        (shelf_instances, SHELF_RENDER_LABEL),
    ):
        for instance in group:
            if instance in labels:
                raise ValueError(
                    f"model instance {plant.GetModelInstanceName(instance)!r} is listed twice"
                )
            labels[instance] = label
    for index in range(plant.num_model_instances()):
        instance = ModelInstanceIndex(index)
        _relabel_instance(plant, scene_graph, instance, labels.get(instance, RenderLabel.kDontCare))


def catalog_label_image(render_label_image: np.ndarray) -> np.ndarray:
    """Maps a rendered label image to catalog class ids.

    Args:
        render_label_image: (H, W) or (H, W, 1) integer image from an RgbdSensor's label port
            (``ImageLabel16I.data``).

    Returns:
        (H, W) uint8: catalog ids 1..39 kept; robot, shelf, empty, don't-care and anything else
        become 0 (background).

    Raises:
        ValueError: for a wrong shape or a non-integer dtype.
    """
    image = np.asarray(render_label_image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2:
        raise ValueError(f"render_label_image must be (H, W) or (H, W, 1), got shape {image.shape}")
    if not np.issubdtype(image.dtype, np.integer):
        raise ValueError(f"render_label_image must hold integers, got dtype {image.dtype}")
    is_item = (image >= 1) & (image < NUM_CLASSES)
    return np.where(is_item, image, BACKGROUND_LABEL).astype(np.uint8)
