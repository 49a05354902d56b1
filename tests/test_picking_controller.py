"""Tests of the PickingController: its modes and failure reasons alone (fixed inputs), and one
physical pick in the station with the target's voxels fed from ground truth by the test."""

import types
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    CAMERA_FRAME,
    LEFT_FINGER_JOINTS,
    RIGHT_FINGER_JOINTS,
    add_humanoid,
    nominal_positions,
    positions_from_joint_values,
)
from shelfpick.models.scene_config import OrderedPlace, RobotStance
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.planning.active_look_config import ActiveLookConfig
from shelfpick.planning.look_around import LocalizationViewsConfig, LookAroundConfig
from shelfpick.planning.next_best_view import CONVERGED, VIEW_BUDGET
from shelfpick.planning.pick_plan import planned_candidate
from shelfpick.planning.trajectories import sample_trajectory
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import load_scenario
from shelfpick.systems.picking_controller import (
    BELIEVED_IN_BIN,
    BELIEVED_OUTSIDE,
    DROPPED,
    GRASP_FAILED,
    SHELF_NOT_FOUND,
    TARGET_NOT_FOUND,
    PickingController,
    PickingControllerConfig,
    PickMode,
)

STANCE = (1.15, 0.0, np.pi)
TARGET_LABEL = 3


def box_points(center, size, num=6):
    axes = [np.linspace(-s / 2, s / 2, num) for s in size]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + np.asarray(center)


def dumbbell_points():
    box = bin_inner_box_W("bin_I", RigidTransform())
    size = (0.075, 0.155, 0.065)
    centroid = box.X_ShelfBin.translation() + [-0.03, 0.0, -box.half_size_m[2] + size[2] / 2]
    return box_points(centroid, size), centroid


class Alone:
    """The controller alone, every input fixed by the test; with ``track`` (the default) the
    robot's joints follow their command exactly, except the fingers, which stay where the test
    puts them."""

    def __init__(self, config, points_W=None, centroid_W=None, status=None, look_around=None,
                 track=True, target_bin="bin_I", **controller_kwargs):
        plant = MultibodyPlant(0.0)
        humanoid = add_humanoid(plant)
        plant.Finalize()
        self.plant, self.humanoid = plant, humanoid
        self.controller = PickingController(
            config,
            target_bin=target_bin,
            ordered_place=OrderedPlace(),
            look_around=look_around,
            plant=plant,
            **controller_kwargs,
        )
        self.simulator = Simulator(self.controller)
        self.context = self.simulator.get_mutable_context()
        self.q = nominal_positions(plant, humanoid, STANCE)
        self.v = np.zeros_like(self.q)
        self.track = track
        self.finger_positions = {
            plant.GetJointByName(name).position_start()
            for name in (*LEFT_FINGER_JOINTS, *RIGHT_FINGER_JOINTS)
        }
        self.set_fingers("right", 0.05)
        c = self.controller

        c.GetInputPort("X_WShelf").FixValue(self.context, RigidTransform())
        c.GetInputPort("shelf_status").FixValue(self.context, status)
        c.GetInputPort("centroid_W").FixValue(
            self.context, np.full(3, np.nan) if centroid_W is None else centroid_W
        )
        c.GetInputPort("target_points_W").FixValue(
            self.context, np.zeros((0, 3)) if points_W is None else points_W
        )
        c.GetInputPort("fusion_stats").FixValue(self.context, None)

    def set_fingers(self, arm, opening_m, speed_mps=0.0):
        self.v = np.zeros_like(self.q)
        for name in {"left": LEFT_FINGER_JOINTS, "right": RIGHT_FINGER_JOINTS}[arm]:
            self.q[self.plant.GetJointByName(name).position_start()] = opening_m
            self.v[self.plant.GetJointByName(name).velocity_start()] = speed_mps
        self._fix_state()

    def _fix_state(self):
        self.controller.GetInputPort("humanoid_state").FixValue(
            self.context, np.concatenate([self.q, self.v])
        )

    def _follow_command(self):
        memory = self.controller.memory(self.context)
        if not self.track or memory.trajectory is None:
            return
        q_command, _ = sample_trajectory(memory.trajectory, self.context.get_time())
        for index in range(len(self.q)):
            if index not in self.finger_positions:
                self.q[index] = q_command[index]
        self._fix_state()

    def advance_until(self, modes, t_max):
        memory = self.controller.memory(self.context)
        while memory.mode not in modes and self.context.get_time() < t_max:
            self.simulator.AdvanceTo(self.context.get_time() + 0.05)
            self._follow_command()
            memory = self.controller.memory(self.context)
        return memory


