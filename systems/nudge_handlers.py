"""The PickingController's nudge (NUDGE): a mixin of
:class:`shelfpick.systems.picking_controller.PickingController`.

When no grasp on the target's fitted model can be planned (``reach_infeasible``) and the model
lies by a side wall, the target is dragged away from the wall by its top
(:func:`shelfpick.planning.nudge.plan_nudge`): the closed fingertips come in through the
opening, press on its top, move toward the bin's middle, lift off and back out; the arm returns
to the standing posture, the map starts anew (``map_epoch``: the item is no longer where the old
map saw it), the robot looks around again and plans the pick once more. At most
``nudge.max_moves`` per pick. Each is recorded in ``PickMemory.nudge_moves`` (why, the wall gap,
the shift, the arm, and ``moved``; or ``blocked`` or ``not_planned`` and why). The fingers
cannot feel whether the item followed them; the new map can: at the next plan the record gets
``fit_moved_W_m``, how far the fitted model moved from where it was before the nudge.
"""

import numpy as np
from pydrake.systems.framework import Context

from shelfpick.models.catalog import item_by_label
from shelfpick.planning.grasp import choose_arm
from shelfpick.planning.nudge import NOT_BY_A_WALL, plan_nudge, plan_nudge_reach
from shelfpick.planning.pick_plan import (
    approach_waypoints,
    base_pose_W,
    blocked_approach_detail,
)
from shelfpick.planning.reach import REACH_INFEASIBLE, ReachPlanError, build_planning_model
from shelfpick.planning.trajectories import GripperRamp
from shelfpick.stage_timer import stage
from shelfpick.systems.pick_memory import NudgePhase, PickMemory, PickMode

_PRESS_SETTLE_S = 0.3


