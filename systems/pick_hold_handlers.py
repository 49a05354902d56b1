"""The PickingController's handlers from the grasp on: is the item held, did it slip, is it in
the tote (a mixin of :class:`shelfpick.systems.picking_controller.PickingController`, which
declares the ports and the memory these use; split out so each module stays one concern).

What the robot senses is its own finger joints and the head camera:

* GRASP: the grip is judged once the fingers have settled (``grip_settle_speed_mps``): fingers
  still pushing an item that turns away have not found their hold. Fingers that reached their
  command touched nothing (the item is narrower than planned along the closing axis, or
  elsewhere): they close further, a squeeze at a time, until they stop on something
  (``max_recloses``). Then: the fingers closed to nothing (``grasp_failed``), or stopped wider
  than the fitted item by more than ``wide_grip_tolerance_m`` (they hold something else): open,
  back out along the way in to where the reach began, and plan again without that candidate
  (``max_grasp_attempts`` in all), then ``grasp_failed``.
* LIFT / RETRACT: the gap closing by ``drop_gap_m`` means the item slipped back into its bin:
  grasp again from the same plan (``drop_retries``), then back out and plan the next candidate
  (within ``max_grasp_attempts``), then ``dropped``.
* PLACE: the carry; a slip on the way is judged by the place check (it may have fallen into the
  tote); the release; then the check: the arm withdraws, the head camera looks into the tote, and
  the pick is DONE only when something the segmenter labels the target lies there, or when
  the grip that carried it there fit the fitted target's width and the segmenter names no other
  item for most of what lies there; and never when it sees the item the map showed lying on
  the target there too: it rode along (``place_failed``, or ``dropped`` after a slip). When
  nothing at all lies there and no slip was felt, the item most likely never left its bin: the
  robot goes back and plans the next candidate, within ``max_grasp_attempts``.
"""

import numpy as np
from pydrake.systems.framework import Context

from shelfpick.planning.grip import (
    after_retries_detail,
    empty_grip_detail,
    finger_gap_m,
    fingers_settled,
    grip_fits_item,
    no_contact_detail,
    release_opening_m,
    slip_detail,
    wide_grip_detail,
)
from shelfpick.planning.pick_plan import (
    backout_waypoints,
    carry_waypoints,
    lift_waypoints,
    planned_candidate,
    regrasp_waypoints,
    retract_waypoints,
    return_waypoints,
)
from shelfpick.planning.place_check import check_posture, place_verdict
from shelfpick.systems.pick_memory import (
    DROPPED,
    GRASP_FAILED,
    PLACE_FAILED,
    PickMemory,
    PickMode,
    PlacePhase,
)


