"""The postures of a pick, solved with :func:`shelfpick.planning.reach.solve_tool_pose`.

The tool goes pre-grasp (outside the bin, lifted over the lip, on the approach line) -> entry
(just inside the opening, where a flange narrows it) -> above the grasp (inside, lifted) -> grasp
-> lift (= above) -> retract (= pre-grasp) -> place (over the tote). Once the postures inside the
bin are solved, the ones outside are solved again with the torso where the inside ones need it,
so that the torso does not move while the hand is in the bin.
"""

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.humanoid import SQUAT_JOINT, WAIST_JOINTS
from shelfpick.planning.grasp import GraspDecision
from shelfpick.planning.path_check import path_clearance
from shelfpick.planning.reach import (
    FINGER_JOINTS,
    PlanningModel,
    ReachConfig,
    ReachPlan,
    ReachPlanError,
    solve_tool_pose,
)
from shelfpick.planning.reach_seeds import aligned_arm_seed, forward_arm_seed

# Squat (m) and waist (rad) changes below this are the same stance.
_STANCE_TOLERANCE = 0.01


def _with_fingers(model: PlanningModel, q: np.ndarray, arm: str, opening_m: float) -> np.ndarray:
    q = np.array(q, dtype=float)
    for name in FINGER_JOINTS[arm]:
        q[model.joint_index(name)] = opening_m
    return q


def plan_reach(
    model: PlanningModel,
    q_current: np.ndarray,
    grasp: GraspDecision,
    p_WToolPlace: np.ndarray,
    config: ReachConfig | None = None,
) -> ReachPlan:
    """Plans the postures of a pick with the arm the grasp chose.

    The fingers of the picking arm are set to the grasp's opening in every posture (the
    controller commands them separately while grasping and releasing).

    Args:
        model: The planning model (shelf at its estimated pose).
        q_current: The robot's posture now (its own state).
        grasp: The grasp decision.
        p_WToolPlace: Where the tool releases the item (over the tote).
        config: Tolerances and weights.

    Raises:
        ReachPlanError: ``reach_infeasible`` naming the posture that failed.
    """
    config = config or ReachConfig()
    arm = grasp.arm
    q_start = _with_fingers(model, q_current, arm, grasp.finger_open_m)
    aligned = aligned_arm_seed(
        model, q_start, arm, grasp.X_WToolGrasp.translation(), max_step_m=config.max_base_step_m
    )
    q_pregrasp = solve_tool_pose(
        model,
        q_start,
        arm,
        RigidTransform(grasp.X_WToolGrasp.rotation(), grasp.p_WToolPregrasp),
        config,
        q_seeds=[aligned, forward_arm_seed(model, q_start, arm), q_start],
        what="pre-grasp posture",
    )
    # Keep the hand turned as the pre-grasp realized it: a half turn about the tool's axis between
    # two postures would sweep the open fingers through the bin's walls.
    grasp = dataclasses.replace(
        grasp, X_WToolGrasp=_as_realized(model, q_pregrasp, arm, grasp.X_WToolGrasp)
    )
    q_approach = _approach_postures(model, q_pregrasp, grasp, aligned, config)
    q_pregrasp, q_approach = _outside_with_inside_stance(model, q_pregrasp, q_approach, arm,
                                                         config)
    q_grasp = _grasp_posture(model, q_approach[-1], grasp, aligned, config)
    q_retract = q_pregrasp
    return ReachPlan(
        arm=arm,
        grasp=grasp,
        q_pregrasp=q_pregrasp,
        q_approach=q_approach,
        q_grasp=q_grasp,
        q_lift=q_approach[-1],
        q_retract=q_retract,
        q_place=_place_posture(model, q_start, q_retract, grasp, p_WToolPlace, config),
    )