class NudgeHandlers:
    """NUDGE (see the module docstring)."""

    def _start_nudge(self, memory: PickMemory, t: float, error: ReachPlanError, target_box,
                     obstacles_W) -> bool:
        """After ``error`` (no grasp planned): plans and starts the nudge of ``target_box`` (the
        fitted model; ``obstacles_W`` the other items' voxels); True when it started, False when
        none is wanted or it cannot be planned (recorded)."""
        config = self._config.nudge
        if (error.reason != REACH_INFEASIBLE or target_box is None
                or len(memory.nudge_moves) >= config.max_moves):
            return False
        mass_kg = None if self._target_label is None else item_by_label(
            self._target_label).mass_kg
        plans = plan_nudge(target_box, memory.X_WShelf, self._target_bin, obstacles_W, config,
                           self._config.grasp, item_mass_kg=mass_kg)
        if isinstance(plans, str):
            if plans != NOT_BY_A_WALL:
                memory.nudge_moves = [*memory.nudge_moves, {
                    "t": t, "outcome": "not_planned", "detail": plans,
                }]
                memory.log.append((t, f"nudge not planned: {plans}"))
            return False
        move = {"t": t, "why": error.detail[:300], **plans[0].record(),
                "p_WTargetFit_before": np.round(target_box.X_WItem.translation(), 4).tolist()}
        memory.nudge_moves = [*memory.nudge_moves, move]
        if memory.q_standing is None:
            # The fixed look-around ends at its last view: the nudge starts and ends there.
            memory.q_standing = np.array(self._commanded_q(memory, t)[0])
        q_view, _ = self._commanded_q(memory, t)
        q_plan = self._at_standing_point(memory, q_view)
        near = choose_arm(target_box.X_WItem.translation(),
                          base_pose_W(q_plan, self._base_indices))
        arms = [near, "left" if near == "right" else "right"]
        try:
            with stage("ik_planning"):
                reach = plan_nudge_reach(
                    build_planning_model(memory.X_WShelf, self._ordered_place), q_plan, plans,
                    arms, self._base_indices, config, self._config.reach,
                )
        except ReachPlanError as failed:
            move.update(outcome="not_planned", detail=failed.detail[:600])
            memory.log.append((t, f"nudge not planned: {failed.detail[:200]}"))
            return False
        move.update(reach.plan.record(), arm=reach.take.arm)
        memory.nudge_reach = reach
        memory.plan, memory.arm = reach.take, reach.take.arm
        memory.gripper = GripperRamp.hold(0.0)
        self._set_mode(memory, t, PickMode.NUDGE)
        memory.nudge_phase = NudgePhase.APPROACH
        memory.log.append((t, f"nudge: the target {move['wall_gap_m'] * 1000:.0f} mm from the "
                              f"{move['wall_side']} wall, moving it by {move['shift_W_m']} m"))
        memory.trajectory = self._trajectory(
            t, [q_view, *approach_waypoints(reach.take, q_plan, self._base_indices)]
        )
        return True

    def _handle_nudge(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        reach = memory.nudge_reach
        phase = memory.nudge_phase
        if t < memory.trajectory.end_time():
            return
        q_now, _ = self._commanded_q(memory, t)
        if phase == NudgePhase.APPROACH:
            blocked = blocked_approach_detail(self._tool_position_W(q, memory.arm), reach.take,
                                              self._config.arrival_tolerance_m)
            if blocked:
                # Dragging from there would push whatever holds the hand back.
                self._end_nudge(memory, f"blocked: {blocked}")
                memory.nudge_phase = NudgePhase.RETRACT
                memory.trajectory = self._trajectory(
                    t, self._back_to_standing(memory, reach.take, q)
                )
                return
            memory.nudge_phase, memory.phase_start_s = NudgePhase.PRESS, t
        elif phase == NudgePhase.PRESS and t >= memory.phase_start_s + _PRESS_SETTLE_S:
            memory.nudge_phase = NudgePhase.DRAG
            memory.trajectory = self._trajectory(t, [q_now, *reach.q_drag])
        elif phase == NudgePhase.DRAG:
            memory.nudge_phase = NudgePhase.LIFT_OFF
            memory.trajectory = self._trajectory(
                t, [q_now, reach.q_lift_off, reach.take.q_approach[-1]]
            )
        elif phase == NudgePhase.LIFT_OFF:
            memory.nudge_phase = NudgePhase.RETRACT
            self._end_nudge(memory, "moved")
            memory.trajectory = self._trajectory(
                t, self._back_to_standing(memory, reach.take, q_now)
            )
        elif phase == NudgePhase.RETRACT:
            move = memory.nudge_moves[-1]
            memory.plan, memory.nudge_reach = None, None
            if move["outcome"] != "moved":
                self._fail(memory, t, REACH_INFEASIBLE,
                           f"{move['why']}; the nudge away from the wall was {move['outcome']}")
                return
            memory.log.append((t, "nudge done: looking again on a new map"))
            # The item is not where the map saw it: the map fusion starts a new one.
            memory.relooks_used += 1
            self._enter_look_around(context, memory, t)

    @staticmethod
    def _record_nudge_result(memory: PickMemory, target_box) -> None:
        """At the plan after a nudge: how far the fitted model (the new map's) moved, the robot's
        own word on whether the item followed the fingertips (None when nothing was fitted)."""
        if not memory.nudge_moves:
            return
        move = memory.nudge_moves[-1]
        if move.get("outcome") != "moved" or "fit_moved_W_m" in move:
            return
        moved = None
        if target_box is not None:
            moved = np.round(target_box.X_WItem.translation()
                             - np.asarray(move["p_WTargetFit_before"]), 4).tolist()
        memory.nudge_moves = [*memory.nudge_moves[:-1], {**move, "fit_moved_W_m": moved}]

    @staticmethod
    def _end_nudge(memory: PickMemory, outcome: str) -> None:
        memory.nudge_moves = [*memory.nudge_moves[:-1],
                              {**memory.nudge_moves[-1], "outcome": outcome}]
