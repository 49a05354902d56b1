"""Typed descriptions of the world a run builds: where the robot stands, what is in the bins,
and the ordered place (the tote).

These are the scenario's own blocks (``robot``, ``bin_contents``, ``ordered_place``), loaded with
``yaml_load_typed``; the station builds from them and the controller reads the ordered place.
(No ``from __future__ import annotations``: ``yaml_load_typed`` needs the field types as real
types.)
"""

import dataclasses
import math

import numpy as np
from pydrake.common.schema import Transform


@dataclasses.dataclass
class RobotStance:
    """Where the humanoid stands: its planar base joints, in world.

    Attributes:
        base_x_m: World x of the base.
        base_y_m: World y of the base.
        base_yaw_deg: Heading of the base about world z; 180 faces -x (toward a shelf facing +x).
    """

    base_x_m: float = 1.15
    base_y_m: float = 0.0
    base_yaw_deg: float = 180.0

    def base_xy_yaw(self) -> tuple[float, float, float]:
        """The base joints ``(x [m], y [m], yaw [rad])``."""
        return (self.base_x_m, self.base_y_m, math.radians(self.base_yaw_deg))

    def validate(self, prefix: str = "RobotStance") -> None:
        """Raises ValueError naming the first non-finite field."""
        for field in ("base_x_m", "base_y_m", "base_yaw_deg"):
            value = getattr(self, field)
            if not math.isfinite(value):
                raise ValueError(f"{prefix}.{field} must be finite, got {value!r}")


@dataclasses.dataclass
class ItemPlacement:
    """One item in a bin.

    Attributes:
        name: The catalog item name.
        X_BinItem: The item body's pose in the bin frame. When omitted the item gets a random
            collision-free drop pose drawn with the scenario's ``random_seed`` and falls to rest.
            Sampled poses avoid each other but not the given ones: in a bin that mixes both,
            keep the given items clear of where the others may land.
    """

    name: str = ""
    X_BinItem: Transform | None = None


@dataclasses.dataclass
class OrderedPlace:
    """The ordered place: an open tote standing on a pedestal beside the robot (static geometry).

    Attributes:
        p_WToteBottom_m: World position of the center of the tote's bottom; the pedestal fills the
            space from the floor up to it.
        size_m: Outer size of the tote (x, y, z) in world axes.
        wall_thickness_m: Thickness of its walls and bottom.
    """

    p_WToteBottom_m: list[float] = dataclasses.field(default_factory=lambda: [1.0, -0.6, 0.7])
    size_m: list[float] = dataclasses.field(default_factory=lambda: [0.3, 0.4, 0.12])
    wall_thickness_m: float = 0.01

    def wall_boxes_W(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The tote's bottom and four walls as world-axis boxes: name -> (size, center in W)."""
        p_WBottom = np.asarray(self.p_WToteBottom_m, dtype=float)
        size_x, size_y, size_z = (float(value) for value in self.size_m)
        wall = float(self.wall_thickness_m)
        boxes = {
            "tote_bottom": ((size_x, size_y, wall), (0.0, 0.0, wall / 2)),
            "tote_wall_xpos": ((wall, size_y, size_z), (size_x / 2 - wall / 2, 0.0, size_z / 2)),
            "tote_wall_xneg": ((wall, size_y, size_z), (-size_x / 2 + wall / 2, 0.0, size_z / 2)),
            "tote_wall_ypos": ((size_x, wall, size_z), (0.0, size_y / 2 - wall / 2, size_z / 2)),
            "tote_wall_yneg": ((size_x, wall, size_z), (0.0, -size_y / 2 + wall / 2, size_z / 2)),
        }
        return {
            name: (np.asarray(size), p_WBottom + np.asarray(p_BottomBox))
            for name, (size, p_BottomBox) in boxes.items()
        }

    def validate(self, prefix: str = "OrderedPlace") -> None:
        """Raises ValueError naming the first bad field and its value."""
        p = finite_vector(f"{prefix}.p_WToteBottom_m", self.p_WToteBottom_m)
        size = finite_vector(f"{prefix}.size_m", self.size_m)
        for axis, value in zip("xyz", size, strict=True):
            if not value > 0:
                raise ValueError(f"{prefix}.size_m.{axis} must be > 0, got {value!r}")
        if p[2] < 0:
            raise ValueError(f"{prefix}.p_WToteBottom_m.z must be >= 0, got {p[2]!r}")
        wall = self.wall_thickness_m
        if not (wall > 0 and math.isfinite(wall)):
            raise ValueError(f"{prefix}.wall_thickness_m must be > 0, got {wall!r}")
        if 2 * wall >= min(size[0], size[1]) or wall >= size[2]:
            raise ValueError(
                f"{prefix}.wall_thickness_m {wall!r} leaves no room inside a tote of size "
                f"{size.tolist()}"
            )


def finite_vector(field: str, values: list[float], size: int = 3) -> np.ndarray:
    """``values`` as an array; ValueError naming ``field`` unless it holds ``size`` finite
    numbers."""
    if len(values) != size:
        raise ValueError(f"{field} must have {size} numbers, got {list(values)!r}")
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{field} must be finite, got {list(values)!r}")
    return array
