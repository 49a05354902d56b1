"""ShelfLocalizer alone with a Context, on images rendered by the humanoid's head camera.

A plant with the shelf (offset and yawed, not the identity) and the humanoid; the head camera
(640 x 480, the scenarios' camera: the strip boards' 9 mm squares need it) is rendered at each
look-around joint target for bin_K (and, for the slow test, for the paper scenarios' bins G, H, I),
at each localization view and at one view turned away from the shelf, positions set directly (no
simulation).
"""

import dataclasses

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
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.shelf import BIN_NAMES, CHECKERBOARDS, add_shelf, bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_localization import pose_error, rendered_image_intrinsics
from shelfpick.planning.look_around import localization_viewpoints, look_around_viewpoints
from shelfpick.systems.shelf_localizer import ShelfLocalizer

WIDTH, HEIGHT = 640, 480
X_WSHELF_TRUE = RigidTransform(RollPitchYaw(0.0, 0.0, np.deg2rad(4.0)), [0.03, -0.02, 0.0])
STANDING_XY_YAW = (1.15, 0.0, np.pi)
TARGET_BIN = "bin_K"
# The target bins of scenarios/paper_*.yaml and default.yaml.
PAPER_BINS = ("bin_G", "bin_H", "bin_I")


@pytest.fixture(scope="module")
def frames():
    """Rendered (view kind, viewpoint, color, depth, X_WC, boards wholly in frame) tuples."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    add_shelf(plant, X_WSHELF_TRUE)
    humanoid = humanoid_model.add_humanoid(plant)
    plant.Finalize()
    info = CameraInfo(WIDTH, HEIGHT, np.deg2rad(45.0))
    core = RenderCameraCore("vtk", info, ClippingRange(0.05, 10.0), RigidTransform())
    camera_frame = plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid)
    sensor = builder.AddSystem(
        RgbdSensor(
            plant.GetBodyFrameIdOrThrow(camera_frame.body().index()),
            camera_frame.GetFixedPoseInBodyFrame(),
            ColorRenderCamera(core),
            DepthRenderCamera(core, DepthRange(0.2, 3.0)),
        )
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    sensor_context = sensor.GetMyContextFromRoot(context)
    q_standing = humanoid_model.nominal_positions(plant, humanoid, STANDING_XY_YAW)
    # The robot only knows a nominal layout before localizing: the identity, 3 cm and 4 deg off.
    views = [("look", vp) for vp in look_around_viewpoints(
        plant, humanoid, q_standing, X_WSHELF_TRUE, TARGET_BIN)]
    views += [("loc", vp) for vp in localization_viewpoints(
        plant, humanoid, q_standing, RigidTransform())]
    # The paper scenarios' bins (rendering is cheap; only the slow test localizes these).
    for bin_name in PAPER_BINS:
        views += [(bin_name, vp) for vp in look_around_viewpoints(
            plant, humanoid, q_standing, X_WSHELF_TRUE, bin_name)]
    # Head turned far left and up: no board in the image.
    away = dataclasses.replace(views[0][1], head_pan_rad=1.0, head_tilt_rad=-0.3)
    views.append(("away", away))
    intrinsics = CameraIntrinsics.from_camera_info(info)
    rendered = []
    for kind, viewpoint in views:
        q = humanoid_model.positions_from_joint_values(
            plant, humanoid, viewpoint.joint_values(), q_standing
        )
        plant.SetPositions(plant_context, humanoid, q)
        color = sensor.color_image_output_port().Eval(sensor_context)
        depth = sensor.depth_image_32F_output_port().Eval(sensor_context)
        X_WC = RigidTransform(sensor.body_pose_in_world_output_port().Eval(sensor_context))
        in_frame = []
        for board in CHECKERBOARDS:
            points_C = X_WC.inverse().multiply(X_WSHELF_TRUE.multiply(board.corners_Shelf().T))
            uv = (intrinsics.matrix() @ points_C)[:2] / points_C[2]
            margin = 10
            if np.all(points_C[2] > 0) and np.all(
                (uv[0] > margin) & (uv[0] < WIDTH - margin)
                & (uv[1] > margin) & (uv[1] < HEIGHT - margin)
            ):
                in_frame.append(board.name)
        rendered.append((kind, viewpoint, _copy(color), _copy(depth), X_WC, tuple(in_frame)))
    return {"frames": rendered, "info": info}


def _copy(image):
    """A copy of a Drake image (the sensor's cached output changes with the next view)."""
    copy = type(image)(image.width(), image.height())
    copy.mutable_data[:] = image.data
    return copy


def _localizer_context(localizer, color, depth, X_WC):
    context = localizer.CreateDefaultContext()
    localizer.GetInputPort("color_image").FixValue(context, color)
    localizer.GetInputPort("depth_image").FixValue(context, depth)
    localizer.GetInputPort("X_WC").FixValue(context, X_WC)
    return context


def _localizer(frames, **kwargs):
    """A localizer that searches the input frame on demand (no periodic update)."""
    kwargs.setdefault("update_period_s", None)
    return ShelfLocalizer(
        rendered_image_intrinsics(CameraIntrinsics.from_camera_info(frames["info"])),
        target_bin=TARGET_BIN, **kwargs,
    )


def _view_name(kind, viewpoint):
    return f"{kind} lowered {viewpoint.lowered_m} m, pitch {viewpoint.pitch_offset_deg} deg"


@pytest.mark.parametrize(
    "kind", ["look", "loc", *(pytest.param(b, marks=pytest.mark.slow) for b in PAPER_BINS)]
)
def test_recovers_shelf_pose_within_5mm_1deg_from_every_head_view(frames, kind):
    localizer = _localizer(frames)
    views = [f for f in frames["frames"] if f[0] == kind]
    assert len(views) == 12
    failures = []
    for _, viewpoint, color, depth, X_WC, _ in views:
        context = _localizer_context(localizer, color, depth, X_WC)
        status = localizer.GetOutputPort("status").Eval(context)
        view = _view_name(kind, viewpoint)
        assert status.visible and status.source == "frame", (view, status.reason)
        assert status.reason == "pnp+depth"
        X_WShelf = localizer.GetOutputPort("X_WShelf").Eval(context)
        translation_m, angle_deg = pose_error(X_WShelf, X_WSHELF_TRUE)
        print(f"{view}: {translation_m * 1e3:.2f} mm, {angle_deg:.3f} deg from {status.boards}")
        if not (translation_m < 0.005 and angle_deg < 1.0):
            failures.append((view, translation_m, angle_deg))
        boxes = localizer.GetOutputPort("bin_boxes_W").Eval(context)
        assert sorted(boxes) == sorted(BIN_NAMES)
        true_box = bin_inner_box_W(TARGET_BIN, X_WSHELF_TRUE)
        target_box = localizer.GetOutputPort("target_bin_box_W").Eval(context)
        assert target_box.expressed_in == "world"
        assert pose_error(target_box.X_ShelfBin, true_box.X_ShelfBin)[0] < 0.006
    assert not failures, failures


def test_each_view_detects_only_boards_wholly_in_frame(frames):
    localizer = _localizer(frames)
    for kind, viewpoint, color, depth, X_WC, in_frame in frames["frames"]:
        if kind in PAPER_BINS:
            continue
        context = _localizer_context(localizer, color, depth, X_WC)
        status = localizer.GetOutputPort("status").Eval(context)
        print(f"{_view_name(kind, viewpoint)}: found {status.boards}, in frame {in_frame}")
        # Identification never names a board that is not (wholly) in the image.
        assert set(status.boards) <= set(in_frame), (kind, viewpoint)
        if kind != "away":
            assert status.boards, (kind, viewpoint)


def test_not_visible_when_no_board_is_in_frame(frames):
    (away,) = [f for f in frames["frames"] if f[0] == "away"]
    assert away[5] == ()
    localizer = _localizer(frames)
    context = _localizer_context(localizer, away[2], away[3], away[4])
    status = localizer.GetOutputPort("status").Eval(context)
    assert not status.visible and status.source == "none"
    assert "not found" in status.reason
    assert localizer.GetOutputPort("bin_boxes_W").Eval(context) == {}
    assert localizer.GetOutputPort("target_bin_box_W").Eval(context) is None


def test_holds_the_last_estimate_when_the_board_leaves_the_frame(frames):
    localizer = ShelfLocalizer(
        rendered_image_intrinsics(CameraIntrinsics.from_camera_info(frames["info"])),
        target_bin=TARGET_BIN,
        update_period_s=0.1,
    )
    seen = next(f for f in frames["frames"] if f[0] == "loc")
    unseen = next(f for f in frames["frames"] if f[0] == "away")
    context = _localizer_context(localizer, seen[2], seen[3], seen[4])
    # Before any update the outputs have nothing (they never search on demand).
    assert localizer.GetOutputPort("status").Eval(context).source == "none"
    # The periodic update at t = 0 searches the visible frame and stores its estimate.
    simulator = Simulator(localizer, context)
    simulator.AdvanceTo(0.05)
    status = localizer.GetOutputPort("status").Eval(context)
    assert status.visible and status.source == "frame" and status.boards
    # A new image from the same camera pose is not searched again (the shelf does not move).
    localizer.GetInputPort("color_image").FixValue(context, unseen[2])
    localizer.GetInputPort("depth_image").FixValue(context, unseen[3])
    simulator.AdvanceTo(0.15)
    assert localizer.GetOutputPort("status").Eval(context).source == "frame"
    # Once the camera has moved, the update at t = 0.2 searches the board-less frame.
    localizer.GetInputPort("X_WC").FixValue(context, unseen[4])
    simulator.AdvanceTo(0.25)
    status = localizer.GetOutputPort("status").Eval(context)
    assert not status.visible and status.source == "held" and status.held_time_s == 0.0
    X_WShelf = localizer.GetOutputPort("X_WShelf").Eval(context)
    assert pose_error(X_WShelf, X_WSHELF_TRUE)[0] < 0.005
    assert localizer.GetOutputPort("target_bin_box_W").Eval(context).name == TARGET_BIN


def test_bad_constructor_arguments_raise():
    info = CameraInfo(WIDTH, HEIGHT, np.deg2rad(45.0))
    with pytest.raises(ValueError, match="bin_Z"):
        ShelfLocalizer(info, target_bin="bin_Z")
    with pytest.raises(ValueError, match="update_period_s"):
        ShelfLocalizer(info, update_period_s=0.0)
    with pytest.raises(ValueError, match="intrinsics"):
        ShelfLocalizer((1, 2, 3))
