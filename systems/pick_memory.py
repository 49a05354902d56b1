"""The PickingController's state: its modes and phases (Enums) and its memory (abstract state).

:class:`PickMemory` is the one abstract state of
:class:`~shelfpick.systems.picking_controller.PickingController`; each mode has one handler there.
"""

import dataclasses
import enum

import numpy as np
from pydrake.math import RigidTransform
from pydrake.trajectories import PiecewisePolynomial

from shelfpick.planning.look_around import Viewpoint
from shelfpick.planning.nudge import NudgeReach
from shelfpick.planning.reach import REACH_INFEASIBLE, ReachPlan
from shelfpick.planning.trajectories import GripperRamp


class PickMode(enum.Enum):
    """The pick's mode (its ``value`` is the ``mode_index`` output)."""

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
    DECLUTTER = 10
    NUDGE = 11


class ViewPhase(enum.Enum):
    """Where a view of LOCALIZE_SHELF or LOOK_AROUND stands."""

    MOVE = 0  # on the way to the viewpoint
    SETTLE = 1  # there, waiting for the camera to be still
    CAPTURE = 2  # the view is being captured


class PlacePhase(enum.Enum):
    """Where PLACE stands."""

    CARRY = 0  # the item on its way to the tote
    RELEASE = 1  # the fingers open over the tote
    CHECK = 2  # the arm withdrawn, the head camera looks into the tote


class DeclutterPhase(enum.Enum):
    """Where DECLUTTER stands: an item hiding the target is moved aside within its bin."""

    APPROACH = 0  # the open hand on its way to the item
    CLOSE = 1  # the fingers close on it
    MOVE = 2  # lifted, carried sideways inside the bin, lowered
    RELEASE = 3  # the fingers open
    RETRACT = 4  # the hand backs out and the arm returns to the standing posture


class NudgePhase(enum.Enum):
    """Where NUDGE stands: the target is dragged away from a side wall by its top."""

    APPROACH = 0  # the closed fingers on their way in, down onto the item's top
    PRESS = 1  # pressing, still
    DRAG = 2  # sideways toward the bin's middle
    LIFT_OFF = 3  # up off the item and back above where the press began
    RETRACT = 4  # out of the bin and back to the standing posture


SHELF_NOT_FOUND = "shelf_not_found"
TARGET_NOT_FOUND = "target_not_found"
GRASP_FAILED = "grasp_failed"
DROPPED = "dropped"
PLACE_FAILED = "place_failed"
FAILURE_REASONS = (
    SHELF_NOT_FOUND, TARGET_NOT_FOUND, REACH_INFEASIBLE, GRASP_FAILED, DROPPED, PLACE_FAILED,
)

# Where the controller believes the target is at the end of its pick.
BELIEVED_IN_TOTE = "tote"
BELIEVED_IN_BIN = "bin"
BELIEVED_OUTSIDE = "outside"



