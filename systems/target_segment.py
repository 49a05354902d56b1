"""TargetSegmentSystem: the fused map -> the target's segment (a thin adapter over
:func:`shelfpick.perception.target_segment.target_segment`).

Ports: input ``map`` (a ``LabelOccupancyMap``, or None before the first fused frame); outputs
``target_points_W`` ((N, 3) float32 voxel centers), ``centroid_W`` (3-vector, NaN when empty) and
``target_mask`` (the bool grid, or None). The segment is computed once per map (a cache entry
that depends only on the map input), so the controller, the visualizer and measurement share it.
"""

from pydrake.common.value import Value
from pydrake.systems.framework import Context, LeafSystem, ValueProducer

from shelfpick.perception.target_segment import (
    EMPTY_SEGMENT,
    TargetSegment,
    TargetSegmentConfig,
    target_segment,
)
from shelfpick.stage_timer import stage


class TargetSegmentSystem(LeafSystem):
    """The target's segment of the map.

    Args:
        target_label: The target's label.
        config: How the segment is taken (solid completion on or off).
    """

    def __init__(self, target_label: int, config: TargetSegmentConfig | None = None):
        super().__init__()
        self._target_label = int(target_label)
        self._config = config if config is not None else TargetSegmentConfig()
        self._map_port = self.DeclareAbstractInputPort("map", Value[object](None))
        self._segment = self.DeclareCacheEntry(
            "segment",
            ValueProducer(allocate=lambda: Value[object](EMPTY_SEGMENT), calc=self._calc_segment),
            prerequisites_of_calc={self._map_port.ticket()},
        )
        only_segment = {self._segment.ticket()}
        self.DeclareAbstractOutputPort(
            "target_points_W",
            lambda: Value[object](EMPTY_SEGMENT.points_W),
            lambda context, output: output.set_value(self.segment(context).points_W),
            prerequisites_of_calc=only_segment,
        )
        self.DeclareVectorOutputPort(
            "centroid_W",
            3,
            lambda context, output: output.SetFromVector(self.segment(context).centroid_W),
            prerequisites_of_calc=only_segment,
        )
        self.DeclareAbstractOutputPort(
            "target_mask",
            lambda: Value[object](None),
            lambda context, output: output.set_value(self.segment(context).mask),
            prerequisites_of_calc=only_segment,
        )

    @property
    def target_label(self) -> int:
        return self._target_label

    @property
    def config(self) -> TargetSegmentConfig:
        return self._config

    def segment(self, context: Context) -> TargetSegment:
        """The segment of the map in ``context``."""
        return self._segment.Eval(context)

    def _calc_segment(self, context: Context, value) -> None:
        label_map = self._map_port.Eval(context)
        with stage("target_segment"):
            value.set_value(target_segment(label_map, self._target_label, self._config))