def no_look_config(**kwargs):
    return PickingControllerConfig(localize_shelf=False, **kwargs)


def test_no_target_voxels_fails_with_target_not_found():
    alone = Alone(no_look_config())
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.FAILED, PickMode.APPROACH}, 1.0)
    assert memory.mode == PickMode.FAILED
    assert memory.failure_reason == TARGET_NOT_FOUND
    reason = alone.controller.GetOutputPort("failure_reason").Eval(alone.context)
    assert reason == TARGET_NOT_FOUND


def test_no_shelf_estimate_after_the_localization_views_is_shelf_not_found():
    config = PickingControllerConfig(
        localization_views=LocalizationViewsConfig(
            standing_heights_lowered_m=[0.1], head_pitch_offsets_deg=[-9.0, 0.0]
        ),
        capture_s=0.1,
    )
    # The localization views settle for the look-around's time too.
    alone = Alone(config, status=None, look_around=LookAroundConfig(settle_before_view_s=0.1))
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.FAILED, PickMode.LOOK_AROUND}, 10.0)
    assert memory.mode == PickMode.FAILED
    assert memory.failure_reason == SHELF_NOT_FOUND
    assert "2 localization views" in memory.failure_detail


def test_look_around_visits_every_view_and_captures_each_once():
    look = LookAroundConfig(
        standing_heights_lowered_m=[0.1, 0.0], head_pitch_offsets_deg=[0, 15],
        settle_before_view_s=0.1,
    )
    config = PickingControllerConfig(localize_shelf=False, capture_s=0.2)
    alone = Alone(config, look_around=look)
    alone.simulator.Initialize()
    captured = []
    controller, context = alone.controller, alone.context
    while controller.memory(context).mode == PickMode.LOOK_AROUND and context.get_time() < 20:
        alone.simulator.AdvanceTo(context.get_time() + 0.02)
        if controller.GetOutputPort("capturing").Eval(context)[0] == 1.0:
            view = int(controller.GetOutputPort("view_index").Eval(context)[0])
            if not captured or captured[-1] != view:
                captured.append(view)
    assert captured == [0, 1, 2, 3]
    # No voxels were fed, so the plan that follows reports it.
    memory = alone.advance_until({PickMode.FAILED}, context.get_time() + 1.0)
    assert memory.failure_reason == TARGET_NOT_FOUND
    assert controller.GetOutputPort("view_index").Eval(context)[0] == -1


def _active_alone(active, points_W=None, centroid_W=None):
    """The controller alone with an active look-around over a map of bin_I, empty but for the
    target's points when given (fixed views, for its search: 2 heights x 2 pitches)."""
    look = LookAroundConfig(mode="active", settle_before_view_s=0.1, active=active,
                            standing_heights_lowered_m=[0.1, 0.0], head_pitch_offsets_deg=[0, 15])
    box = bin_inner_box_W("bin_I", RigidTransform())
    alone = Alone(
        PickingControllerConfig(localize_shelf=False, capture_s=0.1), points_W, centroid_W,
        look_around=look, target_label=TARGET_LABEL,
        camera_intrinsics=CameraIntrinsics.from_fov_y(160, 120, np.deg2rad(45.0)),
    )
    label_map = LabelOccupancyMap(box.X_ShelfBin, box.size_m, LabelMapConfig(voxel_size_m=0.01))
    if points_W is not None:  # the target's voxels in the map too
        voxels = np.unique(label_map.grid.points_to_voxels(points_W)[0])
        delta = np.zeros((len(voxels), label_map.num_channels), np.float32)
        delta[:, label_map.channel_of(TARGET_LABEL)] = 3.0
        label_map.add_hit_log_odds(voxels, delta)
    alone.controller.GetInputPort("map").FixValue(alone.context, label_map)
    return alone