class HoldAndPlaceHandlers:
    """GRASP, LIFT, RETRACT and PLACE (see the module docstring)."""

    def _handle_grasp(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        config = self._config
        judge_s = memory.phase_start_s + config.close_s + config.grip_check_s
        if t < judge_s:
            return
        settled = fingers_settled(
            self._v_measured(context), self._fingers[memory.arm], config.grip_settle_speed_mps
        )
        if not settled and t < judge_s + config.grip_settle_max_s:
            return
        gap = finger_gap_m(q, self._fingers[memory.arm])
        empty = empty_grip_detail(gap, config.empty_gap_m)
        if not empty and self._closed_further(memory, t, gap):
            return
        wide = self._misfit_grip_detail(memory, gap)
        if empty and memory.drop_retries_used:
            # The item slipped out and the retry found nothing where it was.
            self._fail_backing_out(memory, t, DROPPED, self._after_retries(memory, empty))
        elif wide or empty:
            self._grasp_failed(memory, t, wide or empty, gap)
        else:
            memory.grip_gap_m = gap
            memory.log.append((t, f"grip gap {gap:.4f} m"))
            closed_further = f", after closing further {memory.grasp_recloses} time(s)" * bool(
                memory.grasp_recloses
            )
            self._record_attempt(memory, f"held{closed_further}")
            self._set_mode(memory, t, PickMode.LIFT)
            q_now, _ = self._commanded_q(memory, t)
            memory.trajectory = self._trajectory(t, lift_waypoints(memory.plan, q_now))

    def _misfit_grip_detail(self, memory: PickMemory, gap_m: float) -> str:
        """Why a grip on a model candidate holds something other than the fitted item ("" when
        it may hold it): the fingers stopped wider than the item."""
        candidate = planned_candidate(memory.plan)
        if candidate is None or not candidate.from_model:
            return ""
        return wide_grip_detail(
            gap_m, memory.plan.grasp.item_width_m, self._config.wide_grip_tolerance_m
        )

    def _closed_further(self, memory: PickMemory, t: float, gap_m: float) -> bool:
        """When the fingers reached their command without touching anything, commands them a
        squeeze past where they are and restarts the grasp's timer (True); else False."""
        config = self._config
        touch = no_contact_detail(gap_m, 2 * memory.gripper.to_m, config.contact_tolerance_m)
        if not touch or memory.grasp_recloses >= config.max_recloses:
            return False
        memory.grasp_recloses += 1
        memory.log.append((t, f"{touch}; closing further"))
        target_m = max(0.0, gap_m / 2 - config.grasp.squeeze_m)
        memory.gripper = memory.gripper.toward(t, target_m, config.close_s)
        memory.phase_start_s = t
        return True

    def _grasp_failed(self, memory: PickMemory, t: float, detail: str, gap_m: float) -> None:
        """Backs out to plan again without the failed candidate, or fails as ``grasp_failed``
        (the fingers stopped ``gap_m`` apart)."""
        self._record_attempt(memory, f"grasp failed: {detail}")
        if self._out_of_attempts(memory):
            self._fail_backing_out(memory, t, GRASP_FAILED, detail, gap_m=gap_m)
            return
        memory.log.append((t, f"grasp failed: {detail}; backing out to try another grasp"))
        q_now, _ = self._commanded_q(memory, t)
        self._let_go(memory, t, gap_m)
        # Once the fingers are open (rising with them shut lifts what they hold), up and out of
        # the bin, then back where the first plan started: a posture the next plan's way in is
        # checked from (from the failed pre-grasp, a new one may sweep through the lip).
        self._replan_after(memory, t, self._way_out(memory, q_now, from_grasp=True),
                           start_s=t + self._config.close_s)

    def _approach_blocked(self, memory: PickMemory, t: float, q: np.ndarray, detail: str) -> None:
        """The hand never reached the grasp: back out the way in from where it stands (not from
        where it was commanded) and plan again without the candidate, or fail as
        ``grasp_failed``."""
        self._record_attempt(memory, f"approach blocked: {detail}")
        if self._out_of_attempts(memory):
            self._fail_backing_out(memory, t, GRASP_FAILED, detail, backout_waypoints(
                memory.plan, q, memory.q_before_reach, self._base_indices
            ))
            return
        memory.log.append((t, f"approach blocked: {detail}; backing out to try another grasp"))
        self._replan_after(memory, t, backout_waypoints(
            memory.plan, q, memory.q_before_reach, self._base_indices
        ))

    def _replan_after(self, memory: PickMemory, t: float, waypoints: list[np.ndarray],
                      start_s: float | None = None) -> None:
        """Moves through ``waypoints`` (from ``start_s``, holding still until then; default
        now), then plans again (PLAN_REACH waits for the motion). Each caller's hand touched the
        bin's contents (held back, closed on nothing or on something else, a carry that
        delivered nothing), so within ``max_relooks`` the robot looks around again first."""
        memory.relook_pending = memory.relooks_used < self._config.max_relooks
        memory.trajectory = self._trajectory(t if start_s is None else start_s, waypoints)
        memory.replan_after_s = memory.trajectory.end_time()
        self._set_mode(memory, t, PickMode.PLAN_REACH)

    def _fail_backing_out(self, memory: PickMemory, t: float, reason: str, detail: str,
                          waypoints: list[np.ndarray] | None = None,
                          gap_m: float = 0.0) -> None:
        """Fails as ``reason`` with the hand in the bin: the fingers open (past ``gap_m``,
        where they stopped) and the arm backs out (along ``waypoints``; by default out the way
        in, then back where the reach started), so the pick ends with the arm clear of the
        shelf, where a work order's next pick starts."""
        q_now, _ = self._commanded_q(memory, t)
        start_s = t
        if waypoints is None:
            # From the grasp or on the lift, up first once the fingers are open; on the way out,
            # on out.
            from_grasp = memory.mode in (PickMode.GRASP, PickMode.LIFT)
            start_s += self._config.close_s * from_grasp
            waypoints = self._way_out(memory, q_now, from_grasp)
        self._fail(memory, t, reason, detail)
        self._let_go(memory, t, gap_m)
        memory.trajectory = self._trajectory(start_s, waypoints)
        memory.log.append((t, "backing out of the bin"))

    def _let_go(self, memory: PickMemory, t: float, gap_m: float) -> None:
        """Opens the fingers over ``close_s`` to the approach's opening, or past ``gap_m``
        (where they stopped) when that is wider: what they hold is let go in the bin."""
        open_m = release_opening_m(
            gap_m, memory.plan.grasp.finger_open_m, self._config.release_margin_m
        )
        memory.gripper = memory.gripper.toward(t, open_m, self._config.close_s)

    def _out_of_attempts(self, memory: PickMemory) -> bool:
        """Whether as many candidates as ``max_grasp_attempts`` have closed on the target (a
        retry of the same grasp after a slip is not another)."""
        tried = {attempt["candidate"] for attempt in memory.grasp_attempts}
        return len(tried) >= self._config.max_grasp_attempts

    def _way_out(self, memory: PickMemory, q_now: np.ndarray,
                 from_grasp: bool) -> list[np.ndarray]:
        """Out of the bin (``from_grasp``: up to the lift first, the way the hand came down),
        then back where the reach started."""
        return [
            *retract_waypoints(memory.plan, q_now, from_grasp=from_grasp),
            *return_waypoints(memory.plan, memory.q_before_reach, self._base_indices),
        ]

    @staticmethod
    def _add_to_last_attempt(memory: PickMemory, what: str) -> None:
        """Appends ``what`` happened next to the last grasp attempt's result."""
        last = memory.grasp_attempts[-1]
        memory.grasp_attempts = [
            *memory.grasp_attempts[:-1], {**last, "result": f"{last['result']}; {what}"}
        ]

    @staticmethod
    def _record_attempt(memory: PickMemory, result: str) -> None:
        candidate = planned_candidate(memory.plan)
        name = candidate.name if candidate is not None else f"{memory.plan.arm} arm"
        memory.grasp_attempts = [*memory.grasp_attempts, {"candidate": name, "result": result}]

    def _handle_lift(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        if self._handled_slip(context, memory, t, q) or t < memory.trajectory.end_time():
            return
        q_now, _ = self._commanded_q(memory, t)
        self._set_mode(memory, t, PickMode.RETRACT)
        memory.trajectory = self._trajectory(t, retract_waypoints(memory.plan, q_now))

    def _handle_retract(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        if self._handled_slip(context, memory, t, q) or t < memory.trajectory.end_time():
            return
        q_now, _ = self._commanded_q(memory, t)
        self._set_mode(memory, t, PickMode.PLACE)
        memory.place_phase = PlacePhase.CARRY
        memory.trajectory = self._trajectory(
            t, carry_waypoints(memory.plan, q_now, self._base_indices)
        )

    def _handle_place(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        if memory.place_phase == PlacePhase.RELEASE:
            self._after_release(context, memory, t)
        elif memory.place_phase == PlacePhase.CHECK:
            self._judge_place(context, memory, t)
        elif not self._handled_slip(context, memory, t, q) and t >= memory.trajectory.end_time():
            memory.place_phase = PlacePhase.RELEASE
            memory.phase_start_s = t
            memory.gripper = memory.gripper.toward(
                t, memory.plan.grasp.finger_open_m, self._config.release_s / 2
            )

    def _place_check_available(self, context: Context) -> bool:
        return self._config.place_check and self._tote_port.HasValue(context)

    def _after_release(self, context: Context, memory: PickMemory, t: float) -> None:
        if t < memory.phase_start_s + self._config.release_s:
            return
        if self._place_check_available(context):
            self._start_place_check(memory, t)
        else:
            self._set_mode(memory, t, PickMode.DONE)

    def _judge_place(self, context: Context, memory: PickMemory, t: float) -> None:
        config = self._config
        if t < memory.trajectory.end_time() + config.place_check_settle_s:
            return
        placed, detail, memory.place_check = place_verdict(
            self._tote_port.Eval(context), config.place_check_min_pixels,
            grip_fit_target=config.place_check_grip_vouches and self._grip_fit_target(memory),
            max_other_fraction=config.place_check_max_other_fraction,
            rode_along_label=(memory.resting_on_target or {}).get("label", -1),
        )
        memory.log.append((t, f"place check: {memory.place_check}"))
        if placed:
            self._set_mode(memory, t, PickMode.DONE)
        elif memory.carry_slip_detail:
            self._fail(memory, t, DROPPED, f"{memory.carry_slip_detail}; {detail}")
        elif (memory.place_check["object_pixels"] < config.place_check_min_pixels
              and not self._out_of_attempts(memory)):
            self._grasp_again_after_empty_tote(memory, t, detail)
        else:
            self._fail(memory, t, PLACE_FAILED, detail)

    def _grip_fit_target(self, memory: PickMemory) -> bool:
        """The grip held something as wide as the fitted target all the way to the tote."""
        candidate = planned_candidate(memory.plan)
        return (
            candidate is not None and candidate.from_model and not memory.carry_slip_detail
            and grip_fits_item(memory.grip_gap_m, memory.plan.grasp.item_width_m,
                               self._config.wide_grip_tolerance_m)
        )

    def _grasp_again_after_empty_tote(self, memory: PickMemory, t: float, detail: str) -> None:
        """Nothing reached the tote, and the fingers felt no slip: the item most likely never
        left its bin (a grip on its edge, or on air beside it). Back to where the look-around
        ended, and plan again without that candidate."""
        self._add_to_last_attempt(memory, detail)
        memory.log.append((t, f"{detail}; going back to try another grasp"))
        q_now, _ = self._commanded_q(memory, t)
        self._replan_after(memory, t, [q_now, memory.q_before_reach])

    def _start_place_check(self, memory: PickMemory, t: float) -> None:
        """Withdraws the arm to where it was before the reach and aims the head into the tote."""
        memory.place_phase = PlacePhase.CHECK
        memory.log.append((t, "place check: looking into the tote"))
        q_now, _ = self._commanded_q(memory, t)
        q_check = check_posture(
            self._plant, self._humanoid, memory.q_before_reach, q_now, self._base_indices,
            self._head_indices, self._ordered_place,
        )
        memory.trajectory = self._trajectory(t, [q_now, q_check])

    # ---- slips -------------------------------------------------------------------------------

    @staticmethod
    def _after_retries(memory: PickMemory, detail: str) -> str:
        return after_retries_detail(memory.first_drop_detail, memory.drop_retries_used, detail)

    def _handled_slip(self, context: Context, memory: PickMemory, t: float,
                      q: np.ndarray) -> bool:
        """While carrying (LIFT, RETRACT, PLACE's carry): when the item slipped out, grasp again
        (back in its bin), look whether it fell into the tote (on the way there), or fail as
        ``dropped`` (out of retries). Returns True when it slipped."""
        config = self._config
        gap = finger_gap_m(q, self._fingers[memory.arm])
        mode = memory.mode
        detail = slip_detail(
            gap, memory.grip_gap_m, config.drop_gap_m, config.empty_gap_m, mode.name,
            commanded_gap_m=2 * memory.gripper.to_m,
        )
        if not detail:
            return False
        if mode == PickMode.PLACE:
            memory.carry_slip_detail = detail
        if mode != PickMode.PLACE and memory.drop_retries_used < config.drop_retries:
            self._retry_grasp(memory, t, detail)
        elif mode == PickMode.PLACE and self._place_check_available(context):
            memory.log.append((t, f"slipped: {detail}; looking whether it is in the tote"))
            memory.gripper = memory.gripper.toward(
                t, memory.plan.grasp.finger_open_m, config.release_s / 2
            )
            self._start_place_check(memory, t)
        else:
            detail = self._after_retries(memory, detail) if memory.drop_retries_used else detail
            if mode == PickMode.PLACE:
                self._fail(memory, t, DROPPED, detail)  # away from the shelf already
            elif not self._out_of_attempts(memory):
                self._slipped_out(memory, t, detail, gap)
            else:
                self._fail_backing_out(memory, t, DROPPED, detail, gap_m=gap)
        return True

    def _slipped_out(self, memory: PickMemory, t: float, detail: str, gap_m: float) -> None:
        """The item slipped back into its bin on every retry of this grasp: let go, rise out
        of the bin, and plan again without the candidate (its retries begin anew)."""
        self._add_to_last_attempt(memory, f"slipped: {detail}")
        memory.log.append((t, f"slipped: {detail}; backing out to try another grasp"))
        memory.first_drop_detail, memory.drop_retries_used = "", 0
        q_now, _ = self._commanded_q(memory, t)
        self._let_go(memory, t, gap_m)
        self._replan_after(memory, t,
                           self._way_out(memory, q_now, from_grasp=memory.mode == PickMode.LIFT),
                           start_s=t + self._config.close_s)

    def _retry_grasp(self, memory: PickMemory, t: float, detail: str) -> None:
        """The item slipped out into its bin (the robot felt its fingers close): open, go back to
        the grasp pose of the same plan along the way the hand came, and grasp again."""
        memory.drop_retries_used += 1
        if not memory.first_drop_detail:
            memory.first_drop_detail = detail
        memory.log.append(
            (t, f"slipped: {detail}; retry {memory.drop_retries_used} of "
                f"{self._config.drop_retries}")
        )
        q_now, _ = self._commanded_q(memory, t)
        waypoints = regrasp_waypoints(memory.plan, q_now, from_lift=memory.mode == PickMode.LIFT)
        self._set_mode(memory, t, PickMode.APPROACH)
        memory.trajectory = self._trajectory(t, waypoints)
        memory.gripper = memory.gripper.toward(
            t, memory.plan.grasp.finger_open_m, self._config.close_s
        )
