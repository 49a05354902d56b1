"""The PickingController's declutter move (DECLUTTER): a mixin of
:class:`shelfpick.systems.picking_controller.PickingController`.

When the active look-around ends without the target (:mod:`shelfpick.systems.active_look`), the
item in front of the most unobserved voxels (:func:`shelfpick.planning.declutter.find_occluder`)
is picked with the grasp machinery (its voxels' box, the other items' voxels as obstacles), lifted
inside the bin, carried sideways to free floor the map shows
(:func:`shelfpick.planning.declutter.set_down_shift`), lowered and released; the hand backs out
the way a reach planned for the set-down pose would go in, the arm returns to the standing
posture, and the look-around starts again. It never goes to the tote. Each move is recorded in
``PickMemory.declutter_moves`` (the item's label, the shift, the finger gap on it, and how it
ended: ``moved``, or ``empty_grip`` when the fingers closed on nothing); a move that cannot be
planned is recorded with why, and the pick goes on to plan the target (which then fails
``target_not_found``).
"""

import numpy as np
from pydrake.systems.framework import Context

from shelfpick.models.catalog import BACKGROUND_LABEL
from shelfpick.models.humanoid import SQUAT_JOINT
from shelfpick.perception.label_map import NO_LABEL
from shelfpick.planning.declutter import (
    find_occluder,
    set_down_shift,
    shifted_grasp,
    width_axis_W,
)
from shelfpick.planning.grip import finger_gap_m
from shelfpick.planning.pick_plan import (
    approach_waypoints,
    check_plan_path,
    plan_pick,
    planned_candidate_name,
    retract_waypoints,
    with_base_of,
)
from shelfpick.planning.reach import ReachPlanError, build_planning_model
from shelfpick.planning.reach_plan import plan_reach
from shelfpick.planning.trajectories import GripperRamp
from shelfpick.stage_timer import stage
from shelfpick.systems.active_look import map_grid_of
from shelfpick.systems.pick_memory import DeclutterPhase, PickMemory, PickMode

_MAX_TAKE_PLANS = 4