@dataclasses.dataclass
class PickMemory:
    """The controller's abstract state, copied on every update (read it with
    :meth:`PickingController.memory`). What a runner reads:

    Attributes:
        mode: The pick's mode.
        log: ``(t, entry)`` pairs: every mode change and event, in order.
        X_WShelf: The latched shelf estimate (None before localization).
        failure_reason: One of ``FAILURE_REASONS`` once FAILED, else "".
        failure_detail: What failed, in words.
        plan: The pick's plan (None before PLAN_REACH succeeds); ``arm`` its arm, ``grip_gap_m``
            the finger gap judged a grip, ``grasp_recloses`` how often the current grasp's
            fingers closed further after touching nothing, ``drop_retries_used`` the slips
            grasped again.
        grasp_candidates: The grasp candidates considered, as ``GraspCandidate.record()``
            dicts (with what happened to each tried), also when no plan was found.
        place_check: What the head camera saw in the tote after the release (None before).
        grasp_attempts: Each grasp closed on the target: the candidate and what the fingers
            felt (``held``, or why the grasp failed).
        look_decisions: The active look-around's decisions: per step the target's estimate, the
            chosen view and its scores, or why it stopped (``look_stop_reason``);
            ``look_estimates`` the target's estimate after each view; ``q_standing`` where the
            robot stood when it began (it steps back there to reach); ``look_camera_poses`` the
            camera's pose at each view taken; ``look_round_start`` the first view of the current
            look-around (a declutter move starts another); ``look_search_queue`` the fixed views
            left to search while the target is not found (None before the search).
        declutter_moves: Each declutter move: the item moved, where to, and how it went.
        resting_on_target: The item the map showed lying on the target when the reach was last
            planned (``RestingItem.record()``; None: none): the place check looks for it in the
            tote.
        nudge_moves: Each nudge of the target away from a wall: why, how far, and how it went
            (or why it could not be planned).
        walked_to_stance_from: The base's ``[x, y, yaw]`` when the pick began away from its
            stance and walked back to it (a work order's later picks); None when it began there.
        relooks_used: How many times the robot looked around again after a failed grasp whose
            hand touched the bin's contents; ``relook_pending`` says it will, once it has backed
            out.

    The rest is the state machine's own: the commanded ``trajectory`` and ``gripper`` ramp, the
    view or place phase and when it (or the mode) began, the views and the current one.
    """

    mode: PickMode = PickMode.LOCALIZE_SHELF
    failure_reason: str = ""
    failure_detail: str = ""
    started: bool = False
    trajectory: PiecewisePolynomial | None = None
    view_phase: ViewPhase = ViewPhase.MOVE
    place_phase: PlacePhase = PlacePhase.CARRY
    phase_start_s: float = 0.0
    views: list[Viewpoint] = dataclasses.field(default_factory=list)
    view_index: int = -1
    status_checked: bool = False
    X_WShelf: RigidTransform | None = None
    plan: ReachPlan | None = None
    arm: str = "left"
    gripper: GripperRamp = GripperRamp()
    grip_gap_m: float = float("nan")
    grasp_recloses: int = 0
    drop_retries_used: int = 0
    first_drop_detail: str = ""
    grasp_candidates: list[dict] = dataclasses.field(default_factory=list)
    q_before_reach: np.ndarray | None = None
    place_check: dict | None = None
    grasp_attempts: list[dict] = dataclasses.field(default_factory=list)
    replan_after_s: float = float("-inf")
    carry_slip_detail: str = ""
    q_standing: np.ndarray | None = None
    walked_to_stance_from: list[float] | None = None
    look_decisions: list[dict] = dataclasses.field(default_factory=list)
    look_estimates: list[np.ndarray | None] = dataclasses.field(default_factory=list)
    look_stop_reason: str = ""
    look_camera_poses: list[RigidTransform] = dataclasses.field(default_factory=list)
    look_round_start: int = 0
    look_search_queue: list | None = None
    declutter_phase: DeclutterPhase = DeclutterPhase.APPROACH
    declutter_plans: tuple | None = None
    declutter_moves: list[dict] = dataclasses.field(default_factory=list)
    resting_on_target: dict | None = None
    nudge_phase: NudgePhase = NudgePhase.APPROACH
    nudge_reach: NudgeReach | None = None
    nudge_moves: list[dict] = dataclasses.field(default_factory=list)
    relooks_used: int = 0
    relook_pending: bool = False
    log: list[tuple[float, str]] = dataclasses.field(default_factory=list)

    def believed_target_at(self) -> str:
        """Where the robot believes the target is: in the tote (it finished the pick), outside
        the bins and the tote (it felt the item slip out while carrying it away from the shelf),
        or still in its bin (every other ending: a slip while lifting or backing out lets it fall
        back in, and the other failures never took it out). A place that failed because the item
        lying on the target rode along into the tote leaves the target in the tote too, when the
        head camera saw it there."""
        check = self.place_check or {}
        if self.mode == PickMode.DONE or (
            check.get("rode_along") and check["target_pixels"] >= check["min_pixels"]
        ):
            return BELIEVED_IN_TOTE
        if self.failure_reason == DROPPED and self.carry_slip_detail:
            return BELIEVED_OUTSIDE
        return BELIEVED_IN_BIN

    def __deepcopy__(self, memo):
        # A stored memory is never changed in place (``_update`` changes a copy and stores it),
        # so Drake's state copies may share it instead of deep-copying plans and trajectories.
        return self


__all__ = [
    "BELIEVED_IN_BIN", "BELIEVED_IN_TOTE", "BELIEVED_OUTSIDE", "DROPPED", "FAILURE_REASONS",
    "GRASP_FAILED", "PLACE_FAILED", "DeclutterPhase", "NudgePhase", "PickMemory",
    "PickMode", "PlacePhase", "SHELF_NOT_FOUND", "TARGET_NOT_FOUND", "ViewPhase",
]
