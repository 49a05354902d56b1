"""LabelMapFusion: fuses RGB-D frames into the label occupancy map, only while the camera is still.

A thin Drake adapter over :mod:`shelfpick.perception.label_map` and
:func:`shelfpick.perception.map_integrator.integrate_frame`.

Ports:

* inputs ``depth_image`` (ImageDepth32F, m), ``probabilities`` ((H, W, N) float32, abstract),
  ``X_WC`` (RigidTransform), ``V_WC`` (6-vector ``[w; v]``, the camera's spatial velocity in
  world, from the camera source), ``clip_box``
  (abstract ``BinBox`` in world, or None while the shelf is not localized), optional ``map_epoch``
  (1-vector: the first frame fused after it rises starts a new map; the controller raises it when
  it looks around again after its hand touched the bin's contents);
* outputs ``map`` (the ``LabelOccupancyMap``, or None before the first fused frame),
  ``fusion_stats``
  (:class:`FusionStats`), ``last_frame_points_W`` ((M, 3) float32, the last fused frame's points
  inside the clip box, for the visualizer), ``map_revision`` (1-vector, +1 per fused frame),
  ``frames_wanted`` (1-vector: 1 when the gate may fuse a frame within ``frames_lead_s``; see
  below).

Gate. A periodic unrestricted update at ``period_s`` (the camera rate) reads ``V_WC``, which
comes from the plant's kinematics, not a timer: when ``|v| > max_speed_m_per_s`` or ``|w| >
max_angular_speed_rad_per_s`` the frame is skipped as ``moving`` and the stillness clock resets;
once still, frames are skipped as ``dwell`` until the camera has been still for ``dwell_s``; then
up to ``max_frames_per_still`` frames are fused (0 = every frame while still; the default 1 fuses
each viewpoint once, so every view weighs the same). Without a clip box a frame is skipped as
``no_clip_box``; a frame the integrator rejects (wrong sizes, bad pose) or whose probabilities
are not per-pixel distributions (``perception.input_checks``) as ``bad_input``.
``gate_enabled=False`` fuses every frame (for comparisons). Input ports are evaluated only when
needed (``V_WC`` first), so a skipped frame costs no segmentation.

Frames on demand. ``frames_wanted`` tells the camera source when a frame may be fused soon: the
camera is still, the dwell ends within ``frames_lead_s``, and the still period's frame cap is
not reached by the frame this tick fuses (that frame comes from the samples before it). A sensor
that renders only then (``RgbdTimingModel``'s ``frames_wanted`` input) renders a few frames per
still period instead of one per camera period, and the frames the gate fuses are the same: the
lead covers the frames the sensor's lag pairs with the fused one.

State. The map lives in abstract state copy-on-write: a fused frame integrates into a copy of the
map and stores the copy, so contexts never share a mutable map, while skipped frames (and Drake's
per-step state copies) cost nothing (:class:`FusionState` copies share the map object, which is
never modified in place once stored). The map is built at the first fused frame from that frame's
clip box and keeps that grid afterwards (until ``map_epoch`` rises).
"""

import copy
import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, LeafSystem, State
from pydrake.systems.sensors import CameraInfo, ImageDepth32F

from shelfpick.perception.camera_model import CameraIntrinsics, depth_image_to_points_W
from shelfpick.perception.input_checks import check_probability_image
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.map_integrator import integrate_frame
from shelfpick.stage_timer import stage

SKIP_REASONS = ("moving", "dwell", "still_cap", "no_clip_box", "bad_input")
_MAX_LAST_FRAME_POINTS = 20000