def _camera_positions(alone, views):
    context = alone.plant.CreateDefaultContext()
    positions = []
    for view in views:
        q = positions_from_joint_values(alone.plant, alone.humanoid, view.joint_values(), alone.q)
        alone.plant.SetPositions(context, alone.humanoid, q)
        frame = alone.plant.GetFrameByName(CAMERA_FRAME, alone.humanoid)
        positions.append(frame.CalcPoseInWorld(context))
    return positions


def test_active_look_around_spends_its_budget_when_the_target_is_never_seen():
    active = ActiveLookConfig(max_views=3, min_views=2, base_shifts_m=[-0.1, 0.0],
                              squat_m=[-0.1, 0.0], head_pitch_offsets_deg=[0.0, 10.0],
                              search_fixed_views=False)
    alone = _active_alone(active)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.FAILED, PickMode.APPROACH}, 30.0)
    assert memory.failure_reason == TARGET_NOT_FOUND
    assert memory.look_stop_reason == VIEW_BUDGET
    assert len(memory.views) == 3
    assert [d["views_taken"] for d in memory.look_decisions] == [0, 1, 2, 3]
    assert all(d["target_estimate_W"] is None for d in memory.look_decisions)
    # Every view is a different camera pose (a view repeated would fuse no frame).
    poses = _camera_positions(alone, memory.views)
    for i in range(len(poses)):
        for j in range(i):
            moved = np.linalg.norm(poses[i].translation() - poses[j].translation())
            turned = poses[i].rotation().matrix()[:, 2] @ poses[j].rotation().matrix()[:, 2]
            assert moved > 0.02 or turned < np.cos(np.deg2rad(4.0))


def test_active_look_around_searches_the_fixed_views_before_it_gives_up():
    active = ActiveLookConfig(max_views=2, min_views=2, base_shifts_m=[-0.1],
                              squat_m=[-0.15], head_pitch_offsets_deg=[0.0, 10.0])
    alone = _active_alone(active)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.FAILED, PickMode.APPROACH}, 60.0)
    assert memory.failure_reason == TARGET_NOT_FOUND
    searched = [d for d in memory.look_decisions if "search" in d]
    # The 4 fixed views, from the standing point, none near the two taken beside it.
    assert len(searched) == 4 and len(memory.views) == 6
    assert [d["search"]["left"] for d in searched] == [3, 2, 1, 0]
    assert all(view.base_xy_m == tuple(alone.q[:2]) for view in memory.views[2:])
    assert memory.look_stop_reason == VIEW_BUDGET


def test_active_look_around_stops_once_the_seen_target_settles():
    points, centroid = dumbbell_points()
    active = ActiveLookConfig(max_views=5, min_views=2, min_gain_fraction=1.0,
                              base_shifts_m=[0.0, 0.1], squat_m=[-0.1, 0.0],
                              head_pitch_offsets_deg=[0.0, 10.0])
    alone = _active_alone(active, points, centroid)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.PLAN_REACH, PickMode.APPROACH, PickMode.FAILED}, 30.0)
    assert memory.look_stop_reason == CONVERGED
    assert len(memory.views) == 2
    # The head aimed at the target once it was seen.
    np.testing.assert_allclose(memory.look_decisions[1]["target_estimate_W"], centroid)
    # A view beside the standing point: the plan starts back at the standing point.
    assert memory.q_standing is not None


