"""The pick's plan as plain functions: from the target's voxels, the estimated shelf, the bin, the
ordered place and the robot's posture to the joint-space waypoints of every phase.

:func:`plan_pick` decides the grasp and solves the reach IK once (a :class:`ReachPlan`: the
postures, and in ``plan.grasp`` the gripper targets ``finger_open_m`` / ``finger_closed_m``). The
``*_waypoints`` functions then lay out each phase's joint-space path from the posture the robot is
commanded to when the phase begins; ``PickingController`` turns them into trajectories.

Postures are the humanoid's positions in instance order; ``base_indices`` are the positions of its
planar base joints (``BASE_JOINTS``: x, y, yaw) in that order.
"""

import dataclasses
from collections.abc import Callable, Collection, Sequence

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp import (
    GraspConfig,
    GraspDecision,
    GraspDecisionError,
    decide_grasp,
    place_tool_position_W,
)
from shelfpick.planning.grasp_candidates import (
    GraspCandidate,
    GraspCandidatesConfig,
    TargetBox,
    box_from_points,
    grasp_candidates,
    other_item_between_pads,
)
from shelfpick.planning.path_check import path_clearance
from shelfpick.planning.reach import (
    REACH_INFEASIBLE,
    PlanningModel,
    ReachConfig,
    ReachPlan,
    ReachPlanError,
    build_planning_model,
)
from shelfpick.planning.reach_plan import plan_reach

# Candidates on the segment's box the reach IK tries, when the fitted model has none feasible.
SEGMENT_IK_CANDIDATES = 2

# Sampled joint-space paths may graze the shelf by this much (the postures keep 4 mm off it).
PATH_PENETRATION_TOLERANCE_M = 0.002


def target_points_array(target_points_W) -> np.ndarray:
    """Returns the target's voxel centers as a float array (``None``: no points, shape (0, 3))."""
    if target_points_W is None:
        return np.zeros((0, 3))
    return np.asarray(target_points_W, dtype=float)


def missing_target_detail(target_points_W: np.ndarray, centroid_W: np.ndarray) -> str:
    """Returns why the target cannot be reached for ("" when it can): no voxels, or no centroid.

    Args:
        target_points_W: As from :func:`target_points_array`.
        centroid_W: (3,) the voxels' centroid, NaN when the map has none.
    """
    points_W = np.asarray(target_points_W)
    if points_W.ndim != 2 or len(points_W) == 0 or not np.all(np.isfinite(centroid_W)):
        return f"the map holds {len(points_W) if points_W.ndim == 2 else 0} target voxels"
    return ""


def base_pose_W(q: np.ndarray, base_indices: Sequence[int]) -> RigidTransform:
    """Returns X_WBase, the robot's planar base pose, from its positions ``q``."""
    x, y, yaw = (q[index] for index in base_indices)
    return RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [x, y, 0.0])


