"""PickingController: the pick's state machine as one LeafSystem.

Modes (a :class:`PickMode` in abstract state)::

    LOCALIZE_SHELF -> LOOK_AROUND [-> DECLUTTER -> LOOK_AROUND] -> PLAN_REACH [-> NUDGE ->
    LOOK_AROUND -> PLAN_REACH] -> APPROACH -> GRASP
    -> LIFT -> RETRACT -> PLACE -> DONE, or FAILED with a reason (``FAILURE_REASONS``)

* LOCALIZE_SHELF: look at the shelf's checkerboard until ``shelf_status`` has an estimate.
* LOOK_AROUND: per viewpoint (from the *estimated* shelf): move, settle, capture (a
  :class:`ViewPhase`; the map fusion gates on the camera being still). ``look_around.mode``
  ``fixed`` visits the paper's views in order; ``active`` chooses each next view from the map
  (``map``) and stops when the target is known (:mod:`shelfpick.systems.active_look`).
* DECLUTTER (active mode, the target not found): the item hiding the most of the unseen bin is
  moved aside within the bin, then the look-around starts again
  (:mod:`shelfpick.systems.declutter_handlers`).
* NUDGE (no grasp planned on a target by a side wall): the closed fingertips drag it away from
  the wall by its top, then the robot looks around again on a new map and plans once more
  (:mod:`shelfpick.systems.nudge_handlers`).
* PLAN_REACH: the grasp candidates on the target's fitted model (``target_fit``, with the other
  items' voxels ``obstacle_points_W``), else the segment (``target_points_W``, ``centroid_W``),
  through the reach IK on a planning model with the estimated shelf (``planning/pick_plan.py``).
* APPROACH / GRASP / LIFT / RETRACT / PLACE (carry, release, check: a :class:`PlacePhase`):
  joint trajectories; the grip is judged from the finger joints: closed to nothing
  (``grasp_failed``), stopped wider than the fitted item (``grasp_failed``), closing further
  while carrying (grasp again ``drop_retries`` times, then ``dropped``). After the release the
  arm withdraws and the head camera looks into the tote (``pixels_in_tote``): DONE only when
  something lies there, else ``place_failed``. A failed grasp backs out and plans the next
  candidate (``max_grasp_attempts``); when its hand touched the bin's contents, the robot looks
  around again first (``max_relooks``: PLAN_REACH -> LOOK_AROUND -> PLAN_REACH).

Inputs: ``humanoid_state``, ``X_WShelf``, ``shelf_status`` (with a ``source`` attribute),
``centroid_W``, ``target_points_W``, ``fusion_stats`` (unread); optional ``target_fit`` (a
``ModelFit``), ``obstacle_points_W``, ``map`` (the ``LabelOccupancyMap``, needed by the active
look-around) and ``pixels_in_tote`` (2-vector). It never reads true item poses.

Outputs: ``humanoid_desired_state`` ([q_d, v_d] in actuator order), ``gripper_command`` (per-finger
opening, m), ``mode``, ``mode_index``, ``failure_reason``, ``view_index`` (-1 outside the
look-around), ``capturing``, ``clip_box`` (the target bin's ``BinBox`` from the latched shelf
estimate: the map fusion's clip box), ``map_epoch`` (the looks around again so far: the map
fusion's ``map_epoch``).

Persistent data (a :class:`PickMemory`) is abstract state changed only by a periodic unrestricted
update, which dispatches to one handler per mode; the Calc methods are pure functions of the
context.
"""