def test_active_look_around_needs_the_label_and_the_camera():
    look = LookAroundConfig(mode="active")
    with pytest.raises(ValueError, match="target_label and the camera_intrinsics"):
        Alone(no_look_config(), look_around=look)


@pytest.fixture(scope="module")
def planned():
    """A controller that has planned the dumbbell pick (IK takes about a second)."""
    return dumbbell_points()


def test_fingers_closing_on_nothing_is_grasp_failed(planned):
    points, centroid = planned
    alone = Alone(no_look_config(), points, centroid)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 10.0)
    assert memory.mode == PickMode.GRASP, memory.failure_detail
    assert memory.arm == "right"  # bin_I is on the robot's right
    # The robot feels its fingers fully closed, on either arm the next candidate may use.
    alone.set_fingers("right", 0.001)
    alone.set_fingers("left", 0.001)
    memory = alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 30.0)
    assert memory.failure_reason == GRASP_FAILED
    assert len(memory.grasp_attempts) == 2
    assert_backs_out_of_the_bin(alone, memory)


def assert_backs_out_of_the_bin(alone, memory):
    """A pick that failed with the hand in the bin opens the fingers and backs out to where the
    reach started, so the world it leaves has the arm clear of the shelf."""
    t_failed = alone.context.get_time()
    assert any(entry == "backing out of the bin" for _, entry in memory.log)
    q_end, _ = sample_trajectory(memory.trajectory, memory.trajectory.end_time())
    fingers = alone.finger_positions
    arm = [i for i in range(len(q_end)) if i not in fingers]
    np.testing.assert_allclose(q_end[arm], memory.q_before_reach[arm], atol=1e-9)
    assert memory.trajectory.end_time() > t_failed + 0.5
    command = alone.controller.GetOutputPort("gripper_command")
    alone.simulator.AdvanceTo(memory.trajectory.end_time())
    assert alone.controller.memory(alone.context).mode == PickMode.FAILED
    assert command.Eval(alone.context)[0] == pytest.approx(memory.plan.grasp.finger_open_m)


def test_a_grasp_that_slips_on_its_retry_too_gives_way_to_the_next_candidate(planned):
    points, centroid = planned
    alone = Alone(no_look_config(), points, centroid)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 10.0)
    alone.set_fingers("right", 0.075)  # holding the 0.155 m dumbbell
    memory = alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 20.0)
    assert memory.mode == PickMode.LIFT
    assert memory.grip_gap_m == pytest.approx(0.15)
    # The command squeezes: 2 cm past each face.
    command = alone.controller.GetOutputPort("gripper_command").Eval(alone.context)[0]
    assert command == pytest.approx(memory.plan.grasp.finger_closed_m)
    alone.set_fingers("right", 0.06)  # the gap closes by 3 cm: the item slipped out
    # Retry once: the fingers open, the hand goes back down to the grasp pose and closes again.
    memory = alone.advance_until({PickMode.APPROACH, PickMode.FAILED}, 30.0)
    assert memory.mode == PickMode.APPROACH and memory.drop_retries_used == 1
    assert any("slipped: the finger gap closed from 150.0 to 120.0 mm" in entry
               for _, entry in memory.log)
    command = alone.controller.GetOutputPort("gripper_command").Eval(alone.context)[0]
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 40.0)
    opened = alone.controller.GetOutputPort("gripper_command").Eval(alone.context)[0]
    assert opened > command  # it opened again (and has just begun to close)
    memory = alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 50.0)
    assert memory.mode == PickMode.LIFT and memory.grip_gap_m == pytest.approx(0.12)
    alone.set_fingers("right", 0.04)  # slips out again: 120 -> 80 mm
    # The same grasp slipped on its retry too: the hand lets go, backs out and plans the next
    # candidate, which gets its own retry.
    memory = alone.advance_until({PickMode.GRASP, PickMode.FAILED, PickMode.DONE}, 90.0)
    assert memory.mode == PickMode.GRASP, memory.failure_detail
    first, second = memory.grasp_attempts[0]["candidate"], planned_candidate(memory.plan).name
    assert second != first
    slipped = memory.grasp_attempts[-1]["result"]
    assert "150.0 to 120.0 mm during LIFT; after 1 retry grasp(s)" in slipped
    assert "120.0 to 80.0 mm" in slipped and memory.drop_retries_used == 0
    arm = memory.arm
    alone.set_fingers(arm, 0.075)
    assert alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 100.0).mode == PickMode.LIFT
    alone.set_fingers(arm, 0.06)
    assert alone.advance_until({PickMode.APPROACH}, 110.0).drop_retries_used == 1
    alone.set_fingers(arm, 0.075)
    assert alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 120.0).mode == PickMode.LIFT
    alone.set_fingers(arm, 0.04)
    # Two candidates slipped: the default budget is spent, the pick fails as dropped.
    memory = alone.advance_until({PickMode.FAILED, PickMode.DONE}, 130.0)
    assert memory.failure_reason == DROPPED
    assert "150.0 to 120.0 mm during LIFT; after 1 retry grasp(s)" in memory.failure_detail
    assert {a["candidate"] for a in memory.grasp_attempts} == {first, second}
    # It slipped while lifting, over its bin: the robot believes it fell back in.
    assert memory.believed_target_at() == BELIEVED_IN_BIN


