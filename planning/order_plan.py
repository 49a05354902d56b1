"""The order in which a work order's targets are picked: by expected points per second.

Each target is worth its bin's points (10, 15 or 20 by how many items the bin held) times the
chance of picking it, and costs the time a pick takes; the robot picks the targets with the most
expected points per second of simulated time first, so that what the time limit cuts off is
worth the least. The chance and the time are priors by shelf row and clutter
(:class:`OrderPlanConfig`), to be replaced by measured ones.
"""

import dataclasses

import numpy as np

from shelfpick.models.shelf import BIN_NAMES

_ROW_NAMES = ("A-C", "D-F", "G-I", "J-L")


@dataclasses.dataclass
class OrderPlanConfig:
    """Priors of a pick's outcome and duration.

    Attributes:
        row_success: The chance of picking a lone target in each row, top (A-C) to bottom
            (J-L); 0 marks a row the robot cannot serve.
        success_lost_per_item: Chance lost per other item in the target's bin (clutter hides
            and blocks the target).
        min_success: The least chance a servable target keeps however cluttered its bin.
        pick_time_s: Simulated time of one pick in an empty bin.
        time_per_item_s: Extra time per other item in the bin (more views, a declutter move).
    """

    row_success: list[float] = dataclasses.field(default_factory=lambda: [0.15, 0.3, 0.4, 0.4])
    success_lost_per_item: float = 0.03
    min_success: float = 0.05
    pick_time_s: float = 45.0
    time_per_item_s: float = 3.0

    def validate(self, prefix: str = "OrderPlanConfig") -> None:
        """Raises ValueError naming the first bad field and its value."""
        if len(self.row_success) != len(_ROW_NAMES) or not all(
            np.isfinite(p) and 0.0 <= p <= 1.0 for p in self.row_success
        ):
            raise ValueError(f"{prefix}.row_success must be 4 chances in [0, 1] (rows "
                             f"{', '.join(_ROW_NAMES)}), got {self.row_success!r}")
        for name in ("success_lost_per_item", "min_success", "time_per_item_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{name} must be >= 0, got {value!r}")
        if not (np.isfinite(self.pick_time_s) and self.pick_time_s > 0):
            raise ValueError(f"{prefix}.pick_time_s must be > 0, got {self.pick_time_s!r}")


@dataclasses.dataclass(frozen=True)
class PlannedTarget:
    """A target in the planned order, with what the plan expects of it."""

    bin: str
    item: str
    points: int
    success: float
    time_s: float

    @property
    def points_per_s(self) -> float:
        """Expected points per second of simulated time."""
        return self.points * self.success / self.time_s

    def record(self) -> dict:
        """A JSON-able summary."""
        return {"bin": self.bin, "item": self.item, "points": self.points,
                "success": round(self.success, 3), "time_s": round(self.time_s, 1),
                "points_per_s": round(self.points_per_s, 4)}


def row_of(bin_name: str) -> int:
    """The shelf row of ``bin_name``: 0 (A-C, top) to 3 (J-L, bottom)."""
    if bin_name not in BIN_NAMES:
        raise ValueError(f"unknown bin {bin_name!r}")
    return BIN_NAMES.index(bin_name) // 3


def plan_order(
    targets: list[tuple[str, str, int, int]], config: OrderPlanConfig | None = None
) -> list[PlannedTarget]:
    """Orders the targets by expected points per second, best first (ties: bin order).

    Args:
        targets: ``(bin, item, items in its bin at the start, points)`` per work-order entry.
        config: The priors.
    """
    config = config or OrderPlanConfig()
    config.validate()
    planned = []
    for bin_name, item, items_in_bin, points in targets:
        others = max(0, items_in_bin - 1)
        row_success = config.row_success[row_of(bin_name)]
        success = 0.0 if row_success == 0.0 else max(
            config.min_success, row_success - config.success_lost_per_item * others
        )
        planned.append(PlannedTarget(
            bin=bin_name, item=item, points=points, success=success,
            time_s=config.pick_time_s + config.time_per_item_s * others,
        ))
    return sorted(planned, key=lambda p: (-p.points_per_s, BIN_NAMES.index(p.bin)))


__all__ = ["OrderPlanConfig", "PlannedTarget", "plan_order", "row_of"]
