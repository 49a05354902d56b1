"""Measured: the velocity gate keeps the RGB/depth timing offset out of the label map.

A kinematic diagram (no dynamics): a trajectory of the humanoid's joints drives the scene's
geometry and the head RGB-D camera; the sensor timing model pairs each color frame with the
depth of one frame earlier (30 Hz). The head looks into bin_H (a tissue box among three
neighbors) from three still viewpoints joined by quick head motions (about 1 rad/s).
Probabilities are the ground-truth labels made soft (0.9 on the true label), so the comparison
does not depend on the network. Two fusions (40-label maps, 5 mm) see the same frames: one gated by
the camera velocity from the plant's kinematics, one that fuses every frame.

Measured (160x120, see the printout): the target's solid segment (``target_segment_mask`` with
the solid completion, as the pipeline reports it) has a box IU more than twice as high with the
gate as without it. Without the gate a third of the target's voxels lie more than 1 cm outside
its true box, neighbors' labels land inside it and the centroid is worse; with the gate there are
none and the map is bit-identical to a synchronized sensor's. The paper's surface-only box IU,
however, is HIGHER without the gate: the still views give a one-voxel shell that fills little of
the box (and the top layer's voxel centers sit just above the top face), while the smear along the
viewing rays puts voxels inside the box. The test prints and checks both.
"""

import numpy as np
import pytest
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from pydrake.systems.sensors import CameraInfo, RgbdSensor
from pydrake.trajectories import PiecewisePolynomial

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.catalog import item_by_name
from shelfpick.models.items import ITEM_BODY_NAME, add_item, item_half_extents_m
from shelfpick.models.render_labels import assign_render_labels
from shelfpick.models.shelf import add_shelf, bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_localization import rendered_image_intrinsics
from shelfpick.perception.label_map import LabelMapConfig
from shelfpick.perception.metrics3d import voxel_counts, voxels_in_oriented_box
from shelfpick.perception.target_segment import target_segment_mask
from shelfpick.planning.look_around import LookAroundConfig, look_around_viewpoints
from shelfpick.systems.camera_kinematics import CameraKinematics
from shelfpick.systems.camera_timing import CameraTimingConfig, RgbdTimingModel
from shelfpick.systems.fcn_segmenter import OracleSegmenter
from shelfpick.systems.label_map_fusion import LabelMapFusion, LabelMapFusionConfig
from shelfpick.systems.station import CatalogLabelImage

TARGET_ITEM = "kleenex_tissue_box"
TARGET_BIN = "bin_H"
X_WSHELF = RigidTransform(RollPitchYaw(0.0, 0.0, np.deg2rad(3.0)), [0.02, -0.01, 0.0])
STILL_S = 0.5
MOVE_S = 0.3
PAN_OFFSETS_RAD = (0.15, -0.15, 0.15)
# Neighbors on the floor around the target: (item, (x, y) in the bin frame, yaw deg).
NEIGHBORS = (
    ("crayola_24_ct", (0.02, 0.10), 0.0),
    ("expo_dry_erase_board_eraser", (0.11, -0.04), 90.0),
    ("dove_beauty_bar", (-0.12, -0.04), 80.0),
)


def _build(map_config, target_label, gated_config, ungated_config, move_s=MOVE_S,
           pan_offsets_rad=PAN_OFFSETS_RAD, target_item=TARGET_ITEM, neighbors=(), lag_frames=1):
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    plant = MultibodyPlant(0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    humanoid, X_WItem, half = _add_scene(plant, scene_graph, target_item, neighbors)
    trajectory = _look_around_trajectory(plant, humanoid, move_s, pan_offsets_rad)
    source = builder.AddSystem(TrajectorySource(trajectory, output_derivative_order=1))
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant, input_multibody_state=True))
    builder.Connect(source.get_output_port(), to_pose.get_input_port())
    builder.Connect(
        to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id())
    )
    camera_frame = plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid)
    timing, probabilities, intrinsics = _add_camera(
        builder, scene_graph, plant, camera_frame, lag_frames
    )
    velocity = builder.AddSystem(CameraKinematics(plant, camera_frame))
    builder.Connect(source.get_output_port(), velocity.GetInputPort("state"))
    fusions = []
    for config in (gated_config, ungated_config):
        fusion = builder.AddSystem(
            LabelMapFusion(intrinsics, config, map_config, target_label=target_label)
        )
        builder.Connect(timing.GetOutputPort("depth_image"), fusion.GetInputPort("depth_image"))
        builder.Connect(probabilities.get_output_port(), fusion.GetInputPort("probabilities"))
        builder.Connect(timing.GetOutputPort("X_WC"), fusion.GetInputPort("X_WC"))
        builder.Connect(velocity.GetOutputPort("V_WC"), fusion.GetInputPort("V_WC"))
        fusions.append(fusion)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    bin_box = bin_inner_box_W(TARGET_BIN, X_WSHELF)
    for fusion in fusions:
        fusion.GetInputPort("clip_box").FixValue(fusion.GetMyContextFromRoot(context), bin_box)
    end_time = trajectory.end_time() + 0.01
    return diagram, context, fusions, X_WItem, 2 * half, end_time


