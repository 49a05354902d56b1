"""The PickingController's active look-around (``look_around.mode: active``): a mixin of
:class:`shelfpick.systems.picking_controller.PickingController`, which declares the ports and the
memory these use.

After each view (and once before the first) the controller reads the label map (``map``) and the
target's estimate (the fitted model's center when the fit holds, else the segment's centroid),
scores every candidate view by its expected information about the target
(:mod:`shelfpick.planning.next_best_view`) and moves to the best, or stops: the target's estimate
settled and little left to see (``converged``), the view budget spent (``view_budget``), or no
view would observe anything (``no_information``). When it would stop without having seen the
target, it first searches the fixed look-around's views it has not taken, one at a time until the
target is seen (``search_fixed_views``). Each decision is kept in ``PickMemory.look_decisions``
and the reason in ``PickMemory.look_stop_reason``.

The information is plain array code (:mod:`shelfpick.planning.view_information`); this module
copies the map's arrays out of the :class:`~shelfpick.perception.label_map.LabelOccupancyMap`.
"""

import numpy as np
from pydrake.systems.framework import Context

from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.label_map import LabelOccupancyMap
from shelfpick.planning.look_around import bin_aim_point_W
from shelfpick.planning.next_best_view import (
    candidate_views,
    choose_next_view,
    search_views,
    stop_reason,
)
from shelfpick.planning.view_information import (
    MapGrid,
    subsampled_rays_C,
    voxel_information,
)
from shelfpick.stage_timer import stage
from shelfpick.systems.pick_memory import PickMemory, PickMode


def map_grid_of(label_map: LabelOccupancyMap, target_label: int) -> MapGrid:
    """The map's grid and evidence as the view scoring reads them."""
    grid = label_map.grid
    return MapGrid(
        X_WBox=np.array(grid.X_WBox),
        size_m=np.array(grid.size_m),
        voxel_size_m=grid.voxel_size_m,
        occupancy_log_odds=label_map.occupancy_log_odds_flat(),
        target_log_odds=label_map.log_odds_grid(target_label).reshape(-1),
        observed=np.array(label_map.observed),
        hit_count=np.array(label_map.hit_count) if label_map.config.count_hits else None,
    )


def camera_rays_C(intrinsics, stride_px: int) -> np.ndarray:
    """(3, R) unit rays of the camera, one per ``stride_px`` pixels."""
    k = CameraIntrinsics.coerce(intrinsics)
    return subsampled_rays_C(k.width, k.height, k.fx, k.fy, k.cx, k.cy, stride_px)


