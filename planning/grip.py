"""Whether the hand holds the item, judged from the robot's own finger joints only.

The fingers are commanded past the item's estimated faces, so a held item keeps them apart: a gap
near zero after closing means nothing is between them, and a gap that closes further while the
item is carried means it slipped out. A firm grip on a compliant item settles by up to about
13 mm while it is carried, so the slip threshold lies well above that.
"""

from collections.abc import Sequence

import numpy as np

from shelfpick.models.humanoid import GRIPPER_OPEN_M


def finger_gap_m(q: np.ndarray, finger_indices: Sequence[int]) -> float:
    """Returns the gap between the pads: the sum of the fingers' openings in ``q``."""
    return float(sum(q[index] for index in finger_indices))


def release_opening_m(gap_m: float, open_m: float, margin_m: float) -> float:
    """Returns each finger's opening that lets go of what the fingers hold.

    A grip that stopped on more than the planned item (two neighbours wedged together) holds
    them apart wider than the approach's opening: opening only to that keeps them wedged, and
    they ride out of the bin with the hand. The fingers open past the gap they stopped at.

    Args:
        gap_m: The finger gap (both fingers) where they stopped.
        open_m: Each finger's opening on the way in (the plan's).
        margin_m: How far past its stop each finger opens.

    Raises:
        ValueError: A negative or non-finite argument, named.
    """
    for name, value in (("gap_m", gap_m), ("open_m", open_m), ("margin_m", margin_m)):
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"release_opening_m: {name} must be finite and >= 0, got {value}")
    return float(min(GRIPPER_OPEN_M, max(open_m, gap_m / 2 + margin_m)))


def fingers_settled(v: np.ndarray, finger_indices: Sequence[int], speed_mps: float) -> bool:
    """Returns whether every finger of ``finger_indices`` moves slower than ``speed_mps`` in the
    joint velocities ``v``."""
    return all(abs(float(v[index])) <= speed_mps for index in finger_indices)


def empty_grip_detail(gap_m: float, empty_gap_m: float) -> str:
    """Returns why the closed fingers hold nothing ("" when they hold something).

    Args:
        gap_m: The finger gap after closing.
        empty_gap_m: A gap below this means nothing is between the fingers.
    """
    if gap_m < empty_gap_m:
        return f"the fingers closed to a {gap_m * 1000:.1f} mm gap: nothing between them"
    return ""


def reached_command(gap_m: float, commanded_gap_m: float, tolerance_m: float) -> bool:
    """Returns whether the fingers stand at their command (within ``tolerance_m``): nothing
    resists them. A command of 0 (fully shut) never counts: the empty-grip check judges it."""
    return commanded_gap_m > 0 and gap_m <= commanded_gap_m + tolerance_m


def no_contact_detail(gap_m: float, commanded_gap_m: float, tolerance_m: float) -> str:
    """Returns why the closed fingers touch nothing ("" when they stopped on something).

    The fingers are commanded past the item's faces, so fingers that reach their command met no
    resistance: the item is narrower along the closing axis than planned (turned, or not where
    the plan put it), or the fingers only brushed it.

    Args:
        gap_m: The finger gap after closing.
        commanded_gap_m: The gap the fingers were commanded to (both fingers).
        tolerance_m: A gap within this of the command counts as reaching it.
    """
    if reached_command(gap_m, commanded_gap_m, tolerance_m):
        return (
            f"the fingers closed to {gap_m * 1000:.1f} mm, their command "
            f"{commanded_gap_m * 1000:.1f} mm: they touch nothing"
        )
    return ""


def wide_grip_detail(gap_m: float, item_width_m: float, tolerance_m: float) -> str:
    """Returns why the closed fingers hold something other than the item ("" when the gap fits).

    A gap wider than the item (its fitted model's extent along the closing axis) means the
    fingers stopped on something wider: a neighbour, the item's far edge, a wall.

    Args:
        gap_m: The finger gap after closing.
        item_width_m: The item's width along the closing axis.
        tolerance_m: How much wider the gap may be.
    """
    if gap_m > item_width_m + tolerance_m:
        return (
            f"the fingers stopped {gap_m * 1000:.1f} mm apart on an item "
            f"{item_width_m * 1000:.1f} mm wide: they hold something else"
        )
    return ""


def grip_fits_item(gap_m: float, item_width_m: float, tolerance_m: float) -> bool:
    """Whether the fingers stopped within ``tolerance_m`` of the item's width, either way (they
    hold something as wide as the fitted item along the closing axis)."""
    return bool(abs(gap_m - item_width_m) <= tolerance_m)


def slip_detail(
    gap_m: float, grip_gap_m: float, drop_gap_m: float, empty_gap_m: float, during: str,
    commanded_gap_m: float = 0.0, command_tolerance_m: float = 0.002,
) -> str:
    """Returns how the item slipped out while carried ("" while the grip holds).

    Args:
        gap_m: The finger gap now.
        grip_gap_m: The gap when the grip was judged.
        drop_gap_m: The gap closing by more than this is a slip.
        empty_gap_m: A gap below this is a slip however it began.
        during: Names the motion (e.g. ``"LIFT"``) in the detail.
        commanded_gap_m: The gap the fingers are commanded to: fingers that reach it (within
            ``command_tolerance_m``) press on nothing, however little the gap closed (a loose
            grip on a light item); 0 skips this check.
        command_tolerance_m: How near the command counts as reaching it.
    """
    closed = gap_m < grip_gap_m - drop_gap_m or gap_m < empty_gap_m
    if closed or reached_command(gap_m, commanded_gap_m, command_tolerance_m):
        reached = f" (their command {commanded_gap_m * 1000:.1f} mm)" * (not closed)
        return (
            f"the finger gap closed from {grip_gap_m * 1000:.1f} to {gap_m * 1000:.1f} mm"
            f"{reached} during {during}"
        )
    return ""


def after_retries_detail(first_slip_detail: str, retries_used: int, detail: str) -> str:
    """Returns the failure detail of a pick that slipped and was grasped again: the first slip,
    then what ended it."""
    return f"{first_slip_detail}; after {retries_used} retry grasp(s) {detail}"


__all__ = [
    "after_retries_detail",
    "empty_grip_detail",
    "finger_gap_m",
    "fingers_settled",
    "no_contact_detail",
    "reached_command",
    "slip_detail",
    "wide_grip_detail",
]
