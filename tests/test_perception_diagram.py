"""The perception sub-diagram wired to the station: localize from the board, then fuse bin_H."""

import numpy as np
import pytest
from conftest import small_scenario_text
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.catalog import item_by_name
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_localization import pose_error, rendered_image_intrinsics
from shelfpick.perception.label_map import LabelMapConfig
from shelfpick.planning.look_around import localization_viewpoints
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import load_scenario_text
from shelfpick.systems.label_map_fusion import LabelMapFusionConfig
from shelfpick.systems.perception_diagram import (
    CameraSourcePorts,
    PerceptionConfig,
    add_perception,
)
from shelfpick.systems.station import humanoid_desired_state


def test_station_perception_localizes_and_fuses_with_ground_truth_labels():
    scenario = load_scenario_text(small_scenario_text(settle_time_s=0.2))
    station = make_station(scenario)
    builder = DiagramBuilder()
    station_system = builder.AddSystem(station.diagram)
    target = item_by_name(scenario.target.item).label
    config = PerceptionConfig(
        target_bin=scenario.target.bin,
        target_label=target,
        segmenter="oracle",
        gating=LabelMapFusionConfig(dwell_s=0.2),
        map=LabelMapConfig(voxel_size_m=0.01),
        # The items are still falling into place: they move, the camera does not.
    )
    port = station_system.GetOutputPort
    info = station.camera.default_color_render_camera().core().intrinsics()
    perception = add_perception(
        builder,
        CameraSourcePorts(color_image=port("color_image"), depth_image=port("depth_image"),
                          X_WC=port("X_WC"), plant_state=port("plant_state"),
                          label_image=port("catalog_label_image")),
        rendered_image_intrinsics(CameraIntrinsics.from_camera_info(info)),
        config,
        plant=station.plant,
        camera_frame=station.plant.GetFrameByName(humanoid_model.CAMERA_FRAME, station.humanoid),
    )
    builder.ExportInput(station_system.GetInputPort("humanoid_desired_state"), "desired")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()

    # Stand still at a localization view (the board in frame): the PD holds it.
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    q_standing = plant.GetPositions(plant_context, station.humanoid)
    view = localization_viewpoints(plant, station.humanoid, q_standing, station.X_WShelf)[4]
    q_view = humanoid_model.positions_from_joint_values(
        plant, station.humanoid, view.joint_values(), q_standing
    )
    plant.SetPositions(plant_context, station.humanoid, q_view)
    diagram.GetInputPort("desired").FixValue(
        context, humanoid_desired_state(plant, station.humanoid, q_view)
    )
    Simulator(diagram, context).AdvanceTo(0.35)

    localizer_context = perception.localizer.GetMyContextFromRoot(context)
    status = perception.localizer_status.Eval(localizer_context)
    assert status.visible and status.source == "frame", status.reason
    X_WShelf = perception.X_WShelf.Eval(localizer_context)
    translation_m, angle_deg = pose_error(X_WShelf, station.X_WShelf)
    assert translation_m < 0.005 and angle_deg < 1.0
    fusion_context = perception.fusion.GetMyContextFromRoot(context)
    stats = perception.fusion_stats.Eval(fusion_context)
    # t = 0 has no sample yet (the timing model samples at the same tick), then the dwell.
    assert stats.frames_fused == 1, stats
    label_map = perception.map.Eval(fusion_context)
    # The map's clip box is the localizer's bin_H estimate (of the frame that was fused).
    bin_box_W = perception.bin_boxes_W.Eval(localizer_context)[scenario.target.bin]
    np.testing.assert_allclose(label_map.grid.X_WBox[:3, 3], bin_box_W.X_ShelfBin.translation(),
                               atol=1e-3)
    assert label_map.frames_integrated == 1
    assert perception.timing is not None and perception.velocity is not None


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="bin_Q"):
        PerceptionConfig(target_bin="bin_Q").validate()
    with pytest.raises(ValueError, match="segmenter must be one of"):
        PerceptionConfig(segmenter="ground_truth").validate()
    with pytest.raises(ValueError, match="target_label must be in"):
        PerceptionConfig(target_label=40).validate()
    with pytest.raises(ValueError, match="leave out the target label 1"):
        PerceptionConfig(target_label=1, allowed_labels=[2, 3]).validate()
    with pytest.raises(ValueError, match="gating.dwell_s"):
        PerceptionConfig(gating=LabelMapFusionConfig(dwell_s=-1.0)).validate()