def _outside_with_inside_stance(
    model: PlanningModel,
    q_pregrasp: np.ndarray,
    q_approach: list[np.ndarray],
    arm: str,
    config: ReachConfig,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The pre-grasp and the approach postures before the last, solved again from the inside out
    with the squat and the waist where the last one (above the grasp) has them, so the way in
    moves only the arm and the base; the postures as they were when that is infeasible, changes
    nothing, or brings the sampled way in nearer the shelf.

    The approach's IK solves outside-in, each posture near the one before: a posture deep in the
    bin may need a squat or a step the pre-grasp did not take, and moving the torso between
    two postures with the hand inside the bin sweeps the forearm through the lip or a wall.
    """
    q_inside = q_approach[-1]
    stance = [model.joint_index(name) for name in (SQUAT_JOINT, *WAIST_JOINTS)]
    outside = [q_pregrasp, *q_approach[:-1]]
    if max(np.max(np.abs(q[stance] - q_inside[stance])) for q in outside) < _STANCE_TOLERANCE:
        return q_pregrasp, q_approach
    resolved = []
    q_previous = q_inside
    try:
        for k, q in reversed(list(enumerate(outside))):
            q_previous = solve_tool_pose(
                model, q_previous, arm, model.tool_pose(q, arm), config, q_seeds=[q_previous, q],
                move_torso=False, allow_flip=False,
                what=f"approach posture {k} with the inside stance",
            )
            resolved.append(q_previous)
    except ReachPlanError:
        return q_pregrasp, q_approach
    resolved.reverse()
    # Re-solved from the inside, the arm may take another shape outside the bin: keep whichever
    # way in passes farther from the shelf.
    before = path_clearance(model, [q_pregrasp, *q_approach]).distance_m
    after = path_clearance(model, [*resolved, q_inside]).distance_m
    if after < before:
        return q_pregrasp, q_approach
    return resolved[0], [*resolved[1:], q_inside]


def _as_realized(
    model: PlanningModel, q: np.ndarray, arm: str, X_WToolDesired: RigidTransform
) -> RigidTransform:
    """``X_WToolDesired``, or it turned half about the tool's z, whichever the tool at ``q`` is
    nearer to (the symmetric gripper realizes either)."""
    R_WToolNow = model.tool_pose(q, arm).rotation()
    R_desired = X_WToolDesired.rotation()
    R_flipped = R_desired @ RotationMatrix.MakeZRotation(np.pi)

    def angle(R: RotationMatrix) -> float:
        return abs(R_WToolNow.inverse().multiply(R).ToAngleAxis().angle())

    R_best = R_desired if angle(R_desired) <= angle(R_flipped) else R_flipped
    return RigidTransform(R_best, X_WToolDesired.translation())


def _grasp_posture(
    model: PlanningModel,
    q_above: np.ndarray,
    grasp: GraspDecision,
    aligned: np.ndarray,
    config: ReachConfig,
) -> np.ndarray:
    """The grasp from above it: the arm alone first (the hand then moves down, not along an arc
    of the torso and the base that could sweep it through the bin's ceiling), else everything
    the reach may move."""
    arm = grasp.arm
    try:
        return solve_tool_pose(
            model, q_above, arm, grasp.X_WToolGrasp, config, q_seeds=[q_above],
            move_base=False, move_torso=False, what="grasp posture", allow_flip=False,
        )
    except ReachPlanError:
        return solve_tool_pose(
            model, q_above, arm, grasp.X_WToolGrasp, config,
            q_seeds=[q_above, aligned, forward_arm_seed(model, q_above, arm)],
            what="grasp posture", allow_flip=False,
        )


def _approach_postures(
    model: PlanningModel,
    q_pregrasp: np.ndarray,
    grasp: GraspDecision,
    aligned: np.ndarray,
    config: ReachConfig,
) -> list[np.ndarray]:
    """The postures into the bin on a straight line at the lifted height, the last one above the
    grasp. The base stays where the pre-grasp put it only if it can: each waypoint may still step
    (deep targets)."""
    arm = grasp.arm
    R_WTool = grasp.X_WToolGrasp.rotation()
    q_approach = []
    q_previous = q_pregrasp
    start_W = grasp.p_WToolPregrasp
    if grasp.p_WToolEntry is not None:
        try:
            q_previous = solve_tool_pose(
                model, q_previous, arm, RigidTransform(R_WTool, grasp.p_WToolEntry), config,
                q_seeds=[q_previous, aligned, forward_arm_seed(model, q_previous, arm)],
                what="entry posture", allow_flip=False,
            )
            q_approach.append(q_previous)
            start_W = grasp.p_WToolEntry
        except ReachPlanError:
            pass  # straight from the pre-grasp then; the path check judges that way in
    num = config.num_approach_waypoints + 1
    for k in range(1, num + 1):
        s = k / num
        p_W = (1 - s) * start_W + s * grasp.p_WToolAbove
        try:
            q_previous = solve_tool_pose(
                model,
                q_previous,
                arm,
                RigidTransform(R_WTool, p_W),
                config,
                q_seeds=[q_previous, aligned, forward_arm_seed(model, q_previous, arm)],
                what=f"approach waypoint {k}/{num}", allow_flip=False,
            )
        except ReachPlanError:
            # An intermediate waypoint only straightens the path; the last one (above the
            # grasp, inside the bin) is required.
            if k == num:
                raise
            continue
        q_approach.append(q_previous)
    return q_approach


def _place_posture(
    model: PlanningModel,
    q_start: np.ndarray,
    q_retract: np.ndarray,
    grasp: GraspDecision,
    p_WToolPlace: np.ndarray,
    config: ReachConfig,
) -> np.ndarray:
    """The place: back at the starting stance (the robot may turn toward the tote); no shelf
    near."""
    arm = grasp.arm
    q_home = np.array(q_start)
    return solve_tool_pose(
        model,
        q_home,
        arm,
        RigidTransform(grasp.X_WToolGrasp.rotation(), np.asarray(p_WToolPlace, dtype=float)),
        config,
        q_seeds=[forward_arm_seed(model, q_home, arm), q_retract, q_home],
        move_base=True,
        base_yaw_free=True,
        what="place posture",
    )


__all__ = ["plan_reach"]
