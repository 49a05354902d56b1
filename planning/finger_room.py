"""Where the open hand fits in a bin: the fingers beside the item, the palm and the wrist inside
the walls (the geometry of :mod:`shelfpick.planning.grasp_candidates`' layouts).

Everything here is in the bin's horizontal plane (``*_xy``, the bin frame's x toward the opening
and y across). Walls are half-planes ``n . p_xy <= b``; a *shift* moves the tool along the
closing axis from the line through the item's center.
"""

import dataclasses

import numpy as np

from shelfpick.models.humanoid import FINGER_PAD_THICKNESS_M, GRIPPER_OPEN_M

Walls = list[tuple[np.ndarray, float]]


@dataclasses.dataclass(frozen=True)
class HandPoint:
    """A point of the hand other than the fingers, relative to the tool: ``lateral_m`` along the
    closing axis, ``back_m`` against ``across_xy`` (behind the tool, for a front pinch's
    horizontal approach), kept ``radius_m`` inside the walls."""

    lateral_m: float
    back_m: float
    radius_m: float = 0.0


@dataclasses.dataclass(frozen=True)
class FingerMargins:
    """The room the fingers want: ``gap_m`` between an item's face and a finger when the walls
    allow it, at least ``least_m``; ``wall_clearance_m`` is kept from a wall (reported in the
    refusals)."""

    gap_m: float
    least_m: float
    wall_clearance_m: float


def max_inner_distance_m(
    center_xy: np.ndarray,
    direction_xy: np.ndarray,
    perpendicular_xy: np.ndarray,
    pad_half_extent_m: float,
    walls: Walls,
) -> float:
    """How far from ``center_xy`` along ``direction_xy`` a finger's inner face may be, with the
    finger (``FINGER_PAD_THICKNESS_M`` thick, ``pad_half_extent_m`` either side along
    ``perpendicular_xy``) inside every wall half-plane ``n . p <= b``."""
    limit = np.inf
    for normal, offset in walls:
        along = float(normal @ direction_xy)
        if along <= 1e-9:
            continue
        spread = pad_half_extent_m * abs(float(normal @ perpendicular_xy))
        reach = float(normal @ center_xy) + spread
        limit = min(limit, (offset - reach) / along - FINGER_PAD_THICKNESS_M)
    return limit


def finger_placement(
    half_width_m: float, limits_m: tuple[float, float], margins: FingerMargins
) -> tuple[float, float] | str:
    """Returns ``(opening per finger, tool shift along the closing axis)`` for an item
    ``2 * half_width_m`` wide whose inner finger faces may be at most ``limits_m`` (+ side, -
    side) from its center; or why no placement fits."""
    wanted = half_width_m + margins.gap_m
    least = half_width_m + margins.least_m
    d_plus, d_minus = (min(wanted, limit) for limit in limits_m)
    if min(d_plus, d_minus) < least:
        side = "+" if d_plus < least else "-"
        gap = min(limits_m) - half_width_m + FINGER_PAD_THICKNESS_M + margins.wall_clearance_m
        needed = FINGER_PAD_THICKNESS_M + margins.least_m + margins.wall_clearance_m
        return (
            f"no room for a finger between the item and the wall on its {side} side "
            f"({gap * 1000:.0f} mm, a finger needs {needed * 1000:.0f} mm)"
        )
    opening_m = (d_plus + d_minus) / 2
    if opening_m > GRIPPER_OPEN_M:
        if least > GRIPPER_OPEN_M:
            return (
                f"the target is {2 * half_width_m:.3f} m wide along the closing axis; the open "
                f"gripper spans {2 * GRIPPER_OPEN_M:.3f} m"
            )
        excess = opening_m - GRIPPER_OPEN_M
        d_plus, d_minus = d_plus - excess, d_minus - excess
        opening_m = GRIPPER_OPEN_M
    return float(opening_m), float((d_plus - d_minus) / 2)


def hand_shift_range(
    p_xy: np.ndarray, closing_xy: np.ndarray, across_xy: np.ndarray,
    points: list[HandPoint], walls: Walls,
) -> tuple[float, float] | str:
    """The tool shifts along ``closing_xy`` (from ``p_xy``) that keep every hand point inside
    the walls, as ``(lowest, highest)``; or why none does."""
    lowest, highest = -np.inf, np.inf
    for point in points:
        p_point = p_xy + point.lateral_m * closing_xy - point.back_m * across_xy
        for normal, offset in walls:
            room = offset - point.radius_m - float(normal @ p_point)
            along = float(normal @ closing_xy)
            if abs(along) < 1e-9:
                if room < 0:
                    return f"the hand reaches {-room * 1000:.0f} mm past a wall behind the item"
            elif along > 0:
                highest = min(highest, room / along)
            else:
                lowest = max(lowest, room / along)
    if lowest > highest:
        return (
            f"the hand (palm and wrist) does not fit between the walls here "
            f"({(lowest - highest) * 1000:.0f} mm short)"
        )
    return float(lowest), float(highest)


def place_fingers(
    p_xy: np.ndarray, closing_xy: np.ndarray, across_xy: np.ndarray, pad_half_extent_m: float,
    width_m: float, walls: Walls, margins: FingerMargins, hand_points: list[HandPoint],
) -> tuple[float, float] | str:
    """:func:`finger_placement` for an item ``width_m`` wide centered at ``p_xy``, with each
    finger's room to the walls on either side along ``closing_xy`` (a pad reaching
    ``pad_half_extent_m`` along ``across_xy``), the tool then shifted as little as keeps the
    ``hand_points`` (palm, wrist) inside the walls; or why the hand does not fit."""
    limits = tuple(
        max_inner_distance_m(p_xy, sign * closing_xy, across_xy, pad_half_extent_m, walls)
        for sign in (1.0, -1.0)
    )
    placement = finger_placement(width_m / 2, limits, margins)
    if isinstance(placement, str):
        return placement
    opening, shift = placement
    shifts = hand_shift_range(p_xy, closing_xy, across_xy, hand_points, walls)
    if isinstance(shifts, str):
        return shifts
    shift = float(np.clip(shift, *shifts))
    least = width_m / 2 + margins.least_m
    d_plus, d_minus = opening + shift, opening - shift
    if min(d_plus, d_minus) < least or d_plus > limits[0] or d_minus > limits[1]:
        return "no room for the palm beside the wall with the fingers around the item"
    return opening, shift


__all__ = [
    "FingerMargins",
    "HandPoint",
    "finger_placement",
    "hand_shift_range",
    "max_inner_distance_m",
    "place_fingers",
]
