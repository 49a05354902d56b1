"""Reach by inverse kinematics: pre-grasp, grasp, lift, retract and place postures.

The IK runs on a *planning model*: a plant holding only the humanoid, the shelf welded at its
**estimated** pose (the shelf localizer's output), so the plan never reads ground truth, and the
ordered place's tote where the order says it stands (against the body always, against an arm
for the path check only). Each posture is
one ``InverseKinematics`` program on it:

* the tool frame's position at its target (a small box) and its orientation (a small cone) — the
  approach along the shelf's -x into the bin, the closing axis as the grasp decided;
* ``AddMinimumDistanceLowerBoundConstraint`` between the robot and the shelf;
* only the chosen arm, the squat, the waist and (for a deep target) the base's planar position
  move; the other joints stay where the robot is;
* a quadratic cost pulls toward the robot's current posture, so consecutive postures stay close.

The postures of a pick are planned in :mod:`shelfpick.planning.reach_plan` with
:func:`solve_tool_pose`. Infeasible IK raises :class:`ReachPlanError` with reason
``reach_infeasible`` and a detail.
"""

import contextlib
import dataclasses

import numpy as np
from pydrake.geometry import (
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    ProximityProperties,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.solvers import SnoptSolver, Solve
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    HEAD_JOINTS,
    LEFT_ARM_JOINTS,
    LEFT_FINGER_JOINTS,
    LEFT_TOOL_FRAME,
    RIGHT_ARM_JOINTS,
    RIGHT_FINGER_JOINTS,
    RIGHT_TOOL_FRAME,
    SQUAT_JOINT,
    WAIST_JOINTS,
    add_humanoid,
)
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import add_shelf
from shelfpick.planning.grasp import GraspDecision
from shelfpick.planning.reach_seeds import aligned_arm_seed, forward_arm_seed

REACH_INFEASIBLE = "reach_infeasible"

ARM_JOINTS = {"left": LEFT_ARM_JOINTS, "right": RIGHT_ARM_JOINTS}
FINGER_JOINTS = {"left": LEFT_FINGER_JOINTS, "right": RIGHT_FINGER_JOINTS}
TOOL_FRAMES = {"left": LEFT_TOOL_FRAME, "right": RIGHT_TOOL_FRAME}

class ReachPlanError(RuntimeError):
    """The reach cannot be planned.

    Attributes:
        reason: The failure reason the controller reports (``reach_infeasible``).
        detail: What failed (which posture, the solver's result, the target).
        candidates: The grasp candidates tried before the plan failed (``GraspCandidate``s).
    """

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail
        self.candidates: list = []


@dataclasses.dataclass
class ReachConfig:
    """Tunable numbers of the reach IK.

    Attributes:
        position_tolerance_m: Half-size of the box the tool's origin must reach.
        orientation_tolerance_rad: Largest angle between the tool's and the target's orientation.
        min_distance_to_shelf_m: Smallest distance between robot and shelf geometry.
        influence_distance_m: Pairs farther apart than this are not evaluated.
        max_base_step_m: How far the base may step (in x and y) from where it stands.
        base_motion_weight: Cost weight of base motion (steps are expensive).
        joint_motion_weight: Cost weight of the moving joints' change.
        num_approach_waypoints: Intermediate postures on the straight line into the bin.
        max_seeds: How many initial guesses a posture is tried from before it is infeasible.
    """

    position_tolerance_m: float = 0.002
    orientation_tolerance_rad: float = 0.03
    min_distance_to_shelf_m: float = 0.004
    influence_distance_m: float = 0.05
    max_base_step_m: float = 0.6
    base_motion_weight: float = 5.0
    joint_motion_weight: float = 0.5
    num_approach_waypoints: int = 2
    max_seeds: int = 3

    def validate(self, prefix: str = "ReachConfig") -> None:
        """Raises ValueError naming the first bad field and its value.

        Args:
            prefix: How the message names this config (e.g. ``"controller.reach"``).
        """
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{field.name} must be >= 0, got {value!r}")
        if self.max_seeds < 1:
            raise ValueError(f"{prefix}.max_seeds must be >= 1, got {self.max_seeds!r}")


