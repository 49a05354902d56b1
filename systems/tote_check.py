"""ToteCheckSystem: the head camera's frame -> how many target pixels lie inside the tote (a thin
adapter over :func:`shelfpick.perception.tote_check.target_pixels_in_box`).

Ports: inputs ``depth_image`` (a Drake ``ImageDepth32F``), ``probabilities`` ((H, W, N) float32,
the segmenter's output for the same frame) and ``X_WC`` (the camera pose); output
``pixels_in_tote`` (4-vector: the depth returns inside the tote above its floor, how many of
them the segmenter labels as the target, the other label it gives most of the rest (-1: none)
and how many it gives that label). Computed only when evaluated: the controller reads
it once, when it checks the place.
"""

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from shelfpick.models.scene_config import OrderedPlace
from shelfpick.perception.camera_model import CameraIntrinsics
from shelfpick.perception.tote_check import ToteBox, pixels_in_tote


class ToteCheckSystem(LeafSystem):
    """Counts what the head camera sees inside the ordered tote.

    Args:
        intrinsics: The head camera's intrinsics.
        target_label: The target's label.
        ordered_place: The tote.
    """

    def __init__(self, intrinsics: CameraIntrinsics, target_label: int,
                 ordered_place: OrderedPlace):
        super().__init__()
        ordered_place.validate("ordered_place")
        self._intrinsics = CameraIntrinsics.coerce(intrinsics)
        self._target_label = int(target_label)
        self._box = ToteBox.from_tote(
            ordered_place.p_WToteBottom_m, ordered_place.size_m, ordered_place.wall_thickness_m
        )
        self._depth_port = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F())
        )
        self._probabilities_port = self.DeclareAbstractInputPort(
            "probabilities", Value[object](None)
        )
        self._X_WC_port = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        self.DeclareVectorOutputPort("pixels_in_tote", 4, self._calc_pixels)

    @property
    def tote_box(self) -> ToteBox:
        return self._box

    def _calc_pixels(self, context: Context, output: BasicVector) -> None:
        probabilities = self._probabilities_port.Eval(context)
        depth = self._depth_port.Eval(context)
        if probabilities is None or np.size(probabilities) == 0 or depth.size() == 0:
            output.SetFromVector([0.0, 0.0, -1.0, 0.0])
            return
        view = pixels_in_tote(
            np.asarray(depth.data)[:, :, 0], probabilities, self._intrinsics,
            self._X_WC_port.Eval(context), self._target_label, self._box,
        )
        output.SetFromVector([float(view.object_pixels), float(view.target_pixels),
                              float(view.other_label), float(view.other_label_pixels)])