def _add_scene(plant, scene_graph, target_item, neighbors):
    """Shelf, humanoid, the target and its neighbors welded in the bin; finalizes the plant."""
    shelf = add_shelf(plant, X_WSHELF)
    humanoid = humanoid_model.add_humanoid(plant)
    item = add_item(plant, target_item)
    bin_box = bin_inner_box_W(TARGET_BIN, X_WSHELF)
    half = item_half_extents_m(target_item)
    # Lying flat on the floor, turned 20 deg, a little left of the bin's center.
    p_BinItem = [0.02, -0.04, -bin_box.size_m[2] / 2 + half[2] + 1e-3]
    X_WItem = bin_box.X_ShelfBin @ RigidTransform(RollPitchYaw(0, 0, np.deg2rad(20)), p_BinItem)
    plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(ITEM_BODY_NAME, item).body_frame(),
                     X_WItem)
    item_labels = {item: item_by_name(target_item).label}
    for name, p_BinOther, yaw_deg in neighbors:
        other = add_item(plant, name)
        p = [p_BinOther[0], p_BinOther[1], -bin_box.size_m[2] / 2 + item_half_extents_m(name)[2]
             + 1e-3]
        plant.WeldFrames(
            plant.world_frame(), plant.GetBodyByName(ITEM_BODY_NAME, other).body_frame(),
            bin_box.X_ShelfBin @ RigidTransform(RollPitchYaw(0, 0, np.deg2rad(yaw_deg)), p),
        )
        item_labels[other] = item_by_name(name).label
    plant.Finalize()
    assign_render_labels(plant, scene_graph, item_labels,
                         robot_instances=(humanoid,), shelf_instances=(shelf,))
    return humanoid, X_WItem, half


def _look_around_trajectory(plant, humanoid, move_s, pan_offsets_rad):
    """Three look-around views (one height) joined by quick head motions."""
    q_standing = humanoid_model.nominal_positions(plant, humanoid, (1.15, 0.0, np.pi))
    views = look_around_viewpoints(
        plant, humanoid, q_standing, X_WSHELF, TARGET_BIN,
        LookAroundConfig(standing_heights_lowered_m=[0.05], head_pitch_offsets_deg=[-12, 0, 12]),
    )
    postures = []
    for view, pan_offset in zip(views, pan_offsets_rad, strict=True):
        values = view.joint_values()
        values[humanoid_model.HEAD_JOINTS[0]] += pan_offset
        q = humanoid_model.positions_from_joint_values(plant, humanoid, values, q_standing)
        q_full = plant.GetDefaultPositions()
        plant.SetPositionsInArray(humanoid, q, q_full)
        postures.append(q_full)
    times, knots = [], []
    for index, q_full in enumerate(postures):
        start = index * (STILL_S + move_s)
        times += [start, start + STILL_S]
        knots += [q_full, q_full]
    return PiecewisePolynomial.CubicShapePreserving(times, np.array(knots).T, True)


def _add_camera(builder, scene_graph, plant, camera_frame, lag_frames):
    """The head RGB-D sensor, its timing model and the oracle segmenter."""
    info = CameraInfo(160, 120, np.deg2rad(45.0))
    core = RenderCameraCore("vtk", info, ClippingRange(0.05, 10.0), RigidTransform())
    sensor = builder.AddSystem(RgbdSensor(
        plant.GetBodyFrameIdOrThrow(camera_frame.body().index()),
        camera_frame.GetFixedPoseInBodyFrame(),
        ColorRenderCamera(core), DepthRenderCamera(core, DepthRange(0.2, 3.0)),
    ))
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    timing = builder.AddSystem(
        RgbdTimingModel(CameraTimingConfig(lag_frames=lag_frames), with_label_image=True)
    )
    catalog_labels = builder.AddSystem(CatalogLabelImage())
    builder.Connect(sensor.label_image_output_port(), catalog_labels.get_input_port())
    builder.Connect(sensor.color_image_output_port(), timing.GetInputPort("color_image"))
    builder.Connect(sensor.depth_image_32F_output_port(), timing.GetInputPort("depth_image"))
    builder.Connect(sensor.body_pose_in_world_output_port(), timing.GetInputPort("X_WC"))
    builder.Connect(catalog_labels.get_output_port(), timing.GetInputPort("label_image"))
    probabilities = builder.AddSystem(OracleSegmenter(true_label_probability=0.9))
    builder.Connect(timing.GetOutputPort("label_image"), probabilities.get_input_port())
    intrinsics = rendered_image_intrinsics(CameraIntrinsics.from_camera_info(info))
    return timing, probabilities, intrinsics