@dataclasses.dataclass
class LabelMapFusionConfig:
    """When a frame may update the map: only while the camera is still (the scenario's
    ``gating`` block).

    Attributes:
        max_speed_m_per_s: Largest camera speed at which the camera counts as still.
        max_angular_speed_rad_per_s: Largest camera angular speed at which it counts as still.
        dwell_s: How long the camera must have been still before a frame is fused.
        max_frames_per_still: Frames fused per still period (0 = no limit).
        gate_enabled: False fuses every frame whatever the motion (for comparisons).
    """

    max_speed_m_per_s: float = 0.01
    max_angular_speed_rad_per_s: float = 0.02
    dwell_s: float = 0.3
    max_frames_per_still: int = 1
    gate_enabled: bool = True

    def validate(self, prefix: str = "LabelMapFusionConfig") -> None:
        """Raises ValueError naming the first bad field and value."""
        for field in ("max_speed_m_per_s", "max_angular_speed_rad_per_s"):
            value = getattr(self, field)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}.{field} must be > 0, got {value!r}")
        if not (math.isfinite(self.dwell_s) and self.dwell_s >= 0):
            raise ValueError(f"{prefix}.dwell_s must be >= 0, got {self.dwell_s!r}")
        if int(self.max_frames_per_still) != self.max_frames_per_still or (
            self.max_frames_per_still < 0
        ):
            raise ValueError(
                f"{prefix}.max_frames_per_still must be an integer >= 0, got "
                f"{self.max_frames_per_still!r}"
            )


@dataclasses.dataclass(frozen=True)
class FusionStats:
    """Counts of the fusion's decisions.

    Attributes:
        frames_fused: Frames integrated into the map.
        frames_skipped: Reason -> frames skipped for it (see :data:`SKIP_REASONS`).
        last_decision: ``"fused"``, a skip reason, or ``"none"`` before the first update.
        last_error: The integrator's message for the last ``bad_input`` frame.
        still_since_s: When the camera last became still (NaN while moving).
    """

    frames_fused: int = 0
    frames_skipped: dict = dataclasses.field(
        default_factory=lambda: dict.fromkeys(SKIP_REASONS, 0)
    )
    last_decision: str = "none"
    last_error: str = ""
    still_since_s: float = float("nan")

    @property
    def total_skipped(self) -> int:
        return int(sum(self.frames_skipped.values()))


@dataclasses.dataclass(frozen=True)
class FusionState:
    """The fusion's abstract state (copies share the map, which is never mutated once stored)."""

    label_map: LabelOccupancyMap | None = None
    stats: FusionStats = dataclasses.field(default_factory=FusionStats)
    fused_this_still: int = 0
    revision: int = 0
    epoch: int = 0
    last_frame_points_W: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((0, 3), np.float32)
    )

    def __deepcopy__(self, memo):
        # Immutable value semantics: sharing is safe, and it keeps Drake's per-step state copies
        # from copying a map of tens of megabytes.
        return self


