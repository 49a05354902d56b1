"""ShelfLocalizer: the shelf's pose (and every bin's clip box) from the checkerboards on its front.

A thin Drake adapter over :func:`shelfpick.perception.checkerboard_localization.localize_shelf`.

Ports:

* inputs ``color_image`` (ImageRgba8U), ``depth_image`` (ImageDepth32F, meters), ``X_WC``
  (RigidTransform, the camera pose at the color frame's instant);
* outputs ``X_WShelf`` (RigidTransform), ``bin_boxes_W`` (dict bin name -> ``BinBox`` in world,
  empty when no estimate exists yet), ``target_bin_box_W`` (the ``BinBox`` of the constructor's
  ``target_bin``, or None), ``status`` (:class:`ShelfLocalizerStatus`).

Every board the frame shows as a whole enters one PnP (``status.boards`` names them); the strip
and base-top boards put at least one in each of the 48 look-around views of bins G, H, I and K
at 640 x 480 (checked by rendering), and none is in frame when the head looks elsewhere.

Searching a 640 x 480 frame for all the boards costs a few hundred milliseconds, so with a
``update_period_s`` the search runs only in the periodic unrestricted update, and not again while
the camera has not moved since the last search (``RESEARCH_MOTION_M``, ``RESEARCH_MOTION_DEG``:
the shelf is fixed, so the same pose sees the same boards). The update stores that search's
result and *holds* the last good estimate in abstract state; the outputs are pure functions of
that state (the last search's result when it found a board, ``status.source == "frame"``, else the
held estimate, ``"held"``, else nothing, ``"none"``: ``X_WShelf`` is the identity and
``bin_boxes_W`` is empty), so evaluating them (the map fusion's clip box, at the camera rate)
costs nothing. With ``update_period_s=None`` there is no state update and the outputs come from
searching the current input frame on demand (cached by Drake on the inputs).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, LeafSystem, State, ValueProducer
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageRgba8U

from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.checkerboard_localization import (
    CheckerboardLocalizerConfig,
    LocalizationResult,
    localize_shelf,
    pose_error,
)
from shelfpick.stage_timer import stage


@dataclasses.dataclass(frozen=True)
class ShelfLocalizerStatus:
    """What the localizer's outputs are based on.

    Attributes:
        visible: Whether a board was found in the searched frame (the last search's with an
            ``update_period_s``, else the current input frame).
        source: ``"frame"`` (this frame's estimate), ``"held"`` (the last good one) or
            ``"none"``.
        reason: The searched frame's outcome (why not visible, or ``"pnp+depth"`` ...).
        reprojection_error_px: The searched frame's PnP error (NaN when not found).
        depth_points: Depth points of the searched frame's plane fit.
        held_time_s: When the held estimate was taken (NaN when none is held).
        boards: Names of the boards found in the searched frame.
    """

    visible: bool
    source: str
    reason: str
    reprojection_error_px: float = float("nan")
    depth_points: int = 0
    held_time_s: float = float("nan")
    boards: tuple[str, ...] = ()


# The periodic update searches again only when the camera moved more than this since the last
# search.
RESEARCH_MOTION_M = 0.002
RESEARCH_MOTION_DEG = 0.2


@dataclasses.dataclass(frozen=True)
class _Held:
    X_WShelf: RigidTransform | None = None
    time_s: float = float("nan")
    last_result: LocalizationResult | None = None
    last_X_WC: RigidTransform | None = None


class ShelfLocalizer(LeafSystem):
    """Estimates ``X_WShelf`` from the shelf's checkerboard and publishes the bins' clip boxes.

    Args:
        intrinsics: The color (= depth) camera's intrinsics: a ``CameraIntrinsics`` or a Drake
            ``CameraInfo``. For images rendered by Drake's VTK pass
            ``rendered_image_intrinsics(...)`` (the renderer's half-pixel shift).
        config: The localization settings.
        target_bin: When given, ``target_bin_box_W`` outputs that bin's box.
        update_period_s: Period of the hold update (None: no state update; the outputs then
            come from the current frame only).
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics | CameraInfo,
        config: CheckerboardLocalizerConfig | None = None,
        target_bin: str | None = None,
        update_period_s: float | None = 1.0 / 30.0,
    ):
        super().__init__()
        intrinsics = CameraIntrinsics.coerce(intrinsics)
        if target_bin is not None and target_bin not in BIN_NAMES:
            raise ValueError(f"target_bin {target_bin!r} is not one of {', '.join(BIN_NAMES)}")
        if update_period_s is not None and not (
            np.isfinite(update_period_s) and update_period_s > 0
        ):
            raise ValueError(f"update_period_s must be None or > 0, got {update_period_s}")
        self._intrinsics = intrinsics
        self._config = config if config is not None else CheckerboardLocalizerConfig()
        self._config.validate()
        self._target_bin = target_bin
        self._searches_in_update = update_period_s is not None

        self._color_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        self._depth_port = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F())
        )
        self._X_WC_port = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        self._held_index = self.DeclareAbstractState(Value[object](_Held()))
        frame_result = self.DeclareCacheEntry(
            "frame_result",
            ValueProducer(allocate=lambda: Value[object](None), calc=self._calc_frame_result),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        self._frame_result = frame_result
        held_ticket = self.abstract_state_ticket(self._held_index)
        estimate_prerequisites = (
            {held_ticket} if self._searches_in_update else {frame_result.ticket(), held_ticket}
        )
        self.DeclareAbstractOutputPort(
            "X_WShelf",
            lambda: AbstractValue.Make(RigidTransform()),
            self._calc_X_WShelf,
            prerequisites_of_calc=estimate_prerequisites,
        )
        self.DeclareAbstractOutputPort(
            "bin_boxes_W",
            lambda: Value[object]({}),
            self._calc_bin_boxes_W,
            prerequisites_of_calc=estimate_prerequisites,
        )
        self.DeclareAbstractOutputPort(
            "target_bin_box_W",
            lambda: Value[object](None),
            self._calc_target_bin_box_W,
            prerequisites_of_calc=estimate_prerequisites,
        )
        self.DeclareAbstractOutputPort(
            "status",
            lambda: Value[object](ShelfLocalizerStatus(False, "none", "no evaluation yet")),
            self._calc_status,
            prerequisites_of_calc=estimate_prerequisites,
        )
        if update_period_s is not None:
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                update_period_s, 0.0, self._update_held
            )

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    def _calc_frame_result(self, context: Context, value) -> None:
        color = self._color_port.Eval(context)
        depth = self._depth_port.Eval(context)
        X_WC = self._X_WC_port.Eval(context)
        if color.width() == 0 or color.height() == 0:
            value.set_value(LocalizationResult(False, "empty color image"))
            return
        depth_array = None
        if depth.width() and depth.height():
            depth_array = np.asarray(depth.data[:, :, 0])
        with stage("localization"):
            value.set_value(
                localize_shelf(color.data, depth_array, self._intrinsics, X_WC, self._config)
            )

    def _estimate(self, context: Context) -> tuple[RigidTransform | None, ShelfLocalizerStatus]:
        held: _Held = context.get_abstract_state(self._held_index).get_value()
        if not self._searches_in_update:
            result: LocalizationResult = self._frame_result.Eval(context)
        elif held.last_result is not None:
            result = held.last_result
        else:
            result = LocalizationResult(False, "not searched yet (no periodic update has run)")
        if result.visible:
            X_WShelf, source = result.X_WShelf, "frame"
        elif held.X_WShelf is not None:
            X_WShelf, source = held.X_WShelf, "held"
        else:
            X_WShelf, source = None, "none"
        status = ShelfLocalizerStatus(
            visible=result.visible,
            source=source,
            reason=result.reason,
            reprojection_error_px=result.reprojection_error_px,
            depth_points=result.depth_points,
            held_time_s=held.time_s,
            boards=result.boards_found,
        )
        return X_WShelf, status

    def _calc_X_WShelf(self, context: Context, output) -> None:
        X_WShelf, _ = self._estimate(context)
        output.set_value(X_WShelf if X_WShelf is not None else RigidTransform())

    def _calc_bin_boxes_W(self, context: Context, output) -> None:
        X_WShelf, _ = self._estimate(context)
        boxes = {} if X_WShelf is None else {
            name: bin_inner_box_W(name, X_WShelf) for name in BIN_NAMES
        }
        output.set_value(boxes)

    def _calc_target_bin_box_W(self, context: Context, output) -> None:
        X_WShelf, _ = self._estimate(context)
        if X_WShelf is None or self._target_bin is None:
            output.set_value(None)
        else:
            output.set_value(bin_inner_box_W(self._target_bin, X_WShelf))

    def _calc_status(self, context: Context, output) -> None:
        output.set_value(self._estimate(context)[1])

    def _update_held(self, context: Context, state: State) -> None:
        held: _Held = context.get_abstract_state(self._held_index).get_value()
        X_WC = self._X_WC_port.Eval(context)
        if held.last_result is not None and held.last_X_WC is not None:
            moved_m, moved_deg = pose_error(X_WC, held.last_X_WC)
            if moved_m <= RESEARCH_MOTION_M and moved_deg <= RESEARCH_MOTION_DEG:
                return
        result: LocalizationResult = self._frame_result.Eval(context)
        if result.visible:
            held = _Held(result.X_WShelf, context.get_time(), result, X_WC)
        else:
            held = dataclasses.replace(held, last_result=result, last_X_WC=X_WC)
        state.get_mutable_abstract_state(self._held_index).set_value(held)