def _measure(label_map, target, X_WItem, size_m):
    truth = voxels_in_oriented_box(label_map, X_WItem, size_m)
    counts = voxel_counts(label_map, label_map.occupied_mask(target), truth)
    solid = target_segment_mask(label_map, target, solid_completion=True)
    solid_counts = voxel_counts(label_map, solid, truth)
    points_W = label_map.occupied_points_W(target)
    p_ItemPoints = X_WItem.inverse().multiply(points_W.T).T
    # Farther than 1 cm outside the true box: smear, not voxel quantization.
    outliers = int(np.sum(np.any(np.abs(p_ItemPoints) > size_m / 2 + 0.01, axis=1)))
    labels = label_map.label_grid()
    others_in_box = int(np.sum(truth & (labels >= 0) & (labels != target)))
    return {
        "box_iu": counts.iou,
        "solid_box_iu": solid_counts.iou,
        "voxels": len(points_W),
        "outliers": outliers,
        "centroid_error_m": float(np.linalg.norm(points_W.mean(axis=0) - X_WItem.translation())),
        "other_labels_in_box": others_in_box,
    }


def _run(lag_frames):
    target = item_by_name(TARGET_ITEM).label
    map_config = LabelMapConfig(voxel_size_m=0.005)
    common = dict(max_speed_m_per_s=0.01, max_angular_speed_rad_per_s=0.02, dwell_s=0.2)
    diagram, context, fusions, X_WItem, size_m, end_time = _build(
        map_config, target,
        LabelMapFusionConfig(**common), LabelMapFusionConfig(**common, gate_enabled=False),
        lag_frames=lag_frames, neighbors=NEIGHBORS,
    )
    Simulator(diagram, context).AdvanceTo(end_time)
    results = {}
    for name, fusion in zip(("gated", "ungated"), fusions, strict=True):
        fusion_context = fusion.GetMyContextFromRoot(context)
        label_map = fusion.GetOutputPort("map").Eval(fusion_context)
        results[name] = _measure(label_map, target, X_WItem, size_m)
        results[name]["stats"] = fusion.GetOutputPort("fusion_stats").Eval(fusion_context)
        results[name]["map"] = label_map
    return results, end_time


def test_gate_keeps_the_timing_offset_out_of_the_map():
    results, end_time = _run(lag_frames=1)
    for name in ("gated", "ungated"):
        r = results[name]
        print(f"{name} (depth 1 frame older than color): target solid box IU "
              f"{r['solid_box_iu']:.3f}, surface-only box IU {r['box_iu']:.3f}, "
              f"{r['voxels']} target voxels, {r['outliers']} > 1 cm outside the true box, "
              f"centroid error {r['centroid_error_m'] * 1e3:.1f} mm, "
              f"{r['other_labels_in_box']} other-label voxels inside the target box, "
              f"fused {r['stats'].frames_fused}, skipped {r['stats'].frames_skipped}")
    gated, ungated = results["gated"], results["ungated"]
    # The measured comparison: the target's box IU (of its solid segment) is higher with the gate.
    assert gated["solid_box_iu"] > 0.4
    assert gated["solid_box_iu"] > 1.5 * ungated["solid_box_iu"]
    # One frame per still viewpoint; every motion frame is refused as moving.
    assert gated["stats"].frames_fused == 3
    # Two 0.3 s motions at 30 Hz: 18 frames, all but the slowest ends above the thresholds.
    assert gated["stats"].frames_skipped["moving"] >= 14
    assert ungated["stats"].frames_fused == pytest.approx(end_time * 30, abs=2)
    # Without the gate, labels land on points of another instant: target voxels far outside the
    # target, neighbors' labels inside it, a worse centroid. With it, none of that.
    assert gated["outliers"] == 0 and ungated["outliers"] > 0.1 * ungated["voxels"]
    assert gated["other_labels_in_box"] == 0 < ungated["other_labels_in_box"]
    assert gated["centroid_error_m"] < ungated["centroid_error_m"]
    # The surface-only box IU is NOT higher with the gate: a one-voxel shell fills little of a
    # box, and the smear along the view rays puts many voxels inside it (module docstring).
    assert ungated["box_iu"] > gated["box_iu"]

    # The gated map does not depend on the offset at all: identical to a synchronized sensor's.
    synchronized, _ = _run(lag_frames=0)
    np.testing.assert_array_equal(synchronized["gated"]["map"].log_odds, gated["map"].log_odds)
    print(f"synchronized sensor, ungated: box IU {synchronized['ungated']['box_iu']:.3f}, "
          f"{synchronized['ungated']['outliers']} outliers")
    assert synchronized["ungated"]["outliers"] == 0