import copy

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State
from pydrake.trajectories import PiecewisePolynomial

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    HEAD_JOINTS,
    LEFT_FINGER_JOINTS,
    RIGHT_FINGER_JOINTS,
    SQUAT_JOINT,
    actuated_position_indices,
    add_humanoid,
    nominal_positions,
    positions_from_joint_values,
)
from shelfpick.models.scene_config import OrderedPlace, RobotStance
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W
from shelfpick.planning.grasp_candidates import TargetBox
from shelfpick.planning.look_around import (
    LookAroundConfig,
    localization_viewpoints,
    look_around_viewpoints,
)
from shelfpick.planning.pick_config import PickingControllerConfig
from shelfpick.planning.pick_plan import (
    approach_waypoints,
    blocked_approach_detail,
    missing_target_detail,
    plan_pick,
    planned_candidate_name,
    retract_waypoints,
    target_points_array,
    with_base_of,
)
from shelfpick.planning.reach import TOOL_FRAMES, ReachPlanError
from shelfpick.planning.trajectories import (
    GripperRamp,
    joint_trajectory,
    sample_trajectory,
    velocity_limits_of,
)
from shelfpick.stage_timer import stage
from shelfpick.systems.active_look import ActiveLookHandlers, camera_rays_C
from shelfpick.systems.declutter_handlers import DeclutterHandlers
from shelfpick.systems.nudge_handlers import NudgeHandlers
from shelfpick.systems.pick_hold_handlers import HoldAndPlaceHandlers
from shelfpick.systems.pick_memory import (
    BELIEVED_IN_BIN,
    BELIEVED_IN_TOTE,
    BELIEVED_OUTSIDE,
    DROPPED,
    FAILURE_REASONS,
    GRASP_FAILED,
    PLACE_FAILED,
    SHELF_NOT_FOUND,
    TARGET_NOT_FOUND,
    PickMemory,
    PickMode,
    PlacePhase,
    ViewPhase,
)

_FINGERS = {"left": LEFT_FINGER_JOINTS, "right": RIGHT_FINGER_JOINTS}
# A pick that starts with some joint but the fingers (m or rad) farther than this from the
# stance's nominal posture walks back to it first.
AWAY_FROM_STANCE_TOLERANCE = 0.01


