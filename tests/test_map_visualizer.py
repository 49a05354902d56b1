"""MapVisualizer: the fused voxels reach Meshcat, per map revision, and the saved recording."""

import base64
import re

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageDepth32F

from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics, SceneBox, look_at, render_boxes
from shelfpick.perception.label_map import LabelMapConfig
from shelfpick.systems.label_map_fusion import LabelMapFusion, LabelMapFusionConfig
from shelfpick.systems.map_visualizer import MapVisualizer
from shelfpick.systems.target_segment import TargetSegmentSystem

INTRINSICS = CameraIntrinsics.from_fov_y(80, 60, np.deg2rad(45.0))
CLIP_BOX = bin_inner_box_W("bin_H", RigidTransform())
TARGET = 5
OTHER = 9


def _diagram(meshcat):
    """Fusion (fed one fixed frame with a target box and a neighbor) -> target segment ->
    visualizer."""
    builder = DiagramBuilder()
    config = LabelMapFusionConfig(dwell_s=0.0, max_frames_per_still=0)
    fusion = builder.AddSystem(
        LabelMapFusion(INTRINSICS, config, LabelMapConfig(voxel_size_m=0.01), period_s=0.1)
    )
    segment = builder.AddSystem(TargetSegmentSystem(TARGET))
    builder.Connect(fusion.GetOutputPort("map"), segment.GetInputPort("map"))
    visualizer = builder.AddSystem(MapVisualizer(meshcat, TARGET, publish_period_s=0.1))
    for name in ("map", "last_frame_points_W", "map_revision"):
        builder.Connect(fusion.GetOutputPort(name), visualizer.GetInputPort(name))
    for name in ("target_points_W", "centroid_W"):
        builder.Connect(segment.GetOutputPort(name), visualizer.GetInputPort(name))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    fusion_context = fusion.GetMyContextFromRoot(context)
    p_WBin = CLIP_BOX.X_ShelfBin.translation()
    floor_z = p_WBin[2] - CLIP_BOX.size_m[2] / 2
    boxes = [
        SceneBox(RigidTransform([p_WBin[0], p_WBin[1] - 0.05, floor_z + 0.05]), (0.1, 0.08, 0.1),
                 TARGET),
        SceneBox(RigidTransform([p_WBin[0], p_WBin[1] + 0.07, floor_z + 0.04]), (0.08, 0.08, 0.08),
                 OTHER),
    ]
    X_WC = look_at(p_WBin + [0.6, 0.0, 0.15], p_WBin)
    frame = render_boxes(boxes, INTRINSICS, X_WC, true_label_probability=0.9)
    depth = ImageDepth32F(INTRINSICS.width, INTRINSICS.height)
    depth.mutable_data[:, :, 0] = frame.depth
    fusion.GetInputPort("depth_image").FixValue(fusion_context, depth)
    fusion.GetInputPort("probabilities").FixValue(fusion_context, frame.probabilities)
    fusion.GetInputPort("X_WC").FixValue(fusion_context, RigidTransform(X_WC))
    fusion.GetInputPort("V_WC").FixValue(fusion_context, np.zeros(6))
    fusion.GetInputPort("clip_box").FixValue(fusion_context, CLIP_BOX)
    return diagram, context, fusion, segment, visualizer, boxes


def test_voxels_per_revision_in_meshcat_and_in_the_saved_html():
    meshcat = Meshcat()
    diagram, context, fusion, segment, visualizer, boxes = _diagram(meshcat)
    meshcat.StartRecording(frames_per_second=10.0)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(0.35)
    fusion_context = fusion.GetMyContextFromRoot(context)
    # Fused at 0.0, 0.1, 0.2, 0.3; a publish at t sees the state before t's updates, so the
    # periodic publishes drew revisions 1..3 and a forced publish draws the newest.
    assert fusion.GetOutputPort("map_revision").Eval(fusion_context)[0] == 4
    assert visualizer.drawn_revision == 3
    diagram.ForcedPublish(context)
    assert visualizer.drawn_revision == 4
    meshcat.StopRecording()
    meshcat.PublishRecording()
    for k in range(1, 5):
        for part in ("target", "others", "last_frame"):
            assert meshcat.HasPath(f"{visualizer.revision_path(k)}/{part}"), (k, part)
    assert meshcat.HasPath(visualizer.centroid_path)
    # The centroid marker sits on the target box (seen from the front: its visible faces).
    centroid_W = segment.GetOutputPort("centroid_W").Eval(segment.GetMyContextFromRoot(context))
    target_center = boxes[0].X_WB.translation()
    assert np.all(np.abs(centroid_W - target_center) < [0.06, 0.05, 0.06])

    commands = _saved_commands(meshcat.StaticHtml())
    # The saved page holds every revision's voxel clouds (msgpack keeps strings raw) ...
    for k in range(1, 5):
        for part in ("target", "others", "last_frame"):
            assert f"/perception/map/revision_{k}/{part}".encode() in commands, (k, part)
    assert b"set_object" in commands and b"/perception/centroid" in commands
    # ... and the animation that shows one revision at a time.
    assert b"set_animation" in commands and b"visible" in commands


def _saved_commands(html: str) -> bytes:
    """The Meshcat commands embedded in a StaticHtml page (base64 msgpack blobs), concatenated."""
    blobs = re.findall(r'data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"', html)
    assert blobs, "no embedded Meshcat commands in the page"
    return b"".join(base64.b64decode(blob) for blob in blobs)


def test_nothing_is_drawn_before_a_frame_is_fused():
    meshcat = Meshcat()
    diagram, context, fusion, _, visualizer, _ = _diagram(meshcat)
    fusion.GetInputPort("clip_box").FixValue(fusion.GetMyContextFromRoot(context), None)
    Simulator(diagram, context).AdvanceTo(0.25)
    assert visualizer.drawn_revision == 0
    assert not meshcat.HasPath(visualizer.revision_path(1))