@dataclasses.dataclass
class PlanningModel:
    """The humanoid, the shelf at its estimated pose and the tote, for IK and the path check
    (positions = the humanoid's).

    Attributes:
        diagram: Plant + SceneGraph (collision queries need the SceneGraph).
        plant: The planning plant; its positions are exactly the humanoid's.
        humanoid: The humanoid's instance.
        X_WShelf: The shelf pose the model was built with.
        context: A diagram context; IK programs use its plant context.
        scene_graph: The model's SceneGraph (its context's collision filters).
        tote_geometries: The tote's collision geometries (empty without an ordered place).
            Every query sees them against the chest and the head (a squat or a step
            toward a low bin beside the tote must not drive the chest into it); against an arm
            only inside :meth:`tote_checked_for`.
    """

    diagram: Diagram
    plant: MultibodyPlant
    humanoid: ModelInstanceIndex
    X_WShelf: RigidTransform
    context: Context
    scene_graph: SceneGraph | None = None
    tote_geometries: tuple = ()

    def plant_context(self) -> Context:
        return self.plant.GetMyMutableContextFromRoot(self.context)

    def _filter_manager(self):
        return self.scene_graph.collision_filter_manager(
            self.scene_graph.GetMyMutableContextFromRoot(self.context)
        )

    @contextlib.contextmanager
    def tote_checked_for(self, arm: str):
        """Within it, collision queries on the model also see the tote against ``arm``'s links.
        Outside it the tote is filtered out against the arms: the reach IK keeps the postures
        clear of the shelf, and the other arm, hanging still beside the tote, is not what the
        plan moves."""
        if not self.tote_geometries:
            yield
            return
        declaration = CollisionFilterDeclaration().AllowBetween(
            GeometrySet(list(self.tote_geometries)),
            GeometrySet(humanoid_geometries(self.plant, self.humanoid, f"{arm}_")),
        )
        manager = self._filter_manager()
        transient = manager.ApplyTransient(declaration)
        try:
            yield
        finally:
            manager.RemoveDeclaration(transient)

    def joint_index(self, joint_name: str) -> int:
        """Returns the position index of a one-dof joint."""
        return self.plant.GetJointByName(joint_name, self.humanoid).position_start()

    def tool_pose(self, q: np.ndarray, arm: str) -> RigidTransform:
        """Returns X_WTool of ``arm`` at humanoid positions ``q``."""
        context = self.plant_context()
        self.plant.SetPositions(context, np.asarray(q, dtype=float))
        frame = self.plant.GetFrameByName(TOOL_FRAMES[arm], self.humanoid)
        return frame.CalcPoseInWorld(context)


def build_planning_model(
    X_WShelf: RigidTransform, ordered_place: OrderedPlace | None = None
) -> PlanningModel:
    """Builds the planning model with the shelf welded at the estimated ``X_WShelf`` and, given
    ``ordered_place``, the tote's walls and bottom (the robot knows where its tote stands),
    which collision queries see against the arms only inside
    :meth:`PlanningModel.tote_checked_for`."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    humanoid = add_humanoid(plant)
    add_shelf(plant, X_WShelf)
    tote = []
    if ordered_place is not None:
        for name, (size, p_WBox) in ordered_place.wall_boxes_W().items():
            tote.append(plant.RegisterCollisionGeometry(
                plant.world_body(), RigidTransform(p_WBox), Box(*size), name,
                ProximityProperties(),
            ))
    plant.Finalize()
    if plant.num_positions() != plant.num_positions(humanoid):
        raise RuntimeError("the planning model's positions must be the humanoid's only")
    diagram = builder.Build()
    model = PlanningModel(
        diagram=diagram,
        plant=plant,
        humanoid=humanoid,
        X_WShelf=X_WShelf,
        context=diagram.CreateDefaultContext(),
        scene_graph=scene_graph,
        tote_geometries=tuple(tote),
    )
    if tote:
        arms = humanoid_geometries(plant, humanoid, "left_") + humanoid_geometries(
            plant, humanoid, "right_"
        )
        model._filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(tote), GeometrySet(arms)
        ))
    return model


def humanoid_geometries(
    plant: MultibodyPlant, humanoid: ModelInstanceIndex, body_prefix: str = ""
) -> list:
    """The collision geometries of the humanoid's bodies whose names start with
    ``body_prefix`` (all of them by default; ``"left_"``: the left arm and hand)."""
    return [
        geometry
        for index in plant.GetBodyIndices(humanoid)
        if plant.get_body(index).name().startswith(body_prefix)
        for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(index))
    ]


@dataclasses.dataclass
class ReachPlan:
    """The postures of one pick (humanoid positions, planning-model order = instance order).

    Attributes:
        arm: The arm used.
        grasp: The grasp decision the plan realizes.
        q_pregrasp: Tool outside the bin, lifted, fingers open.
        q_approach: Postures on the way in (the last one is above the grasp, inside the bin).
        q_grasp: Tool at the grasp pose.
        q_lift: Tool lifted inside the bin (same as the last approach posture).
        q_retract: Tool back outside the bin, lifted (the pre-grasp posture).
        q_place: Tool over the tote.
        candidates: The grasp candidates considered (``GraspCandidate``s, with what happened to
            each tried); empty when the grasp came from the segment alone.
        raise_first: Positions (planning-model indices) that the arm's raise from the starting
            posture moves before the others (empty: all together); set when the straight raise
            would sweep the hand through something beside the robot (the tote).
    """

    arm: str
    grasp: GraspDecision
    q_pregrasp: np.ndarray
    q_approach: list[np.ndarray]
    q_grasp: np.ndarray
    q_lift: np.ndarray
    q_retract: np.ndarray
    q_place: np.ndarray
    candidates: list = dataclasses.field(default_factory=list)
    raise_first: tuple[int, ...] = ()


def _free_joints(arm: str, move_base: bool, move_torso: bool = True) -> list[str]:
    joints = list(ARM_JOINTS[arm])
    if move_torso:
        joints += [SQUAT_JOINT, *WAIST_JOINTS]
    if move_base:
        joints += list(BASE_JOINTS[:2])
    return joints


def free_joint_bounds(
    model: PlanningModel, q_current: np.ndarray, free: list[str], max_base_step_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Returns the ``(lower, upper)`` position bounds of an IK: the ``free`` joints within their
    limits (the base within ``max_base_step_m`` of where it stands and a quarter turn either
    way), every other joint fixed at ``q_current``."""
    plant = model.plant
    lower = np.array(q_current)
    upper = np.array(q_current)
    for name in free:
        index = model.joint_index(name)
        joint = plant.GetJointByName(name, model.humanoid)
        lower[index] = joint.position_lower_limits()[0]
        upper[index] = joint.position_upper_limits()[0]
        if name in BASE_JOINTS[:2]:
            lower[index] = q_current[index] - max_base_step_m
            upper[index] = q_current[index] + max_base_step_m
        if name == BASE_JOINTS[2]:
            lower[index] = q_current[index] - np.pi / 2
            upper[index] = q_current[index] + np.pi / 2
    return lower, upper