class DeclutterHandlers:
    """DECLUTTER (see the module docstring)."""

    def _declutter_wanted(self, memory: PickMemory, hidden: bool) -> bool:
        """The target not found (or only a sliver) and a move left."""
        return hidden and len(memory.declutter_moves) < self._look_around.active.max_declutter_moves

    def _start_declutter(self, context: Context, memory: PickMemory, t: float, label_map) -> bool:
        """Plans the move; True when it started (DECLUTTER), False when it cannot be planned
        (recorded)."""
        move = {"t": t}
        memory.declutter_moves = [*memory.declutter_moves, move]
        try:
            with stage("ik_planning"):
                plans, q_plan = self._plan_declutter(memory, label_map, move, t)
        except (ReachPlanError, ValueError) as error:
            move["outcome"] = "not_planned"
            move["detail"] = getattr(error, "detail", str(error))
            memory.log.append((t, f"declutter not planned: {move['detail'][:200]}"))
            return False
        q_view, _ = self._commanded_q(memory, t)
        memory.declutter_plans = plans
        memory.plan, memory.arm = plans[0], plans[0].arm
        memory.gripper = GripperRamp.hold(plans[0].grasp.finger_open_m)
        self._set_mode(memory, t, PickMode.DECLUTTER)
        memory.declutter_phase = DeclutterPhase.APPROACH
        memory.log.append((t, f"declutter: move label {move['label']} by {move['shift_m']} m"))
        memory.trajectory = self._trajectory(
            t, [q_view, *approach_waypoints(plans[0], q_plan, self._base_indices)]
        )
        return True

    def _plan_declutter(self, memory: PickMemory, label_map, move: dict, t: float):
        active = self._look_around.active
        grid = map_grid_of(label_map, self._target_label)
        labels = label_map.label_flat()
        p_WCamera = np.mean([X_WC.translation() for X_WC in memory.look_camera_poses], axis=0)
        occluder = find_occluder(
            grid, labels, p_WCamera, ignore_labels=(BACKGROUND_LABEL, self._target_label)
        )
        if occluder is None:
            raise ValueError("no item stands in front of the unseen part of the bin")
        move.update(occluder.record())
        others = (labels != NO_LABEL) & (labels != BACKGROUND_LABEL) & (labels != occluder.label)
        obstacles_W = label_map.grid.centers_W(np.flatnonzero(others))
        q_plan = with_base_of(self._commanded_q(memory, t)[0], memory.q_standing,
                              self._base_indices)
        q_plan[self._index[SQUAT_JOINT]] = 0.0  # standing tall, as the target's plan starts
        model = build_planning_model(memory.X_WShelf, self._ordered_place)
        tried: set[str] = set()
        failures = []
        # A grasp whose arm cannot carry the item to the set-down spot is dropped for the next
        # candidate (the arm on the far side may reach only so far across).
        for _ in range(_MAX_TAKE_PLANS):
            try:
                take = plan_pick(
                    occluder.points_W, occluder.points_W.mean(axis=0), memory.X_WShelf,
                    self._target_bin, self._ordered_place, q_plan, self._base_indices,
                    self._config.grasp, self._config.reach, None, obstacles_W,
                    self._config.grasp_candidates, self._config.max_ik_candidates,
                    excluded=tried,
                )
            except ReachPlanError as error:
                if not failures:
                    raise
                failures.append(f"no other grasp: {error.detail}")
                break
            name = planned_candidate_name(take)
            tried.add(name)
            # The open fingers stand beside the item along the closing axis (the tool's +y).
            closing_W = take.grasp.X_WToolGrasp.rotation().matrix()[:, 1]
            across = abs(float(closing_W @ width_axis_W(grid)))
            finger_room_m = max(0.0, take.grasp.finger_open_m - 0.5 * take.grasp.item_width_m)
            shift_m = set_down_shift(
                grid, labels, occluder.label, active.set_down_clearance_m + across * finger_room_m,
                passable_labels=(BACKGROUND_LABEL,),
            )
            if shift_m is None:
                failures.append(f"{name}: no free floor beside the item for the open hand")
                continue
            try:
                put = self._plan_set_down(model, take, grid, shift_m, q_plan)
            except ReachPlanError as error:
                failures.append(f"{name}: {error.detail}")
                continue
            move["grasp"], move["shift_m"] = name, round(shift_m, 4)
            return (take, put), q_plan
        raise ValueError("no grasp can set the item down: " + "; ".join(failures))

    def _plan_set_down(self, model, take, grid, shift_m: float, q_plan: np.ndarray):
        """The reach that would grasp the item where it is to be set down (the set-down's way
        in and out)."""
        set_down = shifted_grasp(take.grasp, grid, shift_m)
        put = plan_reach(model, q_plan, set_down, set_down.p_WToolPregrasp, self._config.reach)
        check_plan_path(model, put, q_plan, self._base_indices)
        return put

    def _handle_declutter(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        take, put = memory.declutter_plans
        config = self._config
        phase = memory.declutter_phase
        if phase == DeclutterPhase.APPROACH and t >= memory.trajectory.end_time():
            memory.declutter_phase, memory.phase_start_s = DeclutterPhase.CLOSE, t
            memory.gripper = memory.gripper.toward(t, take.grasp.finger_closed_m, config.close_s)
        elif phase == DeclutterPhase.CLOSE and t >= (
            memory.phase_start_s + config.close_s + config.grip_check_s
        ):
            gap = finger_gap_m(q, self._fingers[memory.arm])
            memory.declutter_moves[-1]["finger_gap_m"] = round(float(gap), 4)
            memory.declutter_phase, memory.phase_start_s = DeclutterPhase.MOVE, t
            q_now, _ = self._commanded_q(memory, t)
            memory.trajectory = self._trajectory(
                t, [q_now, take.q_lift, put.q_lift, put.q_grasp]
            )
        elif phase == DeclutterPhase.MOVE and t >= memory.trajectory.end_time():
            memory.declutter_phase, memory.phase_start_s = DeclutterPhase.RELEASE, t
            memory.gripper = memory.gripper.toward(t, put.grasp.finger_open_m, config.release_s)
        elif phase == DeclutterPhase.RELEASE and t >= memory.phase_start_s + config.release_s:
            memory.declutter_phase, memory.phase_start_s = DeclutterPhase.RETRACT, t
            q_now, _ = self._commanded_q(memory, t)
            q_out = retract_waypoints(put, q_now)
            q_home = with_base_of(memory.q_standing, q_out[-1], self._base_indices)
            memory.trajectory = self._trajectory(t, [*q_out, q_home, memory.q_standing])
        elif phase == DeclutterPhase.RETRACT and t >= memory.trajectory.end_time():
            # Fingers closed to nothing carried nothing: the item is where it was.
            held = memory.declutter_moves[-1]["finger_gap_m"] > config.empty_gap_m
            memory.declutter_moves[-1]["outcome"] = "moved" if held else "empty_grip"
            memory.log.append((t, "declutter move done: looking again"))
            memory.plan, memory.declutter_plans = None, None
            memory.gripper = GripperRamp.hold(take.grasp.finger_open_m)
            self._set_mode(memory, t, PickMode.LOOK_AROUND)
            self._start_active_look(context, memory, t)