def test_slipped_item_not_found_by_the_retry_is_dropped_not_grasp_failed(planned):
    points, centroid = planned
    alone = Alone(no_look_config(), points, centroid)
    alone.simulator.Initialize()
    alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 10.0)
    alone.set_fingers("right", 0.075)
    assert alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 20.0).mode == PickMode.LIFT
    alone.set_fingers("right", 0.06)
    assert alone.advance_until({PickMode.APPROACH}, 30.0).mode == PickMode.APPROACH
    alone.set_fingers("right", 0.001)  # the item fell away: the retry closes on nothing
    memory = alone.advance_until({PickMode.FAILED, PickMode.LIFT}, 50.0)
    assert memory.failure_reason == DROPPED
    assert "after 1 retry grasp(s) the fingers closed to a 2.0 mm gap" in memory.failure_detail
    assert_backs_out_of_the_bin(alone, memory)


def test_a_slip_on_the_way_to_the_tote_is_dropped_without_a_retry(planned):
    points, centroid = planned
    alone = Alone(no_look_config(), points, centroid)  # one retry allowed
    alone.simulator.Initialize()
    alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 10.0)
    alone.set_fingers("right", 0.075)
    assert alone.advance_until({PickMode.PLACE, PickMode.FAILED}, 30.0).mode == PickMode.PLACE
    alone.set_fingers("right", 0.05)  # the gap closes by 5 cm over the way to the tote
    memory = alone.advance_until({PickMode.FAILED, PickMode.APPROACH, PickMode.DONE}, 40.0)
    assert memory.failure_reason == DROPPED and memory.drop_retries_used == 0
    assert memory.failure_detail == "the finger gap closed from 150.0 to 100.0 mm during PLACE"
    assert memory.believed_target_at() == BELIEVED_OUTSIDE


def test_a_grip_that_settles_by_a_centimeter_is_no_slip(planned):
    points, centroid = planned
    alone = Alone(no_look_config(), points, centroid)
    alone.simulator.Initialize()
    alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 10.0)
    alone.set_fingers("right", 0.075)
    alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 20.0)
    alone.set_fingers("right", 0.0685)  # 150 -> 137 mm: a compliant item settling in the grip
    memory = alone.advance_until({PickMode.PLACE, PickMode.FAILED, PickMode.APPROACH}, 30.0)
    assert memory.mode == PickMode.PLACE and memory.drop_retries_used == 0