class LabelMapFusion(LeafSystem):
    """The velocity-gated label-map fusion (see the module docstring).

    Args:
        intrinsics: The depth camera's intrinsics (``CameraIntrinsics`` or ``CameraInfo``).
        config: The gate's settings.
        map_config: The label map's settings (voxel size, labels, clamps, carving).
        period_s: Period of the fusion update (the camera's frame period).
        target_label: The label a target-only map (``map_config.target_only``) keeps.
        frames_lead_s: How long before the dwell ends ``frames_wanted`` turns 1 (None: two and
            a half periods, enough for a sensor whose depth lags its color by one frame).
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics | CameraInfo,
        config: LabelMapFusionConfig | None = None,
        map_config: LabelMapConfig | None = None,
        *,
        period_s: float = 1.0 / 30.0,
        target_label: int | None = None,
        frames_lead_s: float | None = None,
    ):
        super().__init__()
        intrinsics = CameraIntrinsics.coerce(intrinsics)
        self._intrinsics = intrinsics
        self._config = copy.deepcopy(config) if config is not None else LabelMapFusionConfig()
        self._config.validate()
        self._map_config = (
            copy.deepcopy(map_config) if map_config is not None else LabelMapConfig()
        )
        self._map_config.validate()
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"LabelMapFusion period_s must be > 0, got {period_s!r}")
        self._target_label = target_label
        self._frames_lead_s = 2.5 * period_s if frames_lead_s is None else frames_lead_s
        if not (math.isfinite(self._frames_lead_s) and self._frames_lead_s >= 0):
            raise ValueError(
                f"LabelMapFusion frames_lead_s must be >= 0, got {frames_lead_s!r}"
            )

        self._depth_port = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F())
        )
        self._probabilities_port = self.DeclareAbstractInputPort(
            "probabilities", Value[object](np.zeros((0, 0, self._map_config.num_labels)))
        )
        self._X_WC_port = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        self._V_WC_port = self.DeclareVectorInputPort("V_WC", 6)
        self._clip_box_port = self.DeclareAbstractInputPort("clip_box", Value[object](None))
        # Optional: the first frame fused after it rises starts a new map.
        self._epoch_port = self.DeclareVectorInputPort("map_epoch", 1)
        self._state_index = self.DeclareAbstractState(Value[object](FusionState()))
        state_only = {self.abstract_state_ticket(self._state_index)}
        self.DeclareAbstractOutputPort(
            "map", lambda: Value[object](None),
            lambda context, output: output.set_value(self._state(context).label_map),
            prerequisites_of_calc=state_only,
        )
        self.DeclareAbstractOutputPort(
            "fusion_stats", lambda: Value[object](FusionStats()),
            lambda context, output: output.set_value(self._state(context).stats),
            prerequisites_of_calc=state_only,
        )
        self.DeclareAbstractOutputPort(
            "last_frame_points_W", lambda: Value[object](np.zeros((0, 3), np.float32)),
            lambda context, output: output.set_value(self._state(context).last_frame_points_W),
            prerequisites_of_calc=state_only,
        )
        self.DeclareVectorOutputPort(
            "map_revision", 1,
            lambda context, output: output.SetFromVector([self._state(context).revision]),
            prerequisites_of_calc=state_only,
        )
        self.DeclareVectorOutputPort(
            "frames_wanted", 1,
            lambda context, output: output.SetFromVector([float(self.frames_wanted(context))]),
            prerequisites_of_calc={
                self.time_ticket(), self._V_WC_port.ticket(), self._clip_box_port.ticket(),
                self.abstract_state_ticket(self._state_index),
            },
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)

    @property
    def config(self) -> LabelMapFusionConfig:
        return self._config

    @property
    def map_config(self) -> LabelMapConfig:
        return self._map_config

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    def _state(self, context: Context) -> FusionState:
        return context.get_abstract_state(self._state_index).get_value()

    def set_initial_map(self, context: Context, label_map: LabelOccupancyMap) -> None:
        """Starts the fusion in ``context`` from ``label_map`` (an earlier map of the same bin: a
        work order's second try of a target) instead of from nothing; frames fuse into it.

        Raises:
            ValueError: when the map was built with other map settings than this fusion's.
        """
        if label_map.config != self._map_config:
            raise ValueError(f"the initial map's settings {label_map.config} differ from the "
                             f"fusion's {self._map_config}")
        context.get_mutable_abstract_state(self._state_index).set_value(
            FusionState(label_map=label_map)
        )

    # ---- the gate and the update -----------------------------------------------------------

    def _stillness(self, context: Context, state: FusionState) -> tuple[bool, float, int]:
        """(moving, still since when, frames fused this still) at the context's time."""
        config = self._config
        still_since = state.stats.still_since_s
        fused_this_still = state.fused_this_still
        moving = False
        if config.gate_enabled:
            V_WC = self._V_WC_port.Eval(context)
            angular_speed = float(np.linalg.norm(V_WC[:3]))
            speed = float(np.linalg.norm(V_WC[3:]))
            moving = not (
                speed <= config.max_speed_m_per_s
                and angular_speed <= config.max_angular_speed_rad_per_s
            )
            if moving:
                still_since, fused_this_still = float("nan"), 0
            elif np.isnan(still_since):
                still_since = context.get_time()
        return moving, still_since, fused_this_still

    def frames_wanted(self, context: Context) -> bool:
        """Whether the gate may fuse a frame within ``frames_lead_s`` (the ``frames_wanted``
        output)."""
        config = self._config
        if not config.gate_enabled:
            return True
        moving, still_since, fused_this_still = self._stillness(context, self._state(context))
        cap = config.max_frames_per_still
        if moving or 0 < cap <= fused_this_still:
            return False
        still_for_s = context.get_time() - still_since
        if (cap - fused_this_still == 1 and still_for_s >= config.dwell_s - 1e-9
                and self._clip_box_port.Eval(context) is not None):
            return False  # this tick fuses the last frame of the still (from earlier samples)
        return still_for_s >= config.dwell_s - self._frames_lead_s - 1e-9

    def gate_decision(self, context: Context) -> tuple[str, FusionState]:
        """Returns (``"fuse"`` or a skip reason, the state with the stillness bookkeeping
        advanced) for the current context, without integrating."""
        config = self._config
        state = self._state(context)
        stats = state.stats
        now = context.get_time()
        moving, still_since, fused_this_still = self._stillness(context, state)
        state = dataclasses.replace(
            state,
            stats=dataclasses.replace(stats, still_since_s=still_since),
            fused_this_still=fused_this_still,
        )
        if config.gate_enabled:
            if moving:
                return "moving", state
            # A tiny tolerance: a dwell that is a whole number of periods is met on its tick.
            if now - still_since < config.dwell_s - 1e-9:
                return "dwell", state
            if 0 < config.max_frames_per_still <= fused_this_still:
                return "still_cap", state
        if self._clip_box_port.Eval(context) is None:
            return "no_clip_box", state
        return "fuse", state

    def _update(self, context: Context, drake_state: State) -> None:
        decision, state = self.gate_decision(context)
        if decision == "fuse":
            with stage("fusion"):
                state, decision, error = self._fuse(context, state)
        else:
            error = state.stats.last_error
        stats = state.stats
        if decision != "fused":
            skipped = dict(stats.frames_skipped)
            skipped[decision] += 1
            stats = dataclasses.replace(stats, frames_skipped=skipped)
        stats = dataclasses.replace(stats, last_decision=decision, last_error=error)
        drake_state.get_mutable_abstract_state(self._state_index).set_value(
            dataclasses.replace(state, stats=stats)
        )

    def _epoch(self, context: Context) -> int:
        if not self._epoch_port.HasValue(context):
            return 0
        return int(self._epoch_port.Eval(context)[0])

    def _fuse(self, context: Context, state: FusionState) -> tuple[FusionState, str, str]:
        clip_box = self._clip_box_port.Eval(context)
        depth_image = self._depth_port.Eval(context)
        probabilities = self._probabilities_port.Eval(context)
        X_WC = self._X_WC_port.Eval(context)
        try:
            depth = np.asarray(depth_image.data)[:, :, 0] if depth_image.size() else np.zeros(
                (0, 0), np.float32
            )
            epoch = self._epoch(context)
            if state.label_map is None or epoch > state.epoch:
                label_map = LabelOccupancyMap(
                    clip_box.X_ShelfBin, clip_box.size_m, self._map_config,
                    target_label=self._target_label,
                )
            else:
                label_map = copy.deepcopy(state.label_map)
            # A probability image that is no per-pixel distribution would bias every voxel.
            check_probability_image(probabilities)
            integrate_frame(label_map, depth, probabilities, self._intrinsics, X_WC)
        except (ValueError, AttributeError) as error:
            return state, "bad_input", str(error)
        points_W, _ = depth_image_to_points_W(
            depth, self._intrinsics, X_WC, self._map_config.min_depth_m,
            self._map_config.max_depth_m,
        )
        points_W = points_W[label_map.grid.points_to_voxels(points_W)[1]]
        if len(points_W) > _MAX_LAST_FRAME_POINTS:
            points_W = points_W[:: len(points_W) // _MAX_LAST_FRAME_POINTS + 1]
        stats = dataclasses.replace(state.stats, frames_fused=state.stats.frames_fused + 1)
        return (
            dataclasses.replace(
                state,
                label_map=label_map,
                stats=stats,
                fused_this_still=state.fused_this_still + 1,
                revision=state.revision + 1,
                epoch=epoch,
                last_frame_points_W=points_W,
            ),
            "fused",
            "",
        )
