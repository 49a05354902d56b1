"""The PickingController's declutter move (DECLUTTER): a mixin of
:class:`shelfpick.systems.picking_controller.PickingController`.

When the active look-around ends without the target (:mod:`shelfpick.systems.active_look`), the
item in front of the most unobserved voxels (:func:`shelfpick.planning.declutter.find_occluder`)
is picked with the grasp machinery (its voxels' box, the other items' voxels as obstacles), lifted
inside the bin, carried sideways to free floor the map shows
(:func:`shelfpick.planning.declutter.set_down_shift`), lowered and released; the hand backs out
the way a reach planned for the set-down pose would go in, the arm returns to the standing
posture, and the look-around starts again. It never goes to the tote. Each move is recorded in
``PickMemory.declutter_moves`` (why it moved, the item's label, the shift, the finger gap on it,
and how it ended: ``moved``, or ``empty_grip`` when the fingers closed on nothing); a move that
cannot be planned is recorded with why, and the pick goes on to plan the target (which then fails
``target_not_found``).

The same move unstacks: before the target is planned, an item lying on it
(:func:`shelfpick.planning.unstack.find_resting_item`) would ride along and fall off the shelf,
so it is set down first on free floor anywhere in the bin
(:func:`shelfpick.planning.unstack.set_down_offset_Box`), within ``unstack.max_moves``; then the
robot looks around again (the fixed views, or the active look-around) and plans the target.
"""

import numpy as np
from pydrake.systems.framework import Context

from shelfpick.models.catalog import BACKGROUND_LABEL
from shelfpick.perception.label_map import NO_LABEL
from shelfpick.planning.declutter import (
    find_occluder,
    offset_grasp,
    set_down_shift,
    width_axis_W,
)
from shelfpick.planning.grip import finger_gap_m
from shelfpick.planning.pick_plan import (
    approach_waypoints,
    check_plan_path,
    plan_pick,
    planned_candidate_name,
)
from shelfpick.planning.reach import ReachPlanError, build_planning_model
from shelfpick.planning.reach_plan import plan_reach
from shelfpick.planning.trajectories import GripperRamp
from shelfpick.planning.unstack import RestingItem, find_resting_item, set_down_offset_Box
from shelfpick.stage_timer import stage
from shelfpick.systems.active_look import map_grid_of
from shelfpick.systems.pick_memory import DeclutterPhase, PickMemory, PickMode

_MAX_TAKE_PLANS = 4
OCCLUDER = "occluder"
RESTING_ON_TARGET = "resting_on_target"