class PickingController(ActiveLookHandlers, DeclutterHandlers, NudgeHandlers, HoldAndPlaceHandlers,
                        LeafSystem):
    """The pick's state machine (see the module docstring).

    Args:
        config: The robot's settings.
        target_bin: The bin the order names (``bin_A`` .. ``bin_L``).
        ordered_place: The tote the item goes to.
        look_around: The look-around viewpoints and settle time; ``None`` skips the look-around
            (a test harness); the localization views then settle for LookAroundConfig's default.
        plant: Optional: a finalized plant holding the humanoid, only for its *model* (joint
            order, limits); a humanoid-only plant is built when omitted.
        target_label: The target's class id (the active look-around weighs the map by it).
        camera_intrinsics: The head camera's intrinsics (the active look-around casts its rays).
        stance: Where the robot stands to pick. A pick that starts away from the stance's
            nominal posture (a work order's earlier pick left it facing the tote) walks back to
            it on the way to the first localization view; None starts from where it is.

    Raises:
        ValueError: for an unknown bin or a bad config, naming the field and the value, or an
            active look-around without ``target_label`` or ``camera_intrinsics``.
    """

    def __init__(
        self, config: PickingControllerConfig, *, target_bin: str, ordered_place: OrderedPlace,
        look_around: LookAroundConfig | None, plant: MultibodyPlant | None = None,
        target_label: int | None = None, camera_intrinsics=None,
        stance: RobotStance | None = None,
    ):
        super().__init__()
        config.validate()
        if target_bin not in BIN_NAMES:
            bins = ", ".join(BIN_NAMES)
            raise ValueError(f"target_bin must be one of {bins}, got {target_bin!r}")
        ordered_place.validate("ordered_place")
        if look_around is not None:
            look_around.validate("look_around")
        self._active = look_around is not None and look_around.mode == "active"
        if self._active and (target_label is None or camera_intrinsics is None):
            raise ValueError(
                "look_around.mode active needs the target_label and the camera_intrinsics, got "
                f"target_label={target_label!r}, camera_intrinsics={camera_intrinsics!r}"
            )
        self._target_label = target_label
        self._rays_C = (
            camera_rays_C(camera_intrinsics, look_around.active.information.ray_stride_px)
            if self._active else None
        )
        self._config = config
        self._target_bin = target_bin
        self._ordered_place = ordered_place
        self._look_around = look_around
        self._settle_before_view_s = (look_around or LookAroundConfig()).settle_before_view_s
        if plant is None:
            plant = MultibodyPlant(0.0)
            add_humanoid(plant)
            plant.Finalize()
        self._plant = plant
        self._humanoid = plant.GetModelInstanceByName("humanoid")
        self._num_q = plant.num_positions(self._humanoid)
        self._velocity_limits = velocity_limits_of(plant, self._humanoid)
        self._q_stance = None if stance is None else nominal_positions(
            plant, self._humanoid, base_xy_yaw=stance.base_xy_yaw()
        )
        self._index = {
            plant.get_joint(j).name(): k for k, j in enumerate(self._instance_joint_indices())
        }
        self._actuated = actuated_position_indices(plant, self._humanoid)
        self._base_indices = tuple(self._index[name] for name in BASE_JOINTS)
        self._head_indices = tuple(self._index[name] for name in HEAD_JOINTS)
        self._fingers = {
            arm: tuple(self._index[name] for name in joints) for arm, joints in _FINGERS.items()
        }
        fingers = {index for indices in self._fingers.values() for index in indices}
        # The joints but the fingers': how far the robot is from its stance.
        self._body_indices = [k for k in range(self._num_q) if k not in fingers]
        self._fk_context = plant.CreateDefaultContext()
        self._tool_frames = {
            arm: plant.GetFrameByName(frame, self._humanoid) for arm, frame in TOOL_FRAMES.items()
        }
        self._handlers = {
            PickMode.LOCALIZE_SHELF: self._handle_localize_shelf,
            PickMode.LOOK_AROUND: self._handle_look_around,
            PickMode.PLAN_REACH: self._handle_plan_reach,
            PickMode.APPROACH: self._handle_approach,
            PickMode.GRASP: self._handle_grasp,
            PickMode.LIFT: self._handle_lift,
            PickMode.RETRACT: self._handle_retract,
            PickMode.PLACE: self._handle_place,
            PickMode.DECLUTTER: self._handle_declutter,
            PickMode.NUDGE: self._handle_nudge,
            PickMode.DONE: self._handle_finished,
            PickMode.FAILED: self._handle_finished,
        }
        self._memory_index = self.DeclareAbstractState(Value[object](PickMemory()))
        self._declare_ports()
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.update_period_s, 0.0, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)

    def _declare_ports(self) -> None:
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
        # Optional: the target's fitted model and other items' voxels (TargetModelFitSystem);
        # unconnected, the grasp comes from the segment alone.
        self._fit_port = self.DeclareAbstractInputPort("target_fit", Value[object](None))
        self._obstacles_port = self.DeclareAbstractInputPort(
            "obstacle_points_W", Value[object](np.zeros((0, 3)))
        )
        # Optional: the label map (LabelMapFusion), which the active look-around scores views on.
        self._map_port = self.DeclareAbstractInputPort("map", Value[object](None))
        # Optional: what the head camera sees in the tote (ToteCheckSystem), for the place check.
        self._tote_port = self.DeclareVectorInputPort("pixels_in_tote", 4)

        num_actuated = len(self._plant.GetJointActuatorIndices(self._humanoid))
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
        # The map fusion starts a new map when this rises: a look-around after the hand touched
        # the bin's contents looks at a bin whose old map shows items where they no longer are.
        self.DeclareVectorOutputPort(
            "map_epoch", 1,
            lambda context, output: output.SetAtIndex(0, float(self.memory(context).relooks_used)),
            prerequisites_of_calc={self.abstract_state_ticket(self._memory_index)},
        )

    # ---- helpers ---------------------------------------------------------------------------

    def _instance_joint_indices(self):
        """Joint indices of the humanoid's one-dof joints in instance position order."""
        plant = self._plant
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(self._humanoid)]
        joints = [j for j in joints if j.num_positions() == 1]
        joints.sort(key=lambda j: j.position_start())
        return [j.index() for j in joints]

    def memory(self, context: Context) -> PickMemory:
        """Returns the controller's state in ``context`` (read-only use)."""
        return context.get_abstract_state(self._memory_index).get_value()

    def joint_position_index(self, joint_name: str) -> int:
        """Returns the index of ``joint_name`` in the humanoid's q."""
        return self._index[joint_name]

    def _q_measured(self, context: Context) -> np.ndarray:
        return np.asarray(self._state_port.Eval(context))[: self._num_q]

    def _v_measured(self, context: Context) -> np.ndarray:
        return np.asarray(self._state_port.Eval(context))[self._num_q :]

    def _trajectory(self, t: float, waypoints: list[np.ndarray]) -> PiecewisePolynomial:
        return joint_trajectory(
            np.array(waypoints), self._velocity_limits, start_time_s=t,
            speed_fraction=self._config.speed_fraction,
        )

    def _at_standing_point(self, memory: PickMemory, q: np.ndarray) -> np.ndarray:
        """``q`` with the base where the robot stood to look (``memory.q_standing``), standing
        tall: where a plan (the target's, a declutter move's, a nudge's) starts."""
        q_plan = with_base_of(q, memory.q_standing, self._base_indices)
        q_plan[self._index[SQUAT_JOINT]] = 0.0
        return q_plan

    def _back_to_standing(self, memory: PickMemory, plan, q_from: np.ndarray) -> list[np.ndarray]:
        """From ``q_from`` (the hand in the bin) out along ``plan``'s way in, then back to the
        standing posture ``memory.q_standing``."""
        q_out = retract_waypoints(plan, q_from)
        q_home = with_base_of(memory.q_standing, q_out[-1], self._base_indices)
        return [*q_out, q_home, memory.q_standing]

    def _commanded_q(self, memory: PickMemory, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The commanded posture and velocity at ``t``: the trajectory's, with the picking arm's
        fingers at the gripper command once there is a plan."""
        q, v = sample_trajectory(memory.trajectory, t)
        if memory.plan is not None:
            gripper = memory.gripper.value(t)
            for index in self._fingers[memory.arm]:
                q[index] = gripper
                v[index] = 0.0
        return q, v

    # ---- the state machine -------------------------------------------------------------------

    def _update(self, context: Context, state: State) -> None:
        q = self._q_measured(context)
        with stage("controller"):
            memory = copy.copy(self.memory(context))
            memory.log = list(memory.log)
            t = context.get_time()
            if not memory.started:
                self._start(context, memory, t, q)
            else:
                self._step(context, memory, t, q)
            state.get_mutable_abstract_state(self._memory_index).set_value(memory)

    def _start(self, context: Context, memory: PickMemory, t: float, q: np.ndarray) -> None:
        """The first update: hold the measured posture, then localize or look around."""
        memory.started = True
        memory.trajectory = self._trajectory(t, [q, q])
        memory.phase_start_s = t
        if self._config.localize_shelf:
            q_from = q
            away = self._q_stance is not None and np.max(np.abs(
                (q - self._q_stance)[self._body_indices])) > AWAY_FROM_STANCE_TOLERANCE
            if away:
                q_from = self._q_stance
                base = q[list(self._base_indices)]
                memory.walked_to_stance_from = [round(float(x), 4) for x in base]
            with stage("ik_planning"):
                memory.views = localization_viewpoints(
                    self._plant, self._humanoid, q_from, self._config.X_WShelf_prior,
                    self._config.localization_views,
                )
            self._start_view(memory, t, 0, q_from)
        else:
            memory.X_WShelf = self._X_WShelf_port.Eval(context)
            self._enter_look_around(context, memory, t)

    def _step(self, context: Context, memory: PickMemory, t: float, q: np.ndarray) -> None:
        """One update after the first: the current mode's handler changes ``memory``."""
        self._handlers[memory.mode](context, memory, t, q)

    def _set_mode(self, memory: PickMemory, t: float, mode: PickMode) -> None:
        memory.mode = mode
        memory.phase_start_s = t
        memory.log.append((t, mode.name))

    def _fail(self, memory: PickMemory, t: float, reason: str, detail: str) -> None:
        q, _ = self._commanded_q(memory, t)
        memory.trajectory = self._trajectory(t, [q, q])
        memory.failure_reason = reason
        memory.failure_detail = detail
        self._set_mode(memory, t, PickMode.FAILED)

    # ---- views -------------------------------------------------------------------------------

    def _start_view(self, memory: PickMemory, t: float, index: int,
                    q_from: np.ndarray | None = None) -> None:
        """Moves to view ``index``: its joints set on ``q_from`` (default: the posture now)."""
        q_now, _ = self._commanded_q(memory, t)
        memory.view_index = index
        memory.status_checked = False
        memory.view_phase = ViewPhase.MOVE
        memory.phase_start_s = t
        q_view = positions_from_joint_values(
            self._plant, self._humanoid, memory.views[index].joint_values(),
            q_now if q_from is None else q_from,
        )
        memory.trajectory = self._trajectory(t, [q_now, q_view])

    def _enter_look_around(self, context: Context, memory: PickMemory, t: float) -> None:
        self._set_mode(memory, t, PickMode.LOOK_AROUND)
        if self._look_around is None:
            memory.views = []
            memory.view_index = -1
            self._set_mode(memory, t, PickMode.PLAN_REACH)
            return
        if self._active:
            self._start_active_look(context, memory, t)
            return
        q_now, _ = self._commanded_q(memory, t)
        with stage("ik_planning"):
            memory.views = look_around_viewpoints(
                self._plant, self._humanoid, q_now, memory.X_WShelf, self._target_bin,
                self._look_around,
            )
        self._start_view(memory, t, 0)

    def _advance_view(self, memory: PickMemory, t: float) -> bool:
        """Advances move -> settle -> capture; returns True when the capture has just ended."""
        phase = memory.view_phase
        if phase == ViewPhase.MOVE and t >= memory.trajectory.end_time():
            memory.view_phase, memory.phase_start_s = ViewPhase.SETTLE, t
        elif phase == ViewPhase.SETTLE and t >= memory.phase_start_s + self._settle_before_view_s:
            memory.view_phase, memory.phase_start_s = ViewPhase.CAPTURE, t
        elif phase == ViewPhase.CAPTURE and t >= memory.phase_start_s + self._config.capture_s:
            return True
        return False

    def _handle_localize_shelf(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        finished = self._advance_view(memory, t)
        if memory.view_phase == ViewPhase.CAPTURE and not memory.status_checked:
            # Once per view, when the camera has settled: each evaluation may render a frame and
            # search it for the board.
            memory.status_checked = True
            status = self._shelf_status_port.Eval(context)
            if getattr(status, "source", "none") in ("frame", "held"):
                memory.X_WShelf = self._X_WShelf_port.Eval(context)
                memory.log.append((t, f"shelf localized in view {memory.view_index}"))
                self._enter_look_around(context, memory, t)
                return
        if not finished:
            return
        if memory.view_index + 1 < len(memory.views):
            self._start_view(memory, t, memory.view_index + 1)
        else:
            detail = f"no estimate after {len(memory.views)} localization views"
            self._fail(memory, t, SHELF_NOT_FOUND, detail)

    def _handle_look_around(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        if not self._advance_view(memory, t):
            return
        if self._active:
            self._after_active_view(context, memory, t)
        elif memory.view_index + 1 < len(memory.views):
            self._start_view(memory, t, memory.view_index + 1)
        else:
            memory.view_index = -1
            self._set_mode(memory, t, PickMode.PLAN_REACH)

    # ---- the pick ----------------------------------------------------------------------------

    def _handle_plan_reach(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        # The grasp decision and the reach IK run here, once, inside the update event: a one-shot
        # decision whose result (the plan, and the approach trajectory) becomes state, as Drake's
        # examples plan in an event and then play the plan back. The outputs only evaluate the
        # stored trajectory, so the Calc methods stay cheap and pure functions of the context.
        if t < memory.replan_after_s:
            return  # backing out of a failed grasp
        if memory.relook_pending:
            # The failed grasp's hand touched the bin's contents: what it pushed is no longer
            # where the map saw it.
            memory.relook_pending = False
            memory.relooks_used += 1
            memory.log.append((t, "the hand touched the bin's contents: looking around again"))
            self._enter_look_around(context, memory, t)
            return
        centroid_W = np.asarray(self._centroid_port.Eval(context), dtype=float)
        points_W = target_points_array(self._points_port.Eval(context))
        missing = missing_target_detail(points_W, centroid_W)
        if missing:
            self._fail(memory, t, TARGET_NOT_FOUND, missing)
            return
        if self._start_unstack(context, memory, t):
            return
        # From where the look-around left the robot (its last view); the head stays put. The
        # active look-around ends wherever its last view was: the plan starts back at the
        # standing point, standing tall, where the fixed views end, and the approach goes there
        # first.
        q_view, _ = self._commanded_q(memory, t)
        q_now = q_view
        if memory.q_standing is not None:
            q_now = self._at_standing_point(memory, q_view)
        target_box, obstacles_W = self._target_box(context)
        self._record_nudge_result(memory, target_box)
        config = self._config
        try:
            with stage("ik_planning"):
                plan = plan_pick(
                    points_W, centroid_W, memory.X_WShelf, self._target_bin,
                    self._ordered_place, q_now, self._base_indices, config.grasp,
                    config.reach, target_box, obstacles_W, config.grasp_candidates,
                    config.max_ik_candidates,
                    excluded={attempt["candidate"] for attempt in memory.grasp_attempts},
                )
        except ReachPlanError as error:
            memory.grasp_candidates = [candidate.record() for candidate in error.candidates]
            if not self._start_nudge(memory, t, error, target_box, obstacles_W):
                self._fail(memory, t, error.reason, error.detail)
            return
        memory.grasp_candidates = [candidate.record() for candidate in plan.candidates]
        if memory.q_before_reach is None:
            memory.q_before_reach = q_now
        memory.plan = plan
        memory.arm = plan.arm
        memory.gripper = GripperRamp.hold(plan.grasp.finger_open_m)
        p_WGrasp = plan.grasp.X_WToolGrasp.translation()
        memory.log.append((t, f"plan: {planned_candidate_name(plan)}, grasp at {p_WGrasp}"))
        self._set_mode(memory, t, PickMode.APPROACH)
        waypoints = approach_waypoints(plan, q_now, self._base_indices)
        if not np.array_equal(q_view, q_now):
            waypoints = [q_view, *waypoints]
        memory.trajectory = self._trajectory(t, waypoints)

    def _target_box(self, context: Context) -> tuple[TargetBox | None, np.ndarray | None]:
        """The fitted model as a box (None when the fit is missing or refused) and the other
        items' voxels."""
        if not self._fit_port.HasValue(context):
            return None, None
        fit = self._fit_port.Eval(context)
        obstacles_W = np.asarray(self._obstacles_port.Eval(context), dtype=float)
        if fit is None or not fit.ok:
            return None, obstacles_W
        return TargetBox(RigidTransform(fit.X_WModel), fit.size_m), obstacles_W

    def _handle_approach(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        end_s = memory.trajectory.end_time()
        if t < end_s:
            return
        blocked = blocked_approach_detail(
            self._tool_position_W(q, memory.arm), memory.plan, self._config.arrival_tolerance_m
        )
        if blocked and t < end_s + self._config.arrival_max_wait_s:
            return  # still on its way
        if blocked:
            self._approach_blocked(memory, t, q, blocked)
            return
        self._set_mode(memory, t, PickMode.GRASP)
        memory.grasp_recloses = 0
        memory.gripper = memory.gripper.toward(
            t, memory.plan.grasp.finger_closed_m, self._config.close_s
        )

    def _tool_position_W(self, q: np.ndarray, arm: str) -> np.ndarray:
        """The tool's position at the measured posture ``q`` (forward kinematics on the model's
        scratch context, which holds nothing between calls)."""
        self._plant.SetPositions(self._fk_context, self._humanoid, q)
        return self._tool_frames[arm].CalcPoseInWorld(self._fk_context).translation()

    def _handle_finished(self, context: Context, memory: PickMemory, t: float, q: np.ndarray):
        pass  # DONE and FAILED hold the last command

    # ---- outputs ----------------------------------------------------------------------------

    def _calc_desired_state(self, context: Context, output: BasicVector) -> None:
        with stage("controller"):
            memory = self.memory(context)
            if memory.trajectory is None:
                q, v = self._q_measured(context), np.zeros(self._num_q)
            else:
                q, v = self._commanded_q(memory, context.get_time())
            output.SetFromVector(np.concatenate([q[self._actuated], v[self._actuated]]))

    def _calc_gripper_command(self, context: Context, output: BasicVector) -> None:
        memory = self.memory(context)
        output.SetAtIndex(0, memory.gripper.value(context.get_time()))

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
        capturing = memory.mode == PickMode.LOOK_AROUND and memory.view_phase == ViewPhase.CAPTURE
        output.SetAtIndex(0, 1.0 if capturing else 0.0)

    def _calc_clip_box(self, context: Context, output) -> None:
        memory = self.memory(context)
        if memory.X_WShelf is None:
            output.set_value(None)
        else:
            output.set_value(bin_inner_box_W(self._target_bin, memory.X_WShelf))


__all__ = [
    "BELIEVED_IN_BIN", "BELIEVED_IN_TOTE", "BELIEVED_OUTSIDE", "DROPPED", "FAILURE_REASONS",
    "GRASP_FAILED", "PLACE_FAILED", "PickMemory", "PickMode",
    "PickingController", "PickingControllerConfig", "PlacePhase", "SHELF_NOT_FOUND",
    "TARGET_NOT_FOUND", "ViewPhase",
]