def test_without_retries_or_other_candidates_a_slip_is_dropped_at_once(planned):
    points, centroid = planned
    alone = Alone(no_look_config(drop_retries=0, max_grasp_attempts=1), points, centroid)
    alone.simulator.Initialize()
    alone.advance_until({PickMode.GRASP, PickMode.FAILED}, 10.0)
    alone.set_fingers("right", 0.075)
    alone.advance_until({PickMode.LIFT, PickMode.FAILED}, 20.0)
    alone.set_fingers("right", 0.06)
    memory = alone.advance_until({PickMode.FAILED, PickMode.APPROACH}, 30.0)
    assert memory.failure_reason == DROPPED
    assert memory.failure_detail == "the finger gap closed from 150.0 to 120.0 mm during LIFT"
    assert_backs_out_of_the_bin(alone, memory)
    with pytest.raises(ValueError, match="drop_retries"):
        PickingControllerConfig(drop_retries=-1).validate()


@pytest.mark.slow
def test_physical_pick_of_the_dumbbell_with_ground_truth_voxels():
    """The station's physics: contact and friction only. The TEST feeds the true voxels."""
    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "paper_dumbbell.yaml")
    scenario.camera.width, scenario.camera.height = 32, 24
    station = make_station(scenario)
    builder = DiagramBuilder()
    station_system = builder.AddSystem(station.diagram)
    place = scenario.ordered_place
    controller = builder.AddSystem(
        PickingController(
            no_look_config(), target_bin="bin_I", ordered_place=place, look_around=None
        )
    )
    builder.Connect(
        station_system.GetOutputPort("humanoid_state"), controller.GetInputPort("humanoid_state")
    )
    builder.Connect(
        controller.GetOutputPort("humanoid_desired_state"),
        station_system.GetInputPort("humanoid_desired_state"),
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    controller_context = controller.GetMyContextFromRoot(context)
    points, centroid = dumbbell_points()
    controller.GetInputPort("X_WShelf").FixValue(controller_context, RigidTransform())
    controller.GetInputPort("shelf_status").FixValue(controller_context, None)
    controller.GetInputPort("centroid_W").FixValue(controller_context, centroid)
    controller.GetInputPort("target_points_W").FixValue(controller_context, points)
    controller.GetInputPort("fusion_stats").FixValue(controller_context, None)
    simulator.Initialize()
    while controller.memory(controller_context).mode not in (PickMode.DONE, PickMode.FAILED):
        simulator.AdvanceTo(context.get_time() + 0.5)
        assert context.get_time() < 40
    memory = controller.memory(controller_context)
    assert memory.mode == PickMode.DONE, memory.failure_detail
    simulator.AdvanceTo(context.get_time() + 1.0)
    plant_context = station.plant_context(context)
    p = station.plant.EvalBodyPoseInWorld(
        plant_context,
        station.item_body(station.item_instance_name(scenario.target.item, scenario.target.bin)),
    ).translation()
    inner_half = np.array(place.size_m[:2]) / 2 - place.wall_thickness_m
    assert np.all(np.abs(p[:2] - np.array(place.p_WToteBottom_m[:2])) < inner_half)
    assert place.p_WToteBottom_m[2] < p[2] < place.p_WToteBottom_m[2] + place.size_m[2]


def one_localization_view_config():
    """Localizes from one view, captured briefly."""
    return PickingControllerConfig(
        localization_views=LocalizationViewsConfig(
            standing_heights_lowered_m=[0.1], head_pitch_offsets_deg=[-9.0]
        ),
        capture_s=0.1,
    )


def test_a_localized_shelf_is_latched_and_gives_the_clip_box():
    config = one_localization_view_config()
    status = types.SimpleNamespace(source="frame")
    alone = Alone(config, status=status, look_around=LookAroundConfig(settle_before_view_s=0.1))
    controller, context = alone.controller, alone.context
    assert controller.GetOutputPort("clip_box").Eval(context) is None  # before localization
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.LOOK_AROUND, PickMode.FAILED}, 10.0)
    assert memory.mode == PickMode.LOOK_AROUND
    assert [entry for _, entry in memory.log] == ["shelf localized in view 0", "LOOK_AROUND"]
    box = controller.GetOutputPort("clip_box").Eval(context)
    expected = bin_inner_box_W("bin_I", RigidTransform())
    np.testing.assert_array_equal(box.half_size_m, expected.half_size_m)
    assert memory.X_WShelf.IsExactlyEqualTo(RigidTransform())