def motion_cost_weights(model: PlanningModel, free: list[str], config: ReachConfig) -> np.ndarray:
    """Returns the diagonal of the cost on the change from the current posture: the moving
    joints at ``joint_motion_weight``, a moving base at ``base_motion_weight``, the rest 0."""
    weights = np.zeros(model.plant.num_positions())
    weights[np.array([model.joint_index(name) for name in free])] = config.joint_motion_weight
    for name in BASE_JOINTS:
        if name in free:
            weights[model.joint_index(name)] = config.base_motion_weight
    return weights


def _solve_ik(
    model: PlanningModel,
    arm: str,
    R_WTool: RotationMatrix,
    p_WTool: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    cost: tuple[np.ndarray, np.ndarray],
    seed: np.ndarray,
    config: ReachConfig,
    avoid_shelf: bool,
):
    """Solves one IK program from ``seed``; ``cost`` is (weights, q_nominal). Returns the
    MathematicalProgramResult and the decision variables."""
    plant = model.plant
    tool_frame = plant.GetFrameByName(TOOL_FRAMES[arm], model.humanoid)
    tolerance = np.full(3, config.position_tolerance_m)
    ik = InverseKinematics(plant, model.plant_context(), with_joint_limits=False)
    q = ik.q()
    prog = ik.get_mutable_prog()
    prog.AddBoundingBoxConstraint(*bounds, q)
    ik.AddPositionConstraint(
        tool_frame, np.zeros(3), plant.world_frame(), p_WTool - tolerance, p_WTool + tolerance
    )
    ik.AddOrientationConstraint(
        plant.world_frame(),
        R_WTool,
        tool_frame,
        RotationMatrix(),
        config.orientation_tolerance_rad,
    )
    if avoid_shelf:
        ik.AddMinimumDistanceLowerBoundConstraint(
            config.min_distance_to_shelf_m, config.influence_distance_m
        )
    weights, q_nominal = cost
    prog.AddQuadraticErrorCost(np.diag(weights), q_nominal, q)
    prog.SetInitialGuess(q, seed)
    result = _SOLVER.Solve(prog, seed, None) if _SOLVER is not None else Solve(prog, seed)
    return result, q