class ActiveLookHandlers:
    """The active look-around's steps (see the module docstring)."""

    def _search_next(self, memory: PickMemory, t: float, decision: dict) -> bool:
        """Not found when the look-around would stop: takes the next fixed view not yet taken
        (``search_fixed_views``); False when none is left."""
        if not self._look_around.active.search_fixed_views:
            return False
        if memory.look_search_queue is None:
            with stage("ik_planning"):
                memory.look_search_queue = search_views(
                    self._plant, self._humanoid, memory.q_standing, memory.X_WShelf,
                    self._target_bin, self._look_around, tuple(memory.look_camera_poses),
                )
        if not memory.look_search_queue:
            return False
        view, *memory.look_search_queue = memory.look_search_queue
        decision["stop"] = ""
        decision["search"] = {
            "squat_m": view.viewpoint.squat_m,
            "pitch_offset_deg": view.viewpoint.pitch_offset_deg,
            "left": len(memory.look_search_queue),
        }
        memory.look_decisions = [*memory.look_decisions, decision]
        memory.views = [*memory.views, view.viewpoint]
        memory.look_camera_poses = [*memory.look_camera_poses, view.X_WC]
        self._start_view(memory, t, len(memory.views) - 1)
        return True

    def _target_estimate_W(self, context: Context) -> np.ndarray | None:
        """The fitted model's center when the fit holds, else the segment's centroid, else None."""
        if self._fit_port.HasValue(context):
            fit = self._fit_port.Eval(context)
            if fit is not None and fit.ok:
                return np.asarray(fit.X_WModel)[:3, 3].astype(float)
        centroid_W = np.asarray(self._centroid_port.Eval(context), dtype=float)
        points_W = np.asarray(self._points_port.Eval(context))
        if points_W.ndim == 2 and len(points_W) and np.all(np.isfinite(centroid_W)):
            return centroid_W
        return None

    def _start_active_look(self, context: Context, memory: PickMemory, t: float) -> None:
        """Starts a look-around: the first, or another after a declutter move (which keeps the
        views taken and the standing point)."""
        if memory.q_standing is None:
            q_now, _ = self._commanded_q(memory, t)
            memory.q_standing = np.array(q_now)
            memory.views, memory.look_camera_poses, memory.look_decisions = [], [], []
        memory.look_round_start = len(memory.views)
        memory.look_search_queue = None
        memory.look_estimates = []
        memory.look_stop_reason = ""
        self._next_active_view(context, memory, t)

    def _after_active_view(self, context: Context, memory: PickMemory, t: float) -> None:
        """A view's capture ended: note the target's estimate, then look again or stop."""
        with stage("ik_planning"):
            estimate = self._target_estimate_W(context)
        memory.look_estimates = [*memory.look_estimates, estimate]
        self._next_active_view(context, memory, t)

    def _next_active_view(self, context: Context, memory: PickMemory, t: float) -> None:
        active = self._look_around.active
        label_map = self._map_port.Eval(context) if self._map_port.HasValue(context) else None
        if label_map is None:
            raise RuntimeError(
                "look_around.mode active needs the label map: connect the controller's map "
                "input port"
            )
        estimate = memory.look_estimates[-1] if memory.look_estimates else None
        # Aim at where the target was last seen, also when the latest view lost it.
        seen = [e for e in memory.look_estimates if e is not None]
        p_WAim = seen[-1] if seen else bin_aim_point_W(memory.X_WShelf, self._target_bin)
        segment_W = None
        if estimate is not None:
            segment_W = np.asarray(self._points_port.Eval(context), dtype=float).reshape(-1, 3)
        q_now, _ = self._commanded_q(memory, t)
        with stage("ik_planning"):
            candidates = candidate_views(
                self._plant, self._humanoid, memory.q_standing, memory.X_WShelf, p_WAim, active
            )
            info = voxel_information(
                map_grid_of(label_map, self._target_label), active.information, estimate,
                segment_W,
            )
            choice = choose_next_view(
                info, candidates, q_now, self._velocity_limits, self._config.speed_fraction,
                self._rays_C, active, estimate, tuple(memory.look_camera_poses),
            )
        round_index = len(memory.declutter_moves)
        reference = next(
            (d["choice"]["gain"] for d in memory.look_decisions
             if d["round"] == round_index and d["target_estimate_W"] is not None
             and d["choice"] is not None), None,
        )
        views_taken = len(memory.views) - memory.look_round_start
        reason = stop_reason(views_taken, memory.look_estimates, choice, active, reference)
        decision = {
            "t": t, "round": round_index, "views_taken": views_taken,
            "target_estimate_W": None if estimate is None else estimate.tolist(),
            "choice": None if choice is None else choice.record(),
            "stop": reason,
        }
        if choice is not None and not reason:
            viewpoint = candidates[choice.index].viewpoint
            decision["view"] = {
                "squat_m": viewpoint.squat_m, "base_shift_m": viewpoint.base_shift_m,
                "pitch_offset_deg": viewpoint.pitch_offset_deg,
                "head_pan_rad": viewpoint.head_pan_rad, "head_tilt_rad": viewpoint.head_tilt_rad,
            }
        # Only a sliver of the target (fewer voxels than the model fit needs) is not found yet.
        shell_voxels = len(label_map.occupied_flat_indices(self._target_label))
        hidden = estimate is None or shell_voxels < active.sliver_voxels
        decision["target_voxels"] = shell_voxels
        if reason and hidden and self._search_next(memory, t, decision):
            return
        memory.look_decisions = [*memory.look_decisions, decision]
        if reason:
            memory.look_stop_reason = reason
            memory.log.append((t, f"look-around stops after {views_taken} views: {reason}"))
            memory.view_index = -1
            if self._declutter_wanted(memory, hidden) and (
                self._start_declutter(context, memory, t, label_map)
            ):
                return
            self._set_mode(memory, t, PickMode.PLAN_REACH)
            return
        memory.views = [*memory.views, candidates[choice.index].viewpoint]
        memory.look_camera_poses = [*memory.look_camera_poses, candidates[choice.index].X_WC]
        self._start_view(memory, t, len(memory.views) - 1)