def test_the_task_is_checked_when_the_controller_is_made():
    config = no_look_config()
    with pytest.raises(ValueError, match=r"target_bin must be one of bin_A, .*got 'bin_M'"):
        PickingController(
            config, target_bin="bin_M", ordered_place=OrderedPlace(), look_around=None
        )
    with pytest.raises(ValueError, match=r"look_around.settle_before_view_s .* got -1.0"):
        PickingController(
            config,
            target_bin="bin_I",
            ordered_place=OrderedPlace(),
            look_around=LookAroundConfig(settle_before_view_s=-1.0),
        )
    with pytest.raises(ValueError, match=r"ordered_place.size_m must have 3 numbers"):
        PickingController(
            config,
            target_bin="bin_I",
            ordered_place=OrderedPlace(size_m=[0.3, 0.4]),
            look_around=None,
        )


def test_config_errors_name_the_nested_field_and_value():
    with pytest.raises(ValueError, match=r"PickingControllerConfig.capture_s must be >= 0, got -1"):
        PickingControllerConfig(capture_s=-1).validate()
    with pytest.raises(ValueError, match=r"controller.speed_fraction must be <= 1, got 1.5"):
        PickingControllerConfig(speed_fraction=1.5).validate("controller")
    with pytest.raises(ValueError, match=r"place_check_max_other_fraction must be <= 1, got 2"):
        PickingControllerConfig(place_check_max_other_fraction=2).validate()
    bad_grasp = PickingControllerConfig()
    bad_grasp.grasp.squeeze_m = -0.01
    with pytest.raises(ValueError, match=r"PickingControllerConfig.grasp.squeeze_m .* -0.01"):
        bad_grasp.validate()
    bad_views = PickingControllerConfig(
        localization_views=LocalizationViewsConfig(head_pitch_offsets_deg=[])
    )
    with pytest.raises(ValueError, match=r"localization_views.head_pitch_offsets_deg must not"):
        bad_views.validate()


def map_with_an_item_on_the_dumbbell():
    """The dumbbell's points and centroid, and a map where item 9 lies on it."""
    points, centroid = dumbbell_points()
    box = bin_inner_box_W("bin_I", RigidTransform())
    label_map = LabelOccupancyMap(box.X_ShelfBin, box.size_m, LabelMapConfig(voxel_size_m=0.01))
    label_map.add_miss(np.arange(int(np.prod(label_map.grid.shape))))  # all seen, all free
    on_top = 9
    resting = box_points(centroid + [0.0, 0.03, 0.065 / 2 + 0.02], (0.06, 0.06, 0.04), num=13)
    # The map's voxels, dense (each item one connected piece).
    dense = box_points(centroid, (0.075, 0.155, 0.065), num=32)
    for label, item_points in ((TARGET_LABEL, dense), (on_top, resting)):
        voxels = np.unique(label_map.grid.points_to_voxels(item_points)[0])
        delta = np.zeros((len(voxels), label_map.num_channels), np.float32)
        delta[:, label_map.channel_of(label)] = 6.0
        label_map.add_hit_log_odds(voxels, delta)
    return points, centroid, label_map, on_top


