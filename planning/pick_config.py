"""The PickingController's settings: the robot's own numbers for a pick (the task, i.e. the bin,
the ordered place and the look-around, is given to the controller itself).

Plain data, apart from the LeafSystem so the controller module stays short; import it from
``shelfpick.systems.picking_controller``, which re-exports it. (No ``from __future__ import
annotations``: ``yaml_load_typed`` needs real field types.)
"""

import dataclasses

import numpy as np
from pydrake.math import RigidTransform

from shelfpick.planning.grasp import GraspConfig
from shelfpick.planning.grasp_candidates import GraspCandidatesConfig
from shelfpick.planning.look_around import LocalizationViewsConfig
from shelfpick.planning.nudge import NudgeConfig
from shelfpick.planning.reach import ReachConfig
from shelfpick.planning.unstack import UnstackConfig


@dataclasses.dataclass
class PickingControllerConfig:
    """The robot's settings for a pick (the task itself is given to the controller).

    Attributes:
        X_WShelf_prior: The nominal shelf layout, only to aim the localization views.
        localize_shelf: Look at the checkerboard first; when False the ``X_WShelf`` input is used
            as is (a test harness or a fixed shelf).
        localization_views: Where the localization looks.
        capture_s: How long each view is captured.
        speed_fraction: The fraction of the joint velocity limits trajectories use.
        close_s: Time to close the fingers.
        grip_check_s: Hold after closing before the grip is judged.
        grip_settle_speed_mps: The grip is judged once no finger moves faster than this (fingers
            still pushing an item that turns or slides away have not found their hold yet).
        grip_settle_max_s: The longest the judgement waits for the fingers to settle.
        arrival_tolerance_m: The fingers close only once the tool is this near its grasp pose.
        arrival_max_wait_s: How long after the approach's end the hand may take to get there;
            later, the way in is blocked: the hand backs out and the next candidate is planned.
        release_s: Time to open the fingers over the tote, and wait.
        empty_gap_m: A finger gap (both fingers) below this after closing means nothing is held.
        drop_gap_m: The gap closing this much while carrying means the item slipped out (a
            compliant item settles in a firm grip by up to ~13 mm).
        drop_retries: How many times an item that slipped out while lifting or retracting (so it
            fell back into its bin) is grasped again from the same plan before the hand backs
            out and plans the next candidate (within ``max_grasp_attempts``; then the pick fails
            as ``dropped``). A slip on the way to the tote is ``dropped`` at once: the item is
            no longer where the plan grasps.
        update_period_s: The state machine's period.
        wide_grip_tolerance_m: After closing, a finger gap wider than the grasped item's width
            (from its fitted model) by more than this means the fingers stopped on something
            else (a neighbour, the item's edge), and the grasp failed.
        contact_tolerance_m: After closing, a finger gap within this of the commanded gap means
            the fingers reached their command without touching anything, or press too lightly
            to hold the item while it is carried (each with about kp times half this): they
            close further from there, by the grasp's squeeze, until they stop on something or
            close empty. A firm grip on a rigid item stops twice the squeeze short.
        release_margin_m: After a failed grasp, each finger opens this far past where it
            stopped (when that is wider than the approach's opening): items wedged between the
            fingers are let go in the bin instead of riding out with the hand.
        max_recloses: How many times one grasp closes further before it is judged.
        max_ik_candidates: How many grasp candidates the reach IK tries at most.
        max_grasp_attempts: How many grasp candidates may close on the target (a retry of
            the same grasp after a slip is not another): after a failed one the hand backs out
            and the next candidate is planned; so too after a slip back into the bin on every
            retry, and after a carry that left the tote empty without a slip felt (the item
            never left its bin).
        max_relooks: How many times the robot looks around again before it plans the next
            candidate, when the failed grasp's hand touched the bin's contents (an approach held
            back, fingers that closed on nothing or on something else, a carry that left the
            tote empty): what the hand pushed is no longer where the map saw it, so the map
            starts anew (the controller's ``map_epoch``); 0 (the default, as measured in the
            README's benchmark): plan the next candidate on the map as it is.
        place_check: After the release, withdraw the arm and look into the tote with the head
            camera (when the controller's ``pixels_in_tote`` input is connected); a pick is
            DONE only when the tote holds something the segmenter labels the target, else it
            fails as ``place_failed``.
        place_check_settle_s: How long the head holds still before the look is judged (the
            sensor renders after the gate's dwell, and delivers its lagged frames).
        place_check_min_pixels: Depth returns inside the tote, above its floor, that mean
            something lies there; as many must be labelled the target.
        place_check_grip_vouches: When the segmenter does not see the target in the tote, a
            grip on a model candidate that stopped within ``wide_grip_tolerance_m`` of the
            fitted item's width and felt no slip on the way vouches for what lies there
            (``planning.place_check.place_verdict``).
        place_check_max_other_fraction: ...unless more than this fraction of its pixels carry
            one other item's label.
        unstack: Before the target is planned, an item lying on it is moved aside within the
            bin (it would ride along and fall off the shelf), then the robot looks again.
        nudge: When no grasp can be planned on a target lying by a side wall, it is dragged
            away from the wall by its top, then the robot looks again and plans once more.
        grasp: Grasp decision numbers.
        grasp_candidates: The grasp candidates' numbers.
        reach: Reach IK numbers.
    """

    X_WShelf_prior: RigidTransform = dataclasses.field(default_factory=RigidTransform)
    localize_shelf: bool = True
    localization_views: LocalizationViewsConfig = dataclasses.field(
        default_factory=LocalizationViewsConfig
    )
    capture_s: float = 0.4
    speed_fraction: float = 0.4
    close_s: float = 0.8
    grip_check_s: float = 0.4
    grip_settle_speed_mps: float = 0.003
    grip_settle_max_s: float = 1.0
    arrival_tolerance_m: float = 0.02
    arrival_max_wait_s: float = 1.0
    release_s: float = 1.0
    empty_gap_m: float = 0.008
    drop_gap_m: float = 0.025
    drop_retries: int = 1
    update_period_s: float = 0.01
    wide_grip_tolerance_m: float = 0.025
    contact_tolerance_m: float = 0.015
    release_margin_m: float = 0.015
    max_recloses: int = 4
    max_ik_candidates: int = 4
    max_grasp_attempts: int = 2
    max_relooks: int = 0
    place_check: bool = True
    place_check_settle_s: float = 1.0
    place_check_min_pixels: int = 40
    place_check_grip_vouches: bool = True
    place_check_max_other_fraction: float = 0.5
    unstack: UnstackConfig = dataclasses.field(default_factory=UnstackConfig)
    nudge: NudgeConfig = dataclasses.field(default_factory=NudgeConfig)
    grasp: GraspConfig = dataclasses.field(default_factory=GraspConfig)
    grasp_candidates: GraspCandidatesConfig = dataclasses.field(
        default_factory=GraspCandidatesConfig
    )
    reach: ReachConfig = dataclasses.field(default_factory=ReachConfig)

    def validate(self, prefix: str = "PickingControllerConfig") -> None:
        """Raises ValueError naming the first bad field and its value.

        Args:
            prefix: How the message names this config.
        """
        for name in ("capture_s", "close_s", "grip_check_s", "grip_settle_speed_mps",
                     "grip_settle_max_s", "arrival_tolerance_m", "arrival_max_wait_s",
                     "release_s", "empty_gap_m", "drop_gap_m", "wide_grip_tolerance_m",
                     "contact_tolerance_m", "release_margin_m", "place_check_settle_s",
                     "place_check_min_pixels", "place_check_max_other_fraction"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{name} must be >= 0, got {value!r}")
        for name in ("speed_fraction", "update_period_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}.{name} must be > 0, got {value!r}")
        for name in ("drop_retries", "max_recloses", "max_relooks"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ValueError(f"{prefix}.{name} must be an integer >= 0, got {value!r}")
        for name in ("max_ik_candidates", "max_grasp_attempts"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{prefix}.{name} must be an integer >= 1, got {value!r}")
        if self.place_check_max_other_fraction > 1:
            raise ValueError(f"{prefix}.place_check_max_other_fraction must be <= 1, got "
                             f"{self.place_check_max_other_fraction!r}")
        if self.speed_fraction > 1:
            raise ValueError(f"{prefix}.speed_fraction must be <= 1, got {self.speed_fraction!r}")
        self.localization_views.validate(f"{prefix}.localization_views")
        self.unstack.validate(f"{prefix}.unstack")
        self.nudge.validate(f"{prefix}.nudge")
        self.grasp.validate(f"{prefix}.grasp")
        self.grasp_candidates.validate(f"{prefix}.grasp_candidates")
        self.reach.validate(f"{prefix}.reach")


__all__ = ["PickingControllerConfig"]
