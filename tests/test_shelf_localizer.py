"""ShelfLocalizer alone with a Context, on images rendered by the humanoid's head camera.

A plant with the shelf (offset and yawed, not the identity) and the humanoid; the head camera is
rendered at each look-around joint target for bin_K and at each localization view, positions set
directly (no simulation).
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
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.shelf import BIN_NAMES, add_shelf, bin_inner_box_W, checkerboard_corners_Shelf
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_localization import pose_error, rendered_image_intrinsics
from shelfpick.planning.look_around import localization_viewpoints, look_around_viewpoints
from shelfpick.systems.shelf_localizer import ShelfLocalizer

WIDTH, HEIGHT = 320, 240
X_WSHELF_TRUE = RigidTransform(RollPitchYaw(0.0, 0.0, np.deg2rad(4.0)), [0.03, -0.02, 0.0])
STANDING_XY_YAW = (1.15, 0.0, np.pi)
TARGET_BIN = "bin_K"


@pytest.fixture(scope="module")
def frames():
    """Rendered (view kind, viewpoint, color, depth, X_WC, whole board in frame) tuples."""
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
    intrinsics = CameraIntrinsics.from_camera_info(info)
    corners_W = X_WSHELF_TRUE.multiply(checkerboard_corners_Shelf().T)
    rendered = []
    for kind, viewpoint in views:
        q = humanoid_model.positions_from_joint_values(
            plant, humanoid, viewpoint.joint_values(), q_standing
        )
        plant.SetPositions(plant_context, humanoid, q)
        color = sensor.color_image_output_port().Eval(sensor_context)
        depth = sensor.depth_image_32F_output_port().Eval(sensor_context)
        X_WC = RigidTransform(sensor.body_pose_in_world_output_port().Eval(sensor_context))
        points_C = X_WC.inverse().multiply(corners_W)
        uv = (intrinsics.matrix() @ points_C)[:2] / points_C[2]
        margin = 10
        in_frame = bool(
            np.all((uv[0] > margin) & (uv[0] < WIDTH - margin))
            and np.all((uv[1] > margin) & (uv[1] < HEIGHT - margin))
        )
        rendered.append((kind, viewpoint, _copy(color), _copy(depth), X_WC, in_frame))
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


def test_recovers_shelf_pose_within_5mm_1deg_from_24_head_views(frames):
    localizer = ShelfLocalizer(
        rendered_image_intrinsics(CameraIntrinsics.from_camera_info(frames["info"])),
        target_bin=TARGET_BIN,
    )
    recovered = {"look": 0, "loc": 0}
    for kind, viewpoint, color, depth, X_WC, in_frame in frames["frames"]:
        context = _localizer_context(localizer, color, depth, X_WC)
        status = localizer.GetOutputPort("status").Eval(context)
        view = f"{kind} lowered {viewpoint.lowered_m} m, pitch {viewpoint.pitch_offset_deg} deg"
        if not in_frame:
            # The board is (partly) out of the image: the localizer must say so, not guess.
            assert not status.visible, view
            assert status.source == "none" and "not found" in status.reason, view
            assert localizer.GetOutputPort("bin_boxes_W").Eval(context) == {}
            assert localizer.GetOutputPort("target_bin_box_W").Eval(context) is None
            continue
        assert status.visible and status.source == "frame", (view, status.reason)
        assert status.reason == "pnp+depth"
        X_WShelf = localizer.GetOutputPort("X_WShelf").Eval(context)
        translation_m, angle_deg = pose_error(X_WShelf, X_WSHELF_TRUE)
        print(f"{view}: {translation_m * 1e3:.2f} mm, {angle_deg:.3f} deg")
        assert translation_m < 0.005 and angle_deg < 1.0, view
        boxes = localizer.GetOutputPort("bin_boxes_W").Eval(context)
        assert sorted(boxes) == sorted(BIN_NAMES)
        true_box = bin_inner_box_W(TARGET_BIN, X_WSHELF_TRUE)
        target_box = localizer.GetOutputPort("target_bin_box_W").Eval(context)
        assert target_box.expressed_in == "world"
        assert pose_error(target_box.X_ShelfBin, true_box.X_ShelfBin)[0] < 0.006
        recovered[kind] += 1
    # Every localization view sees the board; from bin_K's look-around only the 4 views that
    # pitch down the most do (the board is low on the base; the others are checked invisible).
    assert recovered == {"look": 4, "loc": 12}


def test_holds_the_last_estimate_when_the_board_leaves_the_frame(frames):
    localizer = ShelfLocalizer(
        rendered_image_intrinsics(CameraIntrinsics.from_camera_info(frames["info"])),
        target_bin=TARGET_BIN,
        update_period_s=0.1,
    )
    seen = next(f for f in frames["frames"] if f[0] == "loc")
    unseen = next(f for f in frames["frames"] if not f[5])
    context = _localizer_context(localizer, seen[2], seen[3], seen[4])
    # The periodic update at t = 0 stores the visible frame's estimate.
    Simulator(localizer, context).AdvanceTo(0.05)
    localizer.GetInputPort("color_image").FixValue(context, unseen[2])
    localizer.GetInputPort("depth_image").FixValue(context, unseen[3])
    localizer.GetInputPort("X_WC").FixValue(context, unseen[4])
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