def test_an_item_lying_on_the_target_is_noted_for_the_place_check_when_not_moved():
    points, centroid, label_map, on_top = map_with_an_item_on_the_dumbbell()
    alone = Alone(no_look_config(), points, centroid, target_label=TARGET_LABEL)  # no moves
    alone.controller.GetInputPort("map").FixValue(alone.context, label_map)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.DECLUTTER, PickMode.APPROACH, PickMode.FAILED}, 5.0)
    assert memory.mode == PickMode.APPROACH and not memory.declutter_moves
    assert memory.resting_on_target["label"] == on_top
    assert memory.resting_on_target["contact_columns"] >= 6


def test_an_item_lying_on_the_target_is_moved_off_it_before_the_target_is_planned():
    points, centroid, label_map, on_top = map_with_an_item_on_the_dumbbell()
    top_z = centroid[2] + 0.065 / 2
    config = no_look_config()
    config.unstack.max_moves = 1
    alone = Alone(config, points, centroid, target_label=TARGET_LABEL)
    alone.controller.GetInputPort("map").FixValue(alone.context, label_map)
    alone.simulator.Initialize()
    memory = alone.advance_until({PickMode.DECLUTTER, PickMode.APPROACH, PickMode.FAILED}, 5.0)
    assert memory.mode == PickMode.DECLUTTER, memory.declutter_moves
    (move,) = memory.declutter_moves
    assert move["why"] == "resting_on_target" and move["label"] == on_top
    take, put = memory.declutter_plans
    # Set down on the floor off the dumbbell: moved clear of its footprint, at the same height.
    offset_W = np.asarray(move["offset_W_m"])
    assert offset_W[2] == pytest.approx(0.0, abs=1e-9)
    p_put = put.grasp.X_WToolGrasp.translation()
    assert abs(p_put[0] - centroid[0]) > 0.075 / 2 or abs(p_put[1] - centroid[1]) > 0.155 / 2
    assert take.grasp.X_WToolGrasp.translation()[2] > top_z
    # Once moved, the robot looks again (no look-around here: straight to the plan) and plans
    # the target, without a second move.
    memory = alone.advance_until({PickMode.APPROACH, PickMode.FAILED}, 60.0)
    assert len(memory.declutter_moves) == 1 and memory.declutter_moves[0]["outcome"] in (
        "moved", "empty_grip")


def test_a_pick_that_starts_away_from_its_stance_walks_back_to_it_first():
    config = one_localization_view_config()
    status = types.SimpleNamespace(source="frame")
    stance = RobotStance(base_x_m=STANCE[0], base_y_m=STANCE[1], base_yaw_deg=180.0)
    look_around = LookAroundConfig(settle_before_view_s=0.1)
    alone = Alone(config, status=status, look_around=look_around, stance=stance)
    base = [alone.plant.GetJointByName(name).position_start() for name in BASE_JOINTS]
    # Where a work order's earlier pick left it: stepped back from the tote and facing it.
    alone.q[base] = [1.5, -0.3, np.pi / 2]
    alone._fix_state()
    alone.simulator.Initialize()
    memory = alone.controller.memory(alone.context)
    np.testing.assert_allclose(memory.walked_to_stance_from, [1.5, -0.3, np.pi / 2], atol=1e-4)
    q_view = memory.trajectory.value(memory.trajectory.end_time()).ravel()
    np.testing.assert_allclose(q_view[base], STANCE, atol=1e-9)
    memory = alone.advance_until({PickMode.LOOK_AROUND, PickMode.FAILED}, 30.0)
    assert memory.mode == PickMode.LOOK_AROUND
    np.testing.assert_allclose(alone.q[base], STANCE, atol=1e-6)
    # A pick that starts at its stance (the first of an order) does not walk.
    home = Alone(config, status=status, look_around=look_around, stance=stance)
    home.simulator.Initialize()
    assert home.controller.memory(home.context).walked_to_stance_from is None