def plan_pick(
    target_points_W: np.ndarray,
    centroid_W: np.ndarray,
    X_WShelf: RigidTransform,
    bin_name: str,
    ordered_place: OrderedPlace,
    q_now: np.ndarray,
    base_indices: Sequence[int],
    grasp_config: GraspConfig | None = None,
    reach_config: ReachConfig | None = None,
    target_box: TargetBox | None = None,
    obstacle_points_W: np.ndarray | None = None,
    candidates_config: GraspCandidatesConfig | None = None,
    max_ik_candidates: int = 4,
    excluded: Collection[str] = (),
) -> ReachPlan:
    """Decides the grasp and plans the reach, the lift, the retract and the place.

    With ``target_box`` (the fitted model) the grasp candidates on it are tried best first, at
    most ``max_ik_candidates`` of them through the reach IK; the first feasible one is the plan.
    When none is feasible, or without a box, the candidates on the segment's bounding box are
    tried (``SEGMENT_IK_CANDIDATES`` of them), and last the segment's voxels decide the grasp
    (:func:`shelfpick.planning.grasp.decide_grasp`, the fallback). Every candidate's plan also
    passes the path check (:func:`check_plan_path`).

    Args:
        target_points_W: (N, 3) centers of the target's occupied voxels (N > 0).
        centroid_W: (3,) their centroid.
        X_WShelf: The estimated shelf pose (the IK's planning model welds the shelf there).
        bin_name: The target's bin.
        ordered_place: The tote the item goes to.
        q_now: The robot's commanded posture now (where the look-around left it); the head
            stays put.
        base_indices: Positions of the base joints in ``q_now``.
        grasp_config: Grasp decision numbers.
        reach_config: Reach IK numbers.
        target_box: The target's fitted model as a box, or None.
        obstacle_points_W: (K, 3) other items' occupied voxels (the candidates' clearance).
        candidates_config: The candidates' numbers.
        max_ik_candidates: How many candidates the reach IK tries at most.
        excluded: Names of candidates not to try again (their grasp failed).

    Raises:
        ReachPlanError: ``reach_infeasible`` when no grasp fits the item or no posture has an
            IK solution; the detail says why for each tried.
        ValueError: for malformed input.
    """
    grasp_config = grasp_config or GraspConfig()
    candidates_config = candidates_config or GraspCandidatesConfig()
    model = build_planning_model(X_WShelf, ordered_place)
    X_WBase = base_pose_W(q_now, base_indices)
    attempt = _CandidateTrial(model, q_now, ordered_place, grasp_config, reach_config,
                              base_indices, excluded)
    candidates: list[GraspCandidate] = []
    layouts = [(target_box, max_ik_candidates, "")] if target_box is not None else []
    if len(target_points_W):
        # The segment's bounding box: its width is no measure of the item's, so a grip on it is
        # not checked against it (from_model False).
        X_WBin = bin_inner_box_W(bin_name, X_WShelf).X_ShelfBin
        layouts.append((box_from_points(target_points_W, X_WBin), SEGMENT_IK_CANDIDATES,
                        "segment box: "))
    for box, budget, prefix in layouts:
        laid_out = grasp_candidates(box, X_WShelf, bin_name, X_WBase, obstacle_points_W,
                                    grasp_config, candidates_config)
        for candidate in laid_out:
            candidate.name = prefix + candidate.name
            candidate.from_model = not prefix
        if prefix and target_box is not None:
            _refuse_off_fitted_item(laid_out, target_box, obstacle_points_W, candidates_config)
        candidates += laid_out
        plan = attempt.first_feasible(laid_out, budget)
        if plan is not None:
            plan.candidates = candidates
            return plan
    return _segment_fallback(attempt, candidates, lambda: check_grasp_on_fitted_item(decide_grasp(
        target_points_W, centroid_W, X_WShelf, bin_name, X_WBase, grasp_config
    ), target_box, candidates_config.fallback_max_miss_m))


def _refuse_off_fitted_item(
    candidates: list[GraspCandidate], target_box: TargetBox, obstacle_points_W: np.ndarray | None,
    config: GraspCandidatesConfig,
) -> None:
    """Refuses the segment box's candidates that would grip something besides the fitted item:
    the box spans whatever the segment's voxels cover (an item the target lies on, one lying on
    it), so its pinches are checked against the fitted model, as the model's own are."""
    obstacles_W = np.zeros((0, 3)) if obstacle_points_W is None else obstacle_points_W
    for candidate in candidates:
        if candidate.refused or candidate.decision is None:
            continue
        try:
            check_grasp_on_fitted_item(candidate.decision, target_box, config.fallback_max_miss_m)
        except GraspDecisionError as error:
            candidate.refused = str(error)
            continue
        candidate.refused = other_item_between_pads(obstacles_W, target_box, candidate.decision,
                                                    config)


def check_grasp_on_fitted_item(
    decision: GraspDecision, target_box: TargetBox | None, max_miss_m: float
) -> GraspDecision:
    """Returns ``decision`` when its tool lies on the fitted model (or there is no model).

    The fallback pinches the segment's voxels, which the map fills down to the floor under the
    target's shell: with the target lying on another item, its tool lands in that item, and the
    grip carries the wrong one off the shelf. Every grasp on the fitted model was refused or
    infeasible by then, so a fallback off it is refused too. The test is on the tool's point,
    not on the pads' span: a pinch on an item thinner than the pads are wide, whose tool rides
    above it, counts as off it.

    Args:
        decision: The grasp (the segment box's candidate or the fallback).
        target_box: The fitted model as a box, or None.
        max_miss_m: How far outside the model's box the tool may lie.

    Raises:
        GraspDecisionError: naming the tool's position and how far outside the model it lies.
    """
    if target_box is None:
        return decision
    p_ItemTool = target_box.X_WItem.inverse() @ decision.X_WToolGrasp.translation()
    outside = np.maximum(np.abs(p_ItemTool) - np.asarray(target_box.size_m) / 2, 0.0)
    miss_m = float(np.linalg.norm(outside))
    if miss_m > max_miss_m:
        p_W = np.round(decision.X_WToolGrasp.translation(), 3).tolist()
        raise GraspDecisionError(
            f"the segment's grasp at p_W = {p_W} "
            f"lies {miss_m * 1000:.0f} mm outside the fitted item (at most "
            f"{max_miss_m * 1000:.0f} mm): it would grip something else"
        )
    return decision


