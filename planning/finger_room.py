"""Where the open hand fits in a bin: the fingers beside the item, the palm and the wrist inside
the walls (the geometry of :mod:`shelfpick.planning.grasp_candidates`' layouts).

Everything here is in the bin's horizontal plane (``*_xy``, the bin frame's x toward the opening
and y across). Walls are half-planes ``n . p_xy <= b``; a *shift* moves the tool along the
closing axis from the line through the item's center.
"""

import dataclasses

import numpy as np

from shelfpick.models.humanoid import (
    FINGER_LENGTH_M,
    FINGER_PAD_THICKNESS_M,
    FINGER_PAD_WIDTH_M,
    GRIPPER_OPEN_M,
)

Walls = list[tuple[np.ndarray, float]]


@dataclasses.dataclass(frozen=True)
class FrontTrim:
    """The bin's front trim: a part of the hand reaching past ``x_m`` (the bins' front plane, less
    the clearance) is also held by ``walls``, the opening's sides (where a side flange narrows
    the opening, closer than the bin's walls)."""

    x_m: float
    walls: Walls


def _walls_at(x_m: float, walls: Walls, front: FrontTrim | None) -> Walls:
    """The walls that hold a part of the hand reaching to ``x_m``."""
    return walls if front is None or x_m <= front.x_m else walls + front.walls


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
    front: FrontTrim | None = None,
) -> float:
    """How far from ``center_xy`` along ``direction_xy`` a finger's inner face may be, with the
    finger (``FINGER_PAD_THICKNESS_M`` thick, ``pad_half_extent_m`` either side along
    ``perpendicular_xy``) inside every wall half-plane ``n . p <= b``, and inside the opening
    where it may reach the front trim (its back end, with the finger as far out as it opens)."""
    limit = np.inf
    reach_x = (center_xy[0] + pad_half_extent_m * abs(perpendicular_xy[0])
               + max(direction_xy[0], 0.0) * (GRIPPER_OPEN_M + FINGER_PAD_THICKNESS_M))
    for normal, offset in _walls_at(reach_x, walls, front):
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
    points: list[HandPoint], walls: Walls, front: FrontTrim | None = None,
) -> tuple[float, float] | str:
    """The tool shifts along ``closing_xy`` (from ``p_xy``) that keep every hand point inside
    the walls (and inside the opening where it reaches the front trim), as ``(lowest,
    highest)``; or why none does."""
    lowest, highest = -np.inf, np.inf
    for point in points:
        p_point = p_xy + point.lateral_m * closing_xy - point.back_m * across_xy
        for normal, offset in _walls_at(p_point[0] + point.radius_m, walls, front):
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
    front: FrontTrim | None = None,
) -> tuple[float, float] | str:
    """:func:`finger_placement` for an item ``width_m`` wide centered at ``p_xy``, with each
    finger's room to the walls on either side along ``closing_xy`` (a pad reaching
    ``pad_half_extent_m`` along ``across_xy``), the tool then shifted as little as keeps the
    ``hand_points`` (palm, wrist) inside the walls; or why the hand does not fit. With
    ``front``, what reaches the front trim stays inside the opening too."""
    limits = tuple(
        max_inner_distance_m(p_xy, sign * closing_xy, across_xy, pad_half_extent_m, walls, front)
        for sign in (1.0, -1.0)
    )
    placement = finger_placement(width_m / 2, limits, margins)
    if isinstance(placement, str):
        return placement
    opening, shift = placement
    shifts = hand_shift_range(p_xy, closing_xy, across_xy, hand_points, walls, front)
    if isinstance(shifts, str):
        return shifts
    shift = float(np.clip(shift, *shifts))
    least = width_m / 2 + margins.least_m
    d_plus, d_minus = opening + shift, opening - shift
    if min(d_plus, d_minus) < least or d_plus > limits[0] or d_minus > limits[1]:
        return "no room for the palm beside the wall with the fingers around the item"
    return opening, shift


def pad_contact_m(corners_Tool: np.ndarray) -> tuple[float, float]:
    """Where the closed pads meet the item's side: ``(least width in m, area in m^2)`` of the
    overlap of a pad's face with the item's outline seen along the closing axis (the tool's y),
    from the item's corners in the tool frame (the tool between the pads' middles, x across a
    pad's width, z along the fingers); ``(0, 0)`` when they do not meet. The least width is the
    patch's thinnest extent in any direction: a thin strip (a pad grazing an edge, fingertips
    on a flat item's side) holds the item as a hinge would."""
    points = np.asarray(corners_Tool, dtype=float)[:, [0, 2]]
    half_x, half_z = FINGER_PAD_WIDTH_M / 2, FINGER_LENGTH_M / 2
    polygon = _convex_hull(points)
    for axis, bound in ((0, half_x), (0, -half_x), (1, half_z), (1, -half_z)):
        polygon = _clip(polygon, axis, bound)
        if len(polygon) < 3:
            return 0.0, 0.0
    vertices = np.asarray(polygon)
    x, y = vertices[:, 0], vertices[:, 1]
    area = 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))
    least = np.inf
    for k in range(len(vertices)):
        edge = vertices[(k + 1) % len(vertices)] - vertices[k]
        length = float(np.linalg.norm(edge))
        if length < 1e-12:
            continue
        normal = np.array([-edge[1], edge[0]]) / length
        least = min(least, float(np.ptp(vertices @ normal)))
    return (0.0 if not np.isfinite(least) else least), area


def _convex_hull(points: np.ndarray) -> list[np.ndarray]:
    """The 2D convex hull, counter-clockwise (Andrew's monotone chain)."""
    ordered = sorted(map(tuple, points))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for point in ordered:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], point) <= 0:
            lower.pop()
        lower.append(point)
    for point in reversed(ordered):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], point) <= 0:
            upper.pop()
        upper.append(point)
    return [np.asarray(p) for p in lower[:-1] + upper[:-1]]


def _clip(polygon: list[np.ndarray], axis: int, bound: float) -> list[np.ndarray]:
    """The part of a convex polygon on the side of ``p[axis] = bound`` toward 0 (one
    Sutherland-Hodgman step)."""
    sign = 1.0 if bound >= 0 else -1.0

    def inside(p):
        return sign * p[axis] <= sign * bound

    clipped = []
    for k, current in enumerate(polygon):
        previous = polygon[k - 1]
        if inside(current) != inside(previous):
            t = (bound - previous[axis]) / (current[axis] - previous[axis])
            clipped.append(previous + t * (current - previous))
        if inside(current):
            clipped.append(current)
    return clipped


__all__ = [
    "FingerMargins",
    "HandPoint",
    "finger_placement",
    "hand_shift_range",
    "max_inner_distance_m",
    "pad_contact_m",
    "place_fingers",
]
