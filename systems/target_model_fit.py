"""TargetModelFitSystem: the fused map -> the target's catalog model fitted to it (a thin adapter
over :func:`shelfpick.perception.target_fit.fit_target_to_map`).

Ports: inputs ``map`` (a ``LabelOccupancyMap``, or None before the first fused frame) and
``target_bin_box_W`` (the target bin's inner ``BinBox`` at the estimated shelf pose, or None);
outputs ``target_fit`` (a ``ModelFit``, or None without a map) and ``obstacle_points_W`` ((K, 3)
centers of other items' occupied voxels and of target voxels the fit set aside, the grasp's
clearance evidence). Both come from one cache entry that depends only on the inputs, so the fit
runs once per map, and only when a consumer asks (the controller, when it plans the reach).
"""

import dataclasses

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import Context, LeafSystem, ValueProducer

from shelfpick.models.catalog import CatalogItem
from shelfpick.perception.model_fit import ModelFit, ModelFitConfig
from shelfpick.perception.target_fit import fit_target_to_map
from shelfpick.stage_timer import stage


@dataclasses.dataclass(frozen=True)
class _FitResult:
    fit: ModelFit | None
    obstacle_points_W: np.ndarray


_EMPTY = _FitResult(fit=None, obstacle_points_W=np.zeros((0, 3)))


class TargetModelFitSystem(LeafSystem):
    """The target's model fitted to the map.

    Args:
        item: The target's catalog entry (its shape and dimensions: the order's item database).
        config: The fit's settings.
    """

    def __init__(self, item: CatalogItem, config: ModelFitConfig | None = None):
        super().__init__()
        self._item = item
        self._config = config
        self._map_port = self.DeclareAbstractInputPort("map", Value[object](None))
        self._bin_box_port = self.DeclareAbstractInputPort(
            "target_bin_box_W", Value[object](None)
        )
        self._result = self.DeclareCacheEntry(
            "fit",
            ValueProducer(allocate=lambda: Value[object](_EMPTY), calc=self._calc_fit),
            prerequisites_of_calc={self._map_port.ticket(), self._bin_box_port.ticket()},
        )
        only_fit = {self._result.ticket()}
        self.DeclareAbstractOutputPort(
            "target_fit",
            lambda: Value[object](None),
            lambda context, output: output.set_value(self._result.Eval(context).fit),
            prerequisites_of_calc=only_fit,
        )
        self.DeclareAbstractOutputPort(
            "obstacle_points_W",
            lambda: Value[object](_EMPTY.obstacle_points_W),
            lambda context, output: output.set_value(
                self._result.Eval(context).obstacle_points_W
            ),
            prerequisites_of_calc=only_fit,
        )

    @property
    def item(self) -> CatalogItem:
        return self._item

    def _calc_fit(self, context: Context, value) -> None:
        label_map = self._map_port.Eval(context)
        bin_box = self._bin_box_port.Eval(context)
        if label_map is None or bin_box is None:
            value.set_value(_EMPTY)
            return
        with stage("model_fit"):
            target_fit = fit_target_to_map(label_map, self._item, bin_box, self._config)
        value.set_value(
            _FitResult(fit=target_fit.fit, obstacle_points_W=target_fit.obstacle_points_W)
        )
