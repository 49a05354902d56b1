"""The active look-around: candidate views, the next-best view, and when to stop.

Each step scores every candidate view (:class:`~shelfpick.planning.active_look_config.
ActiveLookConfig`: sideways standing points x torso heights x head pitches, the head aimed at the
believed target) by its expected information over the current label map
(:mod:`shelfpick.planning.view_information`), normalized by the best candidate's, minus the
motion time to get there; the best is taken. The look-around stops when the target's estimate has
settled and the best next view would add little, or at the view budget.
"""

import dataclasses

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    CAMERA_FRAME,
    HEAD_JOINTS,
    SQUAT_JOINT,
    positions_from_joint_values,
)
from shelfpick.planning.active_look_config import ActiveLookConfig
from shelfpick.planning.look_around import (
    LookAroundConfig,
    Viewpoint,
    aim_head,
    checked_q_standing,
    clamp_to_limits,
    look_around_viewpoints,
)
from shelfpick.planning.trajectories import segment_durations_s
from shelfpick.planning.view_information import (
    VoxelInformation,
    view_gain,
)

CONVERGED = "converged"
VIEW_BUDGET = "view_budget"
NO_INFORMATION = "no_information"
STOP_REASONS = (CONVERGED, VIEW_BUDGET, NO_INFORMATION)


@dataclasses.dataclass(frozen=True)
class CandidateView:
    """One candidate view: its joint targets, the posture they make, and the camera's pose.

    Attributes:
        viewpoint: The joint targets (with the shifted standing point).
        q: The humanoid's positions at the view (instance order).
        X_WC: The head camera's pose there.
    """

    viewpoint: Viewpoint
    q: np.ndarray
    X_WC: RigidTransform


def candidate_views(
    plant: MultibodyPlant,
    humanoid: ModelInstanceIndex,
    q_standing: np.ndarray,
    X_WShelf: RigidTransform,
    p_WAim: np.ndarray,
    config: ActiveLookConfig,
) -> list[CandidateView]:
    """Every candidate view of ``config``, the head aimed at ``p_WAim``.

    Args:
        plant: A finalized plant holding the humanoid (used on a scratch context).
        humanoid: The humanoid's model instance.
        q_standing: The humanoid's positions at its standing point (arms as they are).
        X_WShelf: The shelf's estimated pose (its y axis is the sideways direction).
        p_WAim: The point the camera's optical axis passes through at zero pitch offset.
        config: The candidate settings.

    Raises:
        ValueError: on a bad config or ``q_standing`` size.
    """
    config.validate()
    q_standing = checked_q_standing(plant, humanoid, q_standing)
    context = plant.CreateDefaultContext()
    joints = {name: plant.GetJointByName(name, humanoid) for name in (*BASE_JOINTS[:2],
                                                                      SQUAT_JOINT, *HEAD_JOINTS)}
    camera_frame = plant.GetFrameByName(CAMERA_FRAME, humanoid)
    pan, tilt = joints[HEAD_JOINTS[0]], joints[HEAD_JOINTS[1]]
    sideways_W = X_WShelf.rotation().matrix()[:, 1]
    candidates = []
    for shift_m in config.base_shifts_m:
        plant.SetPositions(context, humanoid, q_standing)
        base_xy = (
            joints[BASE_JOINTS[0]].get_translation(context) + shift_m * sideways_W[0],
            joints[BASE_JOINTS[1]].get_translation(context) + shift_m * sideways_W[1],
        )
        joints[BASE_JOINTS[0]].set_translation(context, base_xy[0])
        joints[BASE_JOINTS[1]].set_translation(context, base_xy[1])
        for squat_m in config.squat_m:
            joints[SQUAT_JOINT].set_translation(context, float(squat_m))
            pan.set_angle(context, 0.0)
            tilt.set_angle(context, 0.0)
            clamped = aim_head(context, camera_frame, pan, tilt, np.asarray(p_WAim, float), True)
            aim_tilt = tilt.get_angle(context)
            for offset_deg in config.head_pitch_offsets_deg:
                tilt_rad, tilt_clamped = clamp_to_limits(tilt, aim_tilt + np.deg2rad(offset_deg))
                tilt.set_angle(context, tilt_rad)
                viewpoint = Viewpoint(
                    squat_m=float(squat_m), head_pan_rad=float(pan.get_angle(context)),
                    head_tilt_rad=tilt_rad, lowered_m=-float(squat_m),
                    pitch_offset_deg=float(offset_deg), clamped=clamped or tilt_clamped,
                    base_xy_m=(float(base_xy[0]), float(base_xy[1])), base_shift_m=float(shift_m),
                )
                candidates.append(CandidateView(
                    viewpoint=viewpoint,
                    q=plant.GetPositions(context, humanoid).copy(),
                    X_WC=camera_frame.CalcPoseInWorld(context),
                ))
    return candidates