def _segment_fallback(
    attempt: "_CandidateTrial",
    candidates: list[GraspCandidate],
    decide: Callable[[], GraspDecision],
) -> ReachPlan:
    """The last resort: the grasp on the segment's voxels (``decide()``); raises
    ``reach_infeasible`` with every candidate's story when it fails too."""
    fallback = GraspCandidate(
        name="front pinch on the segment's voxels (fallback)", kind="front", arm="", score=0.0,
        decision=None, from_model=False,
    )
    candidates.append(fallback)
    error = None
    if fallback.name in attempt.excluded:
        fallback.outcome = "not tried again: its grasp failed"
    else:
        try:
            decision = decide()
            fallback.arm = decision.arm
            plan = attempt.plan(decision)
            fallback.outcome = "planned"
            plan.candidates = candidates
            return plan
        except (GraspDecisionError, ReachPlanError) as caught:
            error = caught
            detail = caught.detail if isinstance(caught, ReachPlanError) else str(caught)
            fallback.outcome = f"failed: {detail}"
    failure = ReachPlanError(REACH_INFEASIBLE, _no_grasp_detail(candidates))
    failure.candidates = candidates
    raise failure from error


@dataclasses.dataclass
class _CandidateTrial:
    """Plans candidates through the reach IK and the path check (what plan_pick tries with)."""

    model: PlanningModel
    q_now: np.ndarray
    ordered_place: OrderedPlace
    grasp_config: GraspConfig
    reach_config: ReachConfig | None
    base_indices: Sequence[int]
    excluded: Collection[str]

    def plan(self, decision: GraspDecision) -> ReachPlan:
        return _plan_decision(self.model, self.q_now, decision, self.ordered_place,
                              self.grasp_config, self.reach_config, self.base_indices)

    def first_feasible(self, candidates: list[GraspCandidate], budget: int) -> ReachPlan | None:
        """Tries up to ``budget`` candidates best first; marks each with what happened."""
        tried = 0
        for candidate in candidates:
            if candidate.name in self.excluded:
                candidate.outcome = "not tried again: its grasp failed"
                continue
            if candidate.refused or tried >= budget:
                continue
            tried += 1
            try:
                plan = self.plan(candidate.decision)
            except ReachPlanError as error:
                candidate.outcome = f"IK failed: {error.detail}"
                continue
            candidate.outcome = "planned"
            return plan
        return None


def _plan_decision(
    model: PlanningModel,
    q_now: np.ndarray,
    decision: GraspDecision,
    ordered_place: OrderedPlace,
    grasp_config: GraspConfig,
    reach_config: ReachConfig | None,
    base_indices: Sequence[int],
) -> ReachPlan:
    p_WToolPlace = place_tool_position_W(
        np.asarray(ordered_place.p_WToteBottom_m), np.asarray(ordered_place.size_m), decision,
        grasp_config,
    )
    plan = plan_reach(model, q_now, decision, p_WToolPlace, reach_config)
    plan.raise_first = raise_route(model, plan, q_now, base_indices)
    check_plan_path(model, plan, q_now, base_indices)
    return plan


def check_plan_path(
    model: PlanningModel,
    plan: ReachPlan,
    q_now: np.ndarray,
    base_indices: Sequence[int],
    min_distance_m: float = -PATH_PENETRATION_TOLERANCE_M,
) -> None:
    """Raises ``reach_infeasible`` when the path into the bin, up and back out would pass
    through the shelf between the planned postures (see :mod:`shelfpick.planning.path_check`).
    """
    phases = (
        ("approach", approach_waypoints(plan, q_now, base_indices)),
        ("lift", lift_waypoints(plan, plan.q_grasp)),
        ("retract", retract_waypoints(plan, plan.q_lift)),
    )
    with model.tote_checked_for(plan.arm):
        for phase, waypoints in phases:
            clearance = path_clearance(model, waypoints)
            if clearance.distance_m < min_distance_m:
                raise ReachPlanError(
                    REACH_INFEASIBLE,
                    f"the {phase} path passes {-clearance.distance_m * 1000:.0f} mm into the "
                    f"shelf ({clearance.bodies}, segment {clearance.segment + 1} of "
                    f"{len(waypoints) - 1})",
                )


