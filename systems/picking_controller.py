"""PickingController: the pick's state machine as one LeafSystem.

Modes (a :class:`PickMode` in abstract state)::

    LOCALIZE_SHELF -> LOOK_AROUND -> PLAN_REACH -> APPROACH -> GRASP -> LIFT -> RETRACT -> PLACE
    -> DONE, or FAILED with a reason (shelf_not_found, target_not_found, reach_infeasible,
    grasp_failed, dropped)

* LOCALIZE_SHELF: look at the shelf's checkerboard (views aimed with a prior shelf pose) until
  the ShelfLocalizer's ``shelf_status`` says it has an estimate.
* LOOK_AROUND: for each viewpoint (planned from the *estimated* shelf pose): move, settle,
  capture (``capturing`` is 1 and ``view_index`` names the view; the map fusion gates on the
  camera being still).
* PLAN_REACH: the target's voxels (``target_points_W``, ``centroid_W``) -> grasp decision ->
  reach IK on a planning model with the estimated shelf.
* APPROACH / GRASP / LIFT / RETRACT / PLACE: joint trajectories; the fingers close past the
  item's faces so the PD squeezes; grip is judged from the robot's own finger joints only: fully
  closed after closing = nothing held (``grasp_failed``), closing further while carrying = the
  item slipped out: while lifting or retracting (back into its bin) open, go back to the grasp
  pose and grasp again (``drop_retries`` times, once by default), then ``dropped``; on the way
  to the tote ``dropped`` at once.

Inputs: ``humanoid_state`` ([q, v] of the humanoid), ``X_WShelf`` (RigidTransform) and
``shelf_status`` (any object with a ``source`` attribute, e.g. ``ShelfLocalizerStatus``),
``centroid_W`` (3-vector, NaN when unknown), ``target_points_W`` ((N, 3) array),
``fusion_stats`` (any object; read only for the record). It never reads true item poses.

Outputs: ``humanoid_desired_state`` ([q_d, v_d] in actuator order for the plant's PD),
``gripper_command`` (the picking arm's per-finger opening target, m), ``mode`` (PickMode),
``mode_index`` (its value as a 1-vector, for logging), ``failure_reason`` (str, "" unless
FAILED), ``view_index`` (1-vector: the look-around view, -1 outside it), ``capturing``
(1-vector: 1 while a view is being captured), ``clip_box`` (the target bin's ``BinBox`` in
world from the latched shelf estimate, None before localization: the map fusion's clip box, so the
localizer need not re-detect the board in views that do not see it).

Persistent data (the current trajectory, phase start times, view index, the plan) is abstract
state changed only by a periodic unrestricted update; the Calc methods are pure functions of the
context.
"""

from __future__ import annotations

import copy
import dataclasses
import enum

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State
from pydrake.trajectories import PiecewisePolynomial

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    GRIPPER_OPEN_M,
    LEFT_FINGER_JOINTS,
    RIGHT_FINGER_JOINTS,
    add_humanoid,
    desired_state_from_positions,
    positions_from_joint_values,
)
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp import (
    GraspConfig,
    GraspDecisionError,
    decide_grasp,
    place_tool_position_W,
)
from shelfpick.planning.look_around import (
    LocalizationViewsConfig,
    LookAroundConfig,
    Viewpoint,
    localization_viewpoints,
    look_around_viewpoints,
)
from shelfpick.planning.reach import (
    REACH_INFEASIBLE,
    ReachConfig,
    ReachPlan,
    ReachPlanError,
    build_planning_model,
    plan_reach,
)
from shelfpick.planning.trajectories import joint_trajectory


class PickMode(enum.Enum):
    LOCALIZE_SHELF = 0
    LOOK_AROUND = 1
    PLAN_REACH = 2
    APPROACH = 3
    GRASP = 4
    LIFT = 5
    RETRACT = 6
    PLACE = 7
    DONE = 8
    FAILED = 9


SHELF_NOT_FOUND = "shelf_not_found"
TARGET_NOT_FOUND = "target_not_found"
GRASP_FAILED = "grasp_failed"
DROPPED = "dropped"
FAILURE_REASONS = (SHELF_NOT_FOUND, TARGET_NOT_FOUND, REACH_INFEASIBLE, GRASP_FAILED, DROPPED)