def search_views(
    plant: MultibodyPlant,
    humanoid: ModelInstanceIndex,
    q_standing: np.ndarray,
    X_WShelf: RigidTransform,
    bin_name: str,
    look_around: LookAroundConfig,
    taken_X_WC: tuple[RigidTransform, ...] = (),
) -> list[CandidateView]:
    """The fixed look-around's views (from the standing point) not near a view taken: where an
    active look-around that has not found the target searches before it gives up.

    Args:
        plant: A finalized plant holding the humanoid.
        humanoid: The humanoid's model instance.
        q_standing: The humanoid's positions at its standing point.
        X_WShelf: The shelf's estimated pose.
        bin_name: The target's bin.
        look_around: The scenario's look-around (its fixed views; ``active`` for the separation).
        taken_X_WC: The camera poses of the views taken.
    """
    q_standing = checked_q_standing(plant, humanoid, q_standing)
    context = plant.CreateDefaultContext()
    camera_frame = plant.GetFrameByName(CAMERA_FRAME, humanoid)
    plant.SetPositions(context, humanoid, q_standing)
    base_xy = tuple(
        float(plant.GetJointByName(name, humanoid).get_translation(context))
        for name in BASE_JOINTS[:2]
    )
    views = []
    for viewpoint in look_around_viewpoints(
        plant, humanoid, q_standing, X_WShelf, bin_name, look_around
    ):
        viewpoint = dataclasses.replace(viewpoint, base_xy_m=base_xy)
        q = positions_from_joint_values(plant, humanoid, viewpoint.joint_values(), q_standing)
        plant.SetPositions(context, humanoid, q)
        X_WC = camera_frame.CalcPoseInWorld(context)
        if not any(_near(X_WC, taken, look_around.active) for taken in taken_X_WC):
            views.append(CandidateView(viewpoint=viewpoint, q=q, X_WC=X_WC))
    return views


@dataclasses.dataclass(frozen=True)
class ViewChoice:
    """The next-best view among the candidates.

    Attributes:
        index: The chosen candidate's index.
        gain: Its expected information.
        score: Its score (gain over the best gain, minus the motion cost).
        move_s: The motion time to it.
        remaining_fraction: Its gain over what it would observe on a map that knows nothing (1:
            all it would see is unknown; 0: it would see nothing new).
        num_candidates: The candidates scored (those far enough from every view taken).
    """

    index: int
    gain: float
    score: float
    move_s: float
    remaining_fraction: float
    num_candidates: int

    def record(self) -> dict:
        """A JSON-ready dict."""
        return dataclasses.asdict(self)


def choose_next_view(
    info: VoxelInformation,
    candidates: list[CandidateView],
    q_now: np.ndarray,
    velocity_limits: np.ndarray,
    speed_fraction: float,
    rays_C: np.ndarray,
    config: ActiveLookConfig,
    p_WTarget: np.ndarray | None = None,
    taken_X_WC: tuple[RigidTransform, ...] = (),
) -> ViewChoice | None:
    """Scores the candidates and returns the best, or None when none is left.

    Args:
        info: The map's per-voxel information (:func:`voxel_information`).
        candidates: The candidate views (:func:`candidate_views`).
        q_now: The humanoid's commanded positions now (where the motion starts).
        velocity_limits: The humanoid's joint speed limits (instance order).
        speed_fraction: The fraction of the limits trajectories use.
        rays_C: (3, R) unit ray directions of the camera.
        config: The active settings (motion cost, information settings).
        p_WTarget: The believed target center; None while the target has not been seen (the
            search's motion cost applies).
        taken_X_WC: The camera poses of the views taken: candidates near one of them (within
            ``min_separation_m`` and ``min_separation_deg``) are not scored.
    """
    max_range_m = config.information.max_range_m
    indices = [
        k for k in range(len(candidates))
        if not any(_near(candidates[k].X_WC, X_WC, config) for X_WC in taken_X_WC)
    ]
    if not indices:
        return None
    gains = np.array([
        view_gain(info, candidates[k].X_WC, rays_C, max_range_m) for k in indices
    ])
    moves = np.array([
        float(segment_durations_s(np.stack([q_now, candidates[k].q]), velocity_limits,
                                  speed_fraction)[0])
        for k in indices
    ])
    best_gain = float(np.max(gains))
    normalized = gains / best_gain if best_gain > 0 else np.zeros_like(gains)
    motion_cost = config.motion_cost_per_s if p_WTarget is not None else (
        config.search_motion_cost_per_s
    )
    scores = normalized - motion_cost * moves
    best = int(np.argmax(scores))
    chosen = indices[best]
    blank = info.knowing_nothing(config.information)
    potential = view_gain(blank, candidates[chosen].X_WC, rays_C, max_range_m)
    return ViewChoice(
        index=chosen, gain=float(gains[best]), score=float(scores[best]),
        move_s=float(moves[best]),
        remaining_fraction=float(gains[best] / potential) if potential > 0 else 0.0,
        num_candidates=len(indices),
    )


def _near(X_WA: RigidTransform, X_WB: RigidTransform, config: ActiveLookConfig) -> bool:
    distance_m = float(np.linalg.norm(X_WA.translation() - X_WB.translation()))
    cosine = float(X_WA.rotation().matrix()[:, 2] @ X_WB.rotation().matrix()[:, 2])
    angle_deg = float(np.rad2deg(np.arccos(np.clip(cosine, -1.0, 1.0))))
    return distance_m < config.min_separation_m and angle_deg < config.min_separation_deg


def stop_reason(
    views_taken: int,
    estimates_W: list[np.ndarray | None],
    choice: ViewChoice | None,
    config: ActiveLookConfig,
    reference_gain: float | None = None,
) -> str:
    """Why the look-around stops now, or "" to take ``choice``.

    Args:
        views_taken: Views fused so far.
        estimates_W: The target's estimate after each view taken (None while not seen).
        choice: The next-best view (None when no candidate is left).
        config: The budget and thresholds.
        reference_gain: The gain of the first view chosen once the target was seen (the
            information there was to gain about it); None while it has not been seen.
    """
    if views_taken >= config.max_views:
        return VIEW_BUDGET
    if choice is None or choice.gain <= 0:
        return NO_INFORMATION
    if views_taken < config.min_views or len(estimates_W) < 2 or not reference_gain:
        return ""
    last, before = estimates_W[-1], estimates_W[-2]
    if last is None or before is None:
        return ""
    settled = float(np.linalg.norm(np.asarray(last) - np.asarray(before))) < (
        config.converged_shift_m
    )
    if settled and choice.gain < config.min_gain_fraction * reference_gain:
        return CONVERGED
    return ""