def _no_grasp_detail(candidates: list[GraspCandidate]) -> str:
    """Why no candidate was planned: the fallback's failure, and the other candidates'."""
    fallback = candidates[-1]
    parts = [fallback.outcome.removeprefix("failed: ")]
    for label, group in (
        ("model", [c for c in candidates[:-1] if c.from_model]),
        ("segment box", [c for c in candidates[:-1] if not c.from_model]),
    ):
        if not group:
            continue
        tried = [c for c in group if c.outcome.startswith("IK failed")]
        refused = [c for c in group if c.refused]
        parts.append(f"{len(tried)} {label} grasp(s) failed the IK, {len(refused)} refused")
        reasons = sorted({c.refused.split(" (")[0] for c in refused})
        if reasons:
            parts.append("refused: " + "; ".join(reasons))
    return "; ".join(parts)


def planned_candidate(plan: ReachPlan) -> GraspCandidate | None:
    """The grasp candidate the plan realizes (None for a plan made without candidates)."""
    for candidate in plan.candidates:
        if candidate.outcome == "planned":
            return candidate
    return None


def planned_candidate_name(plan: ReachPlan) -> str:
    """The name of the grasp candidate the plan realizes (its arm alone for a segment-only
    plan)."""
    candidate = planned_candidate(plan)
    return candidate.name if candidate is not None else f"{plan.arm} arm"


def with_base_of(
    q: np.ndarray, q_base_from: np.ndarray, base_indices: Sequence[int]
) -> np.ndarray:
    """Returns a copy of ``q`` with the base joints of ``q_base_from``."""
    q = np.array(q)
    for index in base_indices:
        q[index] = q_base_from[index]
    return q


def approach_waypoints(
    plan: ReachPlan, q_now: np.ndarray, base_indices: Sequence[int]
) -> list[np.ndarray]:
    """From where the robot stands to the grasp: the arm is raised (base still) before stepping
    toward the shelf, so the hand never sweeps into it, or, when the pre-grasp stands farther
    back, the robot steps back first (raising the arm where it stands would reach past the
    pre-grasp, into the shelf); then pre-grasp, into the bin, grasp. With ``plan.raise_first``
    those joints move first, where the robot stands, before any step and before the rest of
    the arm."""
    x, y, yaw = (int(index) for index in base_indices)
    heading = np.array([np.cos(q_now[yaw]), np.sin(q_now[yaw])])
    step = np.asarray(plan.q_pregrasp)[[x, y]] - np.asarray(q_now)[[x, y]]
    if float(step @ heading) < 0:
        raised = _raise_first(plan, q_now, plan.q_pregrasp)
        q_first = with_base_of(raised[0] if raised else q_now, plan.q_pregrasp, base_indices)
        way_out = [q_now, *raised, q_first]
    else:
        q_first = with_base_of(plan.q_pregrasp, q_now, base_indices)
        way_out = [q_now, *_raise_first(plan, q_now, q_first), q_first]
    return [*way_out, plan.q_pregrasp, *plan.q_approach, plan.q_grasp]


def _raise_first(plan: ReachPlan, q_from: np.ndarray, q_to: np.ndarray) -> list[np.ndarray]:
    """The posture between ``q_from`` and ``q_to`` with only ``plan.raise_first`` moved (none
    when it is empty)."""
    if not plan.raise_first:
        return []
    q_mid = np.array(q_from, dtype=float)
    indices = list(plan.raise_first)
    q_mid[indices] = np.asarray(q_to, dtype=float)[indices]
    return [q_mid]


def return_waypoints(
    plan: ReachPlan, q_before_reach: np.ndarray, base_indices: Sequence[int]
) -> list[np.ndarray]:
    """From the pre-grasp (outside the bin) back to ``q_before_reach`` the way the approach came
    (the pre-grasp itself not included)."""
    way = approach_waypoints(plan, q_before_reach, base_indices)
    return list(reversed(way[: 2 + bool(plan.raise_first)]))