_FINGERS = {"left": LEFT_FINGER_JOINTS, "right": RIGHT_FINGER_JOINTS}


@dataclasses.dataclass
class PickingControllerConfig:
    """What the controller needs to know about the task (none of it ground truth).

    Attributes:
        target_bin: The bin the order names.
        p_WToteBottom_m: The ordered place's tote (the order says where to put the item).
        tote_size_m: Its outer size.
        X_WShelf_prior: The nominal shelf layout, only to aim the localization views.
        localize_shelf: Look at the checkerboard first; when False the ``X_WShelf`` input is used
            as is (a test harness or a fixed shelf).
        localization_views: Where the localization looks.
        look_around: The look-around viewpoints; ``None`` skips the look-around (harness).
        settle_before_view_s: Time at a viewpoint before capturing.
        capture_s: How long each view is captured.
        speed_fraction: The fraction of the joint velocity limits trajectories use.
        close_s: Time to close the fingers.
        grip_check_s: Hold after closing before the grip is judged.
        release_s: Time to open the fingers over the tote, and wait.
        empty_gap_m: A finger gap (both fingers) below this after closing means nothing is held.
        drop_gap_m: The gap closing this much while carrying means the item slipped out. A
            firm grip on a compliant item settles by up to ~13 mm while it is carried (measured
            on the tee shirt: 166.4 -> 153.3 mm with the item still held), so this is well above.
        drop_retries: How many times an item that slipped out while lifting or retracting (so it
            fell back into its bin) is grasped again (from the same plan: the fingers open, the
            hand goes back to the grasp pose, closes and lifts) before the pick fails as
            ``dropped``. A slip on the way to the tote is ``dropped`` at once: the item is no
            longer where the plan grasps.
        update_period_s: The state machine's period.
        grasp: Grasp decision numbers.
        reach: Reach IK numbers.
    """

    target_bin: str = "bin_H"
    p_WToteBottom_m: list[float] = dataclasses.field(default_factory=lambda: [1.0, -0.6, 0.7])
    tote_size_m: list[float] = dataclasses.field(default_factory=lambda: [0.3, 0.4, 0.12])
    X_WShelf_prior: RigidTransform = dataclasses.field(default_factory=RigidTransform)
    localize_shelf: bool = True
    localization_views: LocalizationViewsConfig = dataclasses.field(
        default_factory=LocalizationViewsConfig
    )
    look_around: LookAroundConfig | None = dataclasses.field(default_factory=LookAroundConfig)
    settle_before_view_s: float = 1.0
    capture_s: float = 0.4
    speed_fraction: float = 0.4
    close_s: float = 0.8
    grip_check_s: float = 0.4
    release_s: float = 1.0
    empty_gap_m: float = 0.008
    drop_gap_m: float = 0.025
    drop_retries: int = 1
    update_period_s: float = 0.01
    grasp: GraspConfig = dataclasses.field(default_factory=GraspConfig)
    reach: ReachConfig = dataclasses.field(default_factory=ReachConfig)

    def validate(self) -> None:
        """Raises ValueError naming the first bad field."""
        for name in (
            "settle_before_view_s",
            "capture_s",
            "close_s",
            "grip_check_s",
            "release_s",
            "empty_gap_m",
            "drop_gap_m",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"PickingControllerConfig.{name} must be >= 0, got {value!r}")
        for name in ("speed_fraction", "update_period_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"PickingControllerConfig.{name} must be > 0, got {value!r}")
        if isinstance(self.drop_retries, bool) or int(self.drop_retries) != self.drop_retries or (
            self.drop_retries < 0
        ):
            raise ValueError(
                "PickingControllerConfig.drop_retries must be an integer >= 0, got "
                f"{self.drop_retries!r}"
            )
        if self.speed_fraction > 1:
            raise ValueError(
                f"PickingControllerConfig.speed_fraction must be <= 1, got {self.speed_fraction}"
            )
        if len(self.p_WToteBottom_m) != 3 or len(self.tote_size_m) != 3:
            raise ValueError(
                "PickingControllerConfig.p_WToteBottom_m and tote_size_m need 3 numbers, got "
                f"{self.p_WToteBottom_m!r} and {self.tote_size_m!r}"
            )


@dataclasses.dataclass
class _Memory:
    """The controller's abstract state (copied on every update)."""

    mode: PickMode = PickMode.LOCALIZE_SHELF
    failure_reason: str = ""
    failure_detail: str = ""
    started: bool = False
    trajectory: PiecewisePolynomial | None = None
    phase: str = "move"
    phase_start_s: float = 0.0
    views: list[Viewpoint] = dataclasses.field(default_factory=list)
    view_index: int = -1
    status_checked: bool = False
    X_WShelf: RigidTransform | None = None
    plan: ReachPlan | None = None
    arm: str = "left"
    gripper_m: float = GRIPPER_OPEN_M
    gripper_from_m: float = GRIPPER_OPEN_M
    gripper_to_m: float = GRIPPER_OPEN_M
    gripper_ramp_start_s: float = 0.0
    gripper_ramp_s: float = 0.0
    grip_gap_m: float = float("nan")
    drop_retries_used: int = 0
    first_drop_detail: str = ""
    log: list[tuple[float, str]] = dataclasses.field(default_factory=list)


class PickingController(LeafSystem):
    """The pick's state machine (see the module docstring).

    Args:
        config: The task and the controller's numbers.
        plant: Optional: a finalized plant holding the humanoid, only for its *model* (joint
            order, limits); a humanoid-only plant is built when omitted.
    """

    def __init__(self, config: PickingControllerConfig, plant: MultibodyPlant | None = None):
        super().__init__()
        config.validate()
        self._config = config
        if plant is None:
            plant = MultibodyPlant(0.0)
            add_humanoid(plant)
            plant.Finalize()
        self._plant = plant
        self._humanoid = plant.GetModelInstanceByName("humanoid")
        self._num_q = plant.num_positions(self._humanoid)
        self._velocity_limits = np.asarray(plant.GetVelocityUpperLimits())[
            plant.GetVelocitiesFromArray(
                self._humanoid, np.arange(plant.num_velocities(), dtype=float)
            ).astype(int)
        ]
        self._index = {
            plant.get_joint(j).name(): k for k, j in enumerate(self._instance_joint_indices())
        }

        self._state_port = self.DeclareVectorInputPort("humanoid_state", 2 * self._num_q)
        self._X_WShelf_port = self.DeclareAbstractInputPort(
            "X_WShelf", AbstractValue.Make(RigidTransform())
        )
        self._shelf_status_port = self.DeclareAbstractInputPort("shelf_status", Value[object](None))
        self._centroid_port = self.DeclareVectorInputPort("centroid_W", 3)
        self._points_port = self.DeclareAbstractInputPort(
            "target_points_W", Value[object](np.zeros((0, 3)))
        )
        self._stats_port = self.DeclareAbstractInputPort("fusion_stats", Value[object](None))

        self._memory_index = self.DeclareAbstractState(Value[object](_Memory()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.update_period_s, 0.0, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)

        num_actuated = len(plant.GetJointActuatorIndices(self._humanoid))
        self.DeclareVectorOutputPort(
            "humanoid_desired_state", 2 * num_actuated, self._calc_desired_state
        )
        self.DeclareVectorOutputPort("gripper_command", 1, self._calc_gripper_command)
        self.DeclareAbstractOutputPort(
            "mode", lambda: AbstractValue.Make(PickMode.LOCALIZE_SHELF), self._calc_mode
        )
        self.DeclareVectorOutputPort("mode_index", 1, self._calc_mode_index)
        self.DeclareAbstractOutputPort(
            "failure_reason", lambda: AbstractValue.Make(""), self._calc_failure_reason
        )
        self.DeclareVectorOutputPort("view_index", 1, self._calc_view_index)
        self.DeclareVectorOutputPort("capturing", 1, self._calc_capturing)
        self.DeclareAbstractOutputPort("clip_box", lambda: Value[object](None), self._calc_clip_box)

    # ---- helpers ---------------------------------------------------------------------------

    def _instance_joint_indices(self):
        """Joint indices of the humanoid's one-dof joints in instance position order."""
        plant = self._plant
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(self._humanoid)]
        joints = [j for j in joints if j.num_positions() == 1]
        joints.sort(key=lambda j: j.position_start())
        return [j.index() for j in joints]

    def memory(self, context: Context) -> _Memory:
        """Returns the controller's state in ``context`` (read-only use)."""
        return context.get_abstract_state(self._memory_index).get_value()

    def joint_position_index(self, joint_name: str) -> int:
        """Returns the index of ``joint_name`` in the humanoid's q."""
        return self._index[joint_name]

    def _q_measured(self, context: Context) -> np.ndarray:
        return np.asarray(self._state_port.Eval(context))[: self._num_q]

    def _finger_gap(self, q: np.ndarray, arm: str) -> float:
        return float(sum(q[self._index[name]] for name in _FINGERS[arm]))

    def _trajectory(self, t: float, waypoints: list[np.ndarray]) -> PiecewisePolynomial:
        return joint_trajectory(
            np.array(waypoints),
            self._velocity_limits,
            start_time_s=t,
            speed_fraction=self._config.speed_fraction,
        )

    def _posture_at(self, memory: _Memory, t: float) -> tuple[np.ndarray, np.ndarray]:
        trajectory = memory.trajectory
        t_clamped = min(max(t, trajectory.start_time()), trajectory.end_time())
        q = trajectory.value(t_clamped)[:, 0].copy()
        if trajectory.start_time() <= t <= trajectory.end_time() and (
            trajectory.end_time() > trajectory.start_time()
        ):
            v = trajectory.EvalDerivative(t_clamped, 1)[:, 0].copy()
        else:
            v = np.zeros_like(q)
        return q, v

    @staticmethod
    def _gripper_at(memory: _Memory, t: float) -> float:
        if memory.gripper_ramp_s <= 0:
            return memory.gripper_to_m
        s = np.clip((t - memory.gripper_ramp_start_s) / memory.gripper_ramp_s, 0.0, 1.0)
        return float((1 - s) * memory.gripper_from_m + s * memory.gripper_to_m)

    def _commanded_q(self, memory: _Memory, t: float) -> tuple[np.ndarray, np.ndarray]:
        q, v = self._posture_at(memory, t)
        if memory.plan is not None:
            gripper = self._gripper_at(memory, t)
            for name in _FINGERS[memory.arm]:
                q[self._index[name]] = gripper
                v[self._index[name]] = 0.0
        return q, v

    def _view_posture(self, q_base: np.ndarray, viewpoint: Viewpoint) -> np.ndarray:
        return positions_from_joint_values(
            self._plant, self._humanoid, viewpoint.joint_values(), q_base
        )

    # ---- the state machine -------------------------------------------------------------------

    def _update(self, context: Context, state: State) -> None:
        memory = copy.copy(self.memory(context))
        memory.log = list(memory.log)
        t = context.get_time()
        q = self._q_measured(context)
        if not memory.started:
            memory.started = True
            memory.trajectory = self._trajectory(t, [q, q])
            memory.phase_start_s = t
            if self._config.localize_shelf:
                memory.views = localization_viewpoints(
                    self._plant,
                    self._humanoid,
                    q,
                    self._config.X_WShelf_prior,
                    self._config.localization_views,
                )
                self._start_view(memory, t, 0)
            else:
                memory.X_WShelf = self._X_WShelf_port.Eval(context)
                self._enter_look_around(memory, t)
        else:
            self._step(context, memory, t, q)
        state.get_mutable_abstract_state(self._memory_index).set_value(memory)

    def _set_mode(self, memory: _Memory, t: float, mode: PickMode) -> None:
        memory.mode = mode
        memory.phase_start_s = t
        memory.log.append((t, mode.name))

    def _fail(self, memory: _Memory, t: float, reason: str, detail: str) -> None:
        q, _ = self._commanded_q(memory, t)
        memory.trajectory = self._trajectory(t, [q, q])
        memory.failure_reason = reason
        memory.failure_detail = detail
        self._set_mode(memory, t, PickMode.FAILED)

    def _start_view(self, memory: _Memory, t: float, index: int) -> None:
        q_now, _ = self._commanded_q(memory, t)
        memory.view_index = index
        memory.status_checked = False
        memory.phase = "move"
        memory.phase_start_s = t
        memory.trajectory = self._trajectory(
            t, [q_now, self._view_posture(q_now, memory.views[index])]
        )

    def _enter_look_around(self, memory: _Memory, t: float) -> None:
        self._set_mode(memory, t, PickMode.LOOK_AROUND)
        if self._config.look_around is None:
            memory.views = []
            memory.view_index = -1
            self._set_mode(memory, t, PickMode.PLAN_REACH)
            return
        q_now, _ = self._commanded_q(memory, t)
        memory.views = look_around_viewpoints(
            self._plant,
            self._humanoid,
            q_now,
            memory.X_WShelf,
            self._config.target_bin,
            self._config.look_around,
        )
        self._start_view(memory, t, 0)

    def _view_phase(self, memory: _Memory, t: float) -> str:
        """Advances move -> settle -> capture; returns the phase just finished ('' if none)."""
        config = self._config
        if memory.phase == "move" and t >= memory.trajectory.end_time():
            memory.phase, memory.phase_start_s = "settle", t
        elif memory.phase == "settle" and t >= memory.phase_start_s + config.settle_before_view_s:
            memory.phase, memory.phase_start_s = "capture", t
        elif memory.phase == "capture" and t >= memory.phase_start_s + config.capture_s:
            return "capture"
        return ""

    def _step(self, context: Context, memory: _Memory, t: float, q: np.ndarray) -> None:
        config = self._config
        mode = memory.mode
        if mode == PickMode.LOCALIZE_SHELF:
            finished = self._view_phase(memory, t)
            if memory.phase == "capture" and not memory.status_checked:
                # Once per view, when the camera has settled: each evaluation may render a frame
                # and search it for the board.
                memory.status_checked = True
                status = self._shelf_status_port.Eval(context)
                if getattr(status, "source", "none") in ("frame", "held"):
                    memory.X_WShelf = self._X_WShelf_port.Eval(context)
                    memory.log.append((t, f"shelf localized in view {memory.view_index}"))
                    self._enter_look_around(memory, t)
                    return
            if finished == "capture":
                if memory.view_index + 1 < len(memory.views):
                    self._start_view(memory, t, memory.view_index + 1)
                else:
                    self._fail(
                        memory,
                        t,
                        SHELF_NOT_FOUND,
                        f"no estimate after {len(memory.views)} localization views",
                    )
        elif mode == PickMode.LOOK_AROUND:
            if self._view_phase(memory, t) == "capture":
                if memory.view_index + 1 < len(memory.views):
                    self._start_view(memory, t, memory.view_index + 1)
                else:
                    memory.view_index = -1
                    memory.phase = "done"
                    self._set_mode(memory, t, PickMode.PLAN_REACH)
        elif mode == PickMode.PLAN_REACH:
            self._plan_reach(context, memory, t, q)
        elif mode == PickMode.APPROACH:
            if t >= memory.trajectory.end_time():
                self._set_mode(memory, t, PickMode.GRASP)
                memory.phase = "close"
                self._ramp_gripper(memory, t, memory.plan.grasp.finger_closed_m, config.close_s)
        elif mode == PickMode.GRASP:
            if t >= memory.phase_start_s + config.close_s + config.grip_check_s:
                gap = self._finger_gap(q, memory.arm)
                if gap < config.empty_gap_m:
                    empty = f"the fingers closed to a {gap * 1000:.1f} mm gap: nothing between them"
                    if memory.drop_retries_used:
                        # The item slipped out and the retry found nothing where it was.
                        self._fail(
                            memory,
                            t,
                            DROPPED,
                            f"{memory.first_drop_detail}; after {memory.drop_retries_used} "
                            f"retry grasp(s) {empty}",
                        )
                    else:
                        self._fail(memory, t, GRASP_FAILED, empty)
                    return
                memory.grip_gap_m = gap
                memory.log.append((t, f"grip gap {gap:.4f} m"))
                self._set_mode(memory, t, PickMode.LIFT)
                q_now, _ = self._commanded_q(memory, t)
                memory.trajectory = self._trajectory(t, [q_now, memory.plan.q_lift])
        elif mode in (PickMode.LIFT, PickMode.RETRACT) or (
            mode == PickMode.PLACE and memory.phase == "carry"
        ):
            gap = self._finger_gap(q, memory.arm)
            if gap < memory.grip_gap_m - config.drop_gap_m or gap < config.empty_gap_m:
                detail = (
                    f"the finger gap closed from {memory.grip_gap_m * 1000:.1f} to "
                    f"{gap * 1000:.1f} mm during {mode.name}"
                )
                if mode != PickMode.PLACE and memory.drop_retries_used < config.drop_retries:
                    self._retry_grasp(memory, t, mode, detail)
                else:
                    if memory.drop_retries_used:
                        detail = (
                            f"{memory.first_drop_detail}; after {memory.drop_retries_used} "
                            f"retry grasp(s) {detail}"
                        )
                    self._fail(memory, t, DROPPED, detail)
                return
            if t < memory.trajectory.end_time():
                return
            q_now, _ = self._commanded_q(memory, t)
            plan = memory.plan
            if mode == PickMode.LIFT:
                self._set_mode(memory, t, PickMode.RETRACT)
                memory.trajectory = self._trajectory(
                    t, [q_now, *reversed(plan.q_approach[:-1]), plan.q_retract]
                )
            elif mode == PickMode.RETRACT:
                self._set_mode(memory, t, PickMode.PLACE)
                memory.phase = "carry"
                q_step_back = np.array(plan.q_retract)
                for name in BASE_JOINTS:
                    q_step_back[self._index[name]] = plan.q_place[self._index[name]]
                memory.trajectory = self._trajectory(t, [q_now, q_step_back, plan.q_place])
            else:
                memory.phase = "release"
                memory.phase_start_s = t
                self._ramp_gripper(memory, t, plan.grasp.finger_open_m, config.release_s / 2)
        elif mode == PickMode.PLACE and memory.phase == "release":
            if t >= memory.phase_start_s + config.release_s:
                self._set_mode(memory, t, PickMode.DONE)

    def _retry_grasp(self, memory: _Memory, t: float, mode: PickMode, detail: str) -> None:
        """The item slipped out (the robot felt its fingers close): open, go back to the grasp
        pose of the same plan along the way the hand came, and grasp again."""
        memory.drop_retries_used += 1
        if not memory.first_drop_detail:
            memory.first_drop_detail = detail
        memory.log.append(
            (t, f"slipped: {detail}; retry {memory.drop_retries_used} of "
                f"{self._config.drop_retries}")
        )
        plan = memory.plan
        q_now, _ = self._commanded_q(memory, t)
        if mode == PickMode.LIFT:
            waypoints = [q_now, plan.q_grasp]  # straight back down
        else:  # RETRACT: back in along the way out
            waypoints = [q_now, *plan.q_approach, plan.q_grasp]
        self._set_mode(memory, t, PickMode.APPROACH)
        memory.phase = ""
        memory.trajectory = self._trajectory(t, waypoints)
        self._ramp_gripper(memory, t, plan.grasp.finger_open_m, self._config.close_s)

    def _ramp_gripper(self, memory: _Memory, t: float, target_m: float, duration_s: float):
        memory.gripper_from_m = self._gripper_at(memory, t)
        memory.gripper_to_m = float(target_m)
        memory.gripper_ramp_start_s = t
        memory.gripper_ramp_s = float(duration_s)

    def _plan_reach(self, context: Context, memory: _Memory, t: float, q: np.ndarray) -> None:
        config = self._config
        centroid_W = np.asarray(self._centroid_port.Eval(context), dtype=float)
        points_W = self._points_port.Eval(context)
        points_W = np.zeros((0, 3)) if points_W is None else np.asarray(points_W, dtype=float)
        if points_W.ndim != 2 or len(points_W) == 0 or not np.all(np.isfinite(centroid_W)):
            self._fail(
                memory,
                t,
                TARGET_NOT_FOUND,
                f"the map holds {len(points_W) if points_W.ndim == 2 else 0} target voxels",
            )
            return
        q_now, _ = self._commanded_q(memory, t)
        X_WBase = self._base_pose(q_now)
        try:
            grasp = decide_grasp(
                points_W,
                centroid_W,
                memory.X_WShelf,
                config.target_bin,
                X_WBase,
                config.grasp,
            )
            model = build_planning_model(memory.X_WShelf)
            p_WToolPlace = place_tool_position_W(
                np.asarray(config.p_WToteBottom_m),
                np.asarray(config.tote_size_m),
                grasp,
                config.grasp,
            )
            # From where the look-around left the robot (its last view); the head stays put.
            plan = plan_reach(model, q_now, grasp, p_WToolPlace, config.reach)
        except GraspDecisionError as error:
            self._fail(memory, t, REACH_INFEASIBLE, str(error))
            return
        except ReachPlanError as error:
            self._fail(memory, t, error.reason, error.detail)
            return
        memory.plan = plan
        memory.arm = plan.arm
        memory.gripper_from_m = memory.gripper_to_m = plan.grasp.finger_open_m
        memory.gripper_ramp_s = 0.0
        memory.log.append((t, f"plan: {plan.arm} arm, grasp at {grasp.X_WToolGrasp.translation()}"))
        self._set_mode(memory, t, PickMode.APPROACH)
        # Raise the arm before stepping toward the shelf, so the hand never sweeps into it.
        q_raise = np.array(plan.q_pregrasp)
        for name in BASE_JOINTS:
            q_raise[self._index[name]] = q_now[self._index[name]]
        memory.trajectory = self._trajectory(
            t, [q_now, q_raise, plan.q_pregrasp, *plan.q_approach, plan.q_grasp]
        )

    def _base_pose(self, q: np.ndarray) -> RigidTransform:
        from pydrake.math import RollPitchYaw

        x, y, yaw = (q[self._index[name]] for name in BASE_JOINTS)
        return RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [x, y, 0.0])

    # ---- outputs ----------------------------------------------------------------------------

    def _calc_desired_state(self, context: Context, output: BasicVector) -> None:
        memory = self.memory(context)
        if memory.trajectory is None:
            q = self._q_measured(context)
            output.SetFromVector(desired_state_from_positions(self._plant, self._humanoid, q))
            return
        q, v = self._commanded_q(memory, context.get_time())
        desired = desired_state_from_positions(self._plant, self._humanoid, q)
        v_desired = desired_state_from_positions(self._plant, self._humanoid, v)
        num = len(desired) // 2
        desired[num:] = v_desired[:num]
        output.SetFromVector(desired)

    def _calc_gripper_command(self, context: Context, output: BasicVector) -> None:
        memory = self.memory(context)
        output.SetAtIndex(0, self._gripper_at(memory, context.get_time()))

    def _calc_mode(self, context: Context, output) -> None:
        output.set_value(self.memory(context).mode)

    def _calc_mode_index(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, float(self.memory(context).mode.value))

    def _calc_failure_reason(self, context: Context, output) -> None:
        output.set_value(self.memory(context).failure_reason)

    def _calc_view_index(self, context: Context, output: BasicVector) -> None:
        memory = self.memory(context)
        index = memory.view_index if memory.mode == PickMode.LOOK_AROUND else -1
        output.SetAtIndex(0, float(index))

    def _calc_capturing(self, context: Context, output: BasicVector) -> None:
        memory = self.memory(context)
        capturing = memory.mode == PickMode.LOOK_AROUND and memory.phase == "capture"
        output.SetAtIndex(0, 1.0 if capturing else 0.0)

    def _calc_clip_box(self, context: Context, output) -> None:
        memory = self.memory(context)
        if memory.X_WShelf is None:
            output.set_value(None)
        else:
            output.set_value(bin_inner_box_W(self._config.target_bin, memory.X_WShelf))


__all__ = [
    "DROPPED",
    "FAILURE_REASONS",
    "GRASP_FAILED",
    "PickMode",
    "PickingController",
    "PickingControllerConfig",
    "SHELF_NOT_FOUND",
    "TARGET_NOT_FOUND",
]