def solve_tool_pose(
    model: PlanningModel,
    q_current: np.ndarray,
    arm: str,
    X_WToolDesired: RigidTransform,
    config: ReachConfig | None = None,
    q_seeds: list[np.ndarray] | None = None,
    move_base: bool = True,
    base_yaw_free: bool = False,
    what: str = "tool pose",
    avoid_shelf: bool = True,
    move_torso: bool = True,
    allow_flip: bool = True,
) -> np.ndarray:
    """Solves for a posture with the tool of ``arm`` at ``X_WToolDesired``.

    Args:
        model: The planning model.
        q_current: The robot's posture now: joints that do not move keep these values, and the
            cost pulls toward them.
        arm: ``"left"`` or ``"right"``.
        X_WToolDesired: The tool's desired pose; +y may point either way (the gripper is
            symmetric), so the flipped orientation is tried too.
        config: Tolerances and weights.
        q_seeds: Initial guesses, tried in order (default: the current posture with the arm
            raised forward, then the current posture).
        move_base: Let the base step in x and y (within ``max_base_step_m``).
        base_yaw_free: Let the base turn as well (for the place).
        what: Names the posture in errors.
        avoid_shelf: Keep ``min_distance_to_shelf_m`` from the shelf.
        move_torso: Let the squat and the waist move (else only the arm, and the base when
            ``move_base``); the torso lifts above standing tall only when no posture without
            the lift is feasible.
        allow_flip: Try the orientation turned half about the tool's z too.

    Returns:
        The posture: of the feasible solutions (the first feasible seed per orientation), the
        cheapest.

    Raises:
        ValueError: for an unknown arm or a wrong-sized ``q_current``.
        ReachPlanError: ``reach_infeasible`` when no seed gives a feasible solution.
    """
    config = config or ReachConfig()
    config.validate()
    if arm not in ARM_JOINTS:
        raise ValueError(f"arm must be 'left' or 'right', got {arm!r}")
    q_current = np.asarray(q_current, dtype=float)
    if q_current.shape != (model.plant.num_positions(),):
        raise ValueError(
            f"q_current must have shape ({model.plant.num_positions()},), got {q_current.shape}"
        )
    free = _free_joints(arm, move_base, move_torso)
    if base_yaw_free:
        free.append(BASE_JOINTS[2])
    lower, upper = free_joint_bounds(model, q_current, free, config.max_base_step_m)
    cost = (motion_cost_weights(model, free, config), q_current)
    if q_seeds is None:
        q_seeds = [forward_arm_seed(model, q_current, arm), q_current]

    p_W = X_WToolDesired.translation()
    best = None
    failures = []
    for bounds in _torso_lift_stages(model, q_current, lower, upper, move_torso):
        seeds = [np.clip(np.asarray(seed, dtype=float), *bounds) for seed in q_seeds]
        for R_WTool in _orientations(X_WToolDesired, allow_flip):
            for seed in seeds[: config.max_seeds]:
                result, q = _solve_ik(
                    model, arm, R_WTool, p_W, bounds, cost, seed, config, avoid_shelf
                )
                if result.is_success():
                    if best is None or result.get_optimal_cost() < best[0]:
                        best = (result.get_optimal_cost(), result.GetSolution(q))
                    break
                failures.append(str(result.get_solution_result()))
        if best is not None:
            break
    if best is None:
        raise ReachPlanError(
            REACH_INFEASIBLE,
            f"IK for the {arm} arm's {what} at p_W = {np.round(p_W, 4).tolist()} failed "
            f"({', '.join(sorted(set(failures)))})",
        )
    return best[1]


def _torso_lift_stages(
    model: PlanningModel, q_current: np.ndarray, lower: np.ndarray, upper: np.ndarray,
    move_torso: bool,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The IK's bounds to try in order: the torso no higher than standing tall (or than it is
    already lifted) first, then the whole lift. Lifting is slow (the joint's speed limit) and
    raises the arm the controller tracks, so it is used only where the hand cannot reach
    without it (the rows above the shoulders)."""
    if not move_torso:
        return [(lower, upper)]
    index = model.joint_index(SQUAT_JOINT)
    standing_m = min(upper[index], max(0.0, q_current[index]))
    if upper[index] <= standing_m:
        return [(lower, upper)]
    capped = np.array(upper)
    capped[index] = standing_m
    return [(lower, capped), (lower, upper)]


def _orientations(X_WToolDesired: RigidTransform, allow_flip: bool) -> list[RotationMatrix]:
    """The desired orientation, and (``allow_flip``) it turned half about the tool's z."""
    R = X_WToolDesired.rotation()
    return [R, R @ RotationMatrix.MakeZRotation(np.pi)] if allow_flip else [R]


_SOLVER = SnoptSolver() if SnoptSolver().available() and SnoptSolver().enabled() else None


__all__ = [
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "HEAD_JOINTS",
    "PlanningModel",
    "REACH_INFEASIBLE",
    "ReachConfig",
    "ReachPlan",
    "ReachPlanError",
    "TOOL_FRAMES",
    "build_planning_model",
    "aligned_arm_seed",
    "forward_arm_seed",
    "free_joint_bounds",
    "motion_cost_weights",
    "solve_tool_pose",
]