class DeclutterHandlers:
    """DECLUTTER (see the module docstring)."""

    def _declutter_wanted(self, memory: PickMemory, hidden: bool) -> bool:
        """The target not found (or only a sliver) and a move left."""
        moves = sum(move["why"] == OCCLUDER for move in memory.declutter_moves)
        return hidden and moves < self._look_around.active.max_declutter_moves

    def _start_unstack(self, context: Context, memory: PickMemory, t: float) -> bool:
        """Before the target is planned: notes an item lying on it (``resting_on_target``, which
        the place check looks for in the tote) and moves it, within ``unstack.max_moves``; True
        when the move started."""
        unstack = self._config.unstack
        label_map = self._map_port.Eval(context) if self._map_port.HasValue(context) else None
        if label_map is None:
            return False
        target_box, _ = self._target_box(context)
        with stage("ik_planning"):
            resting = find_resting_item(
                map_grid_of(label_map, self._target_label), label_map.label_flat(),
                self._target_label, target_box, ignore_labels=(BACKGROUND_LABEL,), config=unstack,
            )
        memory.resting_on_target = None if resting is None else resting.record()
        moves = sum(move["why"] == RESTING_ON_TARGET for move in memory.declutter_moves)
        if resting is None or moves >= unstack.max_moves:
            return False
        if memory.q_standing is None:
            # The fixed look-around ends at its last view: the move starts and ends there.
            memory.q_standing = np.array(self._commanded_q(memory, t)[0])
        return self._start_declutter(context, memory, t, label_map, resting)

    def _start_declutter(
        self, context: Context, memory: PickMemory, t: float, label_map,
        resting: RestingItem | None = None,
    ) -> bool:
        """Plans the move of the occluder (or of ``resting``, the item on the target); True when
        it started (DECLUTTER), False when it cannot be planned (recorded)."""
        move = {"t": t, "why": OCCLUDER if resting is None else RESTING_ON_TARGET}
        memory.declutter_moves = [*memory.declutter_moves, move]
        try:
            with stage("ik_planning"):
                plans, q_plan = self._plan_declutter(memory, label_map, move, t, resting)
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
        memory.log.append((t, f"declutter ({move['why']}): move label {move['label']} by "
                              f"{move['offset_W_m']} m"))
        memory.trajectory = self._trajectory(
            t, [q_view, *approach_waypoints(plans[0], q_plan, self._base_indices)]
        )
        return True

    def _plan_declutter(self, memory: PickMemory, label_map, move: dict, t: float,
                        resting: RestingItem | None):
        grid = map_grid_of(label_map, self._target_label)
        labels = label_map.label_flat()
        occluder = resting
        if occluder is None:
            p_WCamera = np.mean([X_WC.translation() for X_WC in memory.look_camera_poses], axis=0)
            occluder = find_occluder(
                grid, labels, p_WCamera, ignore_labels=(BACKGROUND_LABEL, self._target_label)
            )
        if occluder is None:
            raise ValueError("no item stands in front of the unseen part of the bin")
        move.update(occluder.record())
        others = (labels != NO_LABEL) & (labels != BACKGROUND_LABEL) & (labels != occluder.label)
        obstacles_W = label_map.grid.centers_W(np.flatnonzero(others))
        q_plan = self._at_standing_point(memory, self._commanded_q(memory, t)[0])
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
            offset_W = self._set_down_offset_W(grid, labels, occluder.label, take, resting)
            if offset_W is None:
                failures.append(f"{name}: no free floor beside the item for the open hand")
                continue
            try:
                put = self._plan_set_down(model, take, offset_W, q_plan)
            except ReachPlanError as error:
                failures.append(f"{name}: {error.detail}")
                continue
            move["grasp"], move["offset_W_m"] = name, np.round(offset_W, 4).tolist()
            return (take, put), q_plan
        raise ValueError("no grasp can set the item down: " + "; ".join(failures))

    def _set_down_offset_W(self, grid, labels, label: int, take, resting) -> np.ndarray | None:
        """Where the taken item goes, from where it is: an occluder sideways along the bin's
        width (what it hid comes into the open), an item off the target anywhere on free floor;
        None when there is no room."""
        # The open fingers stand beside the item along the closing axis (the tool's +y).
        closing_W = take.grasp.X_WToolGrasp.rotation().matrix()[:, 1]
        finger_room_m = max(0.0, take.grasp.finger_open_m - 0.5 * take.grasp.item_width_m)
        if resting is None:
            across = abs(float(closing_W @ width_axis_W(grid)))
            shift_m = set_down_shift(
                grid, labels, label,
                self._look_around.active.set_down_clearance_m + across * finger_room_m,
                passable_labels=(BACKGROUND_LABEL,),
            )
            return None if shift_m is None else shift_m * width_axis_W(grid)
        R_WBox = np.asarray(grid.X_WBox, dtype=float)[:3, :3]
        closing_Box = R_WBox.T @ closing_W
        room_Box = (abs(closing_Box[0]) * finger_room_m, abs(closing_Box[1]) * finger_room_m)
        offset_Box = set_down_offset_Box(grid, labels, label, room_Box, self._config.unstack,
                                         passable_labels=(BACKGROUND_LABEL,))
        return None if offset_Box is None else R_WBox[:, :2] @ offset_Box

    def _plan_set_down(self, model, take, offset_W: np.ndarray, q_plan: np.ndarray):
        """The reach that would grasp the item where it is to be set down (the set-down's way
        in and out)."""
        set_down = offset_grasp(take.grasp, offset_W)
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
            memory.trajectory = self._trajectory(t, self._back_to_standing(memory, put, q_now))
        elif phase == DeclutterPhase.RETRACT and t >= memory.trajectory.end_time():
            # Fingers closed to nothing carried nothing: the item is where it was.
            held = memory.declutter_moves[-1]["finger_gap_m"] > config.empty_gap_m
            memory.declutter_moves[-1]["outcome"] = "moved" if held else "empty_grip"
            memory.log.append((t, "declutter move done: looking again"))
            memory.plan, memory.declutter_plans = None, None
            memory.gripper = GripperRamp.hold(take.grasp.finger_open_m)
            self._enter_look_around(context, memory, t)