def raise_route(
    model: PlanningModel, plan: ReachPlan, q_now: np.ndarray, base_indices: Sequence[int]
) -> tuple[int, ...]:
    """The joints the arm's raise from ``q_now`` moves first: none when the straight raise is
    clear; else the arm's shoulder and elbow pitches (the hand swings up in front, in the arm's
    own plane, before it turns out or the robot steps: a hand hanging beside the tote that turns
    out first, or is carried sideways by a step, sweeps through its wall).
    :func:`check_plan_path` still checks the route chosen."""
    straight = approach_waypoints(plan, q_now, base_indices)[:3]
    with model.tote_checked_for(plan.arm):
        clearance = path_clearance(model, straight)
    if clearance.distance_m >= -PATH_PENETRATION_TOLERANCE_M:
        return ()
    return tuple(
        int(model.plant.GetJointByName(f"{plan.arm}_{name}", model.humanoid).position_start())
        for name in ("shoulder_pitch", "elbow_pitch")
    )


def blocked_approach_detail(
    p_WTool_measured: np.ndarray, plan: ReachPlan, tolerance_m: float
) -> str:
    """Why the hand has not arrived at the grasp ("" when it is within ``tolerance_m``).

    The approach ended in time, but the hand stands short of the grasp: something (the shelf's
    lip or ceiling, an item) holds it back, and closing now would close on whatever lies between
    (or the arm, pushing on, would break free and sweep the item away).
    """
    p_WGrasp = plan.grasp.X_WToolGrasp.translation()
    short_m = float(np.linalg.norm(np.asarray(p_WTool_measured, dtype=float) - p_WGrasp))
    if short_m <= tolerance_m:
        return ""
    return (
        f"the hand stopped {short_m * 1000:.0f} mm short of the grasp at "
        f"{np.round(p_WTool_measured, 3).tolist()}: something blocks the way in"
    )


def backout_waypoints(
    plan: ReachPlan, q_measured: np.ndarray, q_before_reach: np.ndarray,
    base_indices: Sequence[int],
) -> list[np.ndarray]:
    """From where a blocked approach stopped, back out the way it came: through the approach's
    postures before the one the arm stands nearest (in joint space) to the pre-grasp outside
    the bin (a straight joint-space line from inside the bin would sweep the open hand through
    the neighbours), then to where the reach began."""
    way_in = [plan.q_pregrasp, *plan.q_approach, plan.q_grasp]
    q = np.asarray(q_measured, dtype=float)
    nearest = int(np.argmin([np.linalg.norm(q - np.asarray(w, dtype=float)) for w in way_in]))
    back = list(reversed(way_in[: max(nearest, 1)]))
    return [q_measured, *back, *return_waypoints(plan, q_before_reach, base_indices)]


def lift_waypoints(plan: ReachPlan, q_now: np.ndarray) -> list[np.ndarray]:
    """From the grasp straight up inside the bin."""
    return [q_now, plan.q_lift]


def retract_waypoints(
    plan: ReachPlan, q_now: np.ndarray, from_grasp: bool = False
) -> list[np.ndarray]:
    """Out of the bin back along the way in, to the pre-grasp posture outside it.

    Args:
        plan: The plan whose way in the hand backs out along.
        q_now: Where the arm stands now: lifted (``plan.q_lift``) or on the way out.
        from_grasp: The hand stands at (or below the lift of) the grasp, its fingers open on
            an item it does not hold: it rises straight up to the lift first, the way it came
            down, so the open fingers slide up off the item and its neighbours instead of
            raking them toward the opening on a slanted way out.
    """
    rise = [plan.q_lift] if from_grasp else []
    return [q_now, *rise, *reversed(plan.q_approach[:-1]), plan.q_retract]


def carry_waypoints(
    plan: ReachPlan, q_now: np.ndarray, base_indices: Sequence[int]
) -> list[np.ndarray]:
    """To the tote: first step back to the place's stance with the arm as it left the bin, then
    swing the arm over the tote."""
    q_step_back = with_base_of(plan.q_retract, plan.q_place, base_indices)
    return [q_now, q_step_back, plan.q_place]


def regrasp_waypoints(plan: ReachPlan, q_now: np.ndarray, from_lift: bool) -> list[np.ndarray]:
    """Back to the grasp of the same plan after the item slipped out into its bin: straight back
    down while lifting (``from_lift``), else (retracting) back in along the way out."""
    if from_lift:
        return [q_now, plan.q_grasp]
    return [q_now, *plan.q_approach, plan.q_grasp]


__all__ = [
    "approach_waypoints",
    "base_pose_W",
    "check_plan_path",
    "check_grasp_on_fitted_item",
    "carry_waypoints",
    "lift_waypoints",
    "missing_target_detail",
    "plan_pick",
    "planned_candidate",
    "planned_candidate_name",
    "raise_route",
    "regrasp_waypoints",
    "retract_waypoints",
    "return_waypoints",
    "target_points_array",
    "with_base_of",
]
