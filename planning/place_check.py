"""The place check as plain functions: where the robot looks after the release, and the verdict
on what the head camera saw in the tote (:mod:`shelfpick.perception.tote_check` counts it)."""

from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from shelfpick.models.scene_config import OrderedPlace
from shelfpick.planning.look_around import head_angles_toward


def tote_center_W(ordered_place: OrderedPlace) -> np.ndarray:
    """The middle of the tote's inside, where the head camera aims."""
    bottom = np.asarray(ordered_place.p_WToteBottom_m, dtype=float)
    return bottom + np.array([0.0, 0.0, ordered_place.size_m[2] / 2])


def check_posture(
    plant: MultibodyPlant,
    humanoid: ModelInstanceIndex,
    q_arms_from: np.ndarray,
    q_now: np.ndarray,
    base_indices: Sequence[int],
    head_indices: Sequence[int],
    ordered_place: OrderedPlace,
    standoff_m: float = 0.75,
) -> np.ndarray:
    """The posture that looks into the tote: the arms (and squat, waist) of ``q_arms_from`` (the
    robot's posture before it reached: arms out of the camera's way), the base stepped back to
    ``standoff_m`` from the tote's middle and facing it (from nearer, the camera looks down so
    steeply that the robot's own shoulders hide the tote), the head aimed at the tote's middle.

    Args:
        plant: A plant holding the humanoid (its model only).
        humanoid: The humanoid's instance.
        q_arms_from: The posture whose arms the check takes.
        q_now: The posture now (where the base stands).
        base_indices: Positions of the base joints (x, y, yaw) in the humanoid's positions.
        head_indices: Positions of the head's pan and tilt joints.
        ordered_place: The tote.
        standoff_m: The base's horizontal distance from the tote's middle.
    """
    q = np.array(q_arms_from, dtype=float)
    p_WTote = tote_center_W(ordered_place)
    x, y = (q_now[index] for index in base_indices[:2])
    away = np.array([x, y]) - p_WTote[:2]
    distance = float(np.linalg.norm(away))
    away = away / distance if distance > 1e-6 else np.array([1.0, 0.0])
    base_xy = p_WTote[:2] + standoff_m * away
    q[base_indices[0]], q[base_indices[1]] = base_xy
    q[base_indices[2]] = _nearest_angle(float(np.arctan2(-away[1], -away[0])),
                                        float(q_now[base_indices[2]]))
    pan, tilt = head_angles_toward(plant, humanoid, q, p_WTote)
    q[head_indices[0]], q[head_indices[1]] = pan, tilt
    return q


def _nearest_angle(angle: float, reference: float) -> float:
    """``angle`` plus the multiple of 2 pi nearest ``reference`` (the base turns the short way)."""
    return angle + 2 * np.pi * round((reference - angle) / (2 * np.pi))


def place_verdict(
    pixels_in_tote: Sequence[float],
    min_pixels: int,
    grip_fit_target: bool = False,
    max_other_fraction: float = 0.5,
    rode_along_label: int = -1,
) -> tuple[bool, str, dict]:
    """Whether the target lies in the tote, why not, and the record for ``result.json``.

    Something must lie there (``min_pixels`` depth returns inside the tote above its floor) and
    the segmenter must see the target in it (``min_pixels`` of them labelled the target): another
    item pulled along into the tote is not the target. The segmenter, trained on bins, often
    calls the target background in the tote; then a grip that held the fitted target's width
    into the tote (``grip_fit_target``) vouches for what lies there, unless the segmenter gives
    most of it (more than ``max_other_fraction`` of the object's pixels) one other item's label.
    An item the map saw lying on the target before the grasp (``rode_along_label``) that the
    segmenter sees in the tote too (``min_pixels`` of it) rode along: not a clean place. Another
    item's label seen on most of what lies there (more than ``max_other_fraction`` of the object's
    pixels, and more than the target's) means that item came along too, wherever it lay. (A
    smaller share of another label is not taken for one: the segmenter calls parts of the target
    in the tote other items often enough.) The record's ``rode_along_label`` then names the item
    that rode along.

    Args:
        pixels_in_tote: (object pixels, target pixels, the other label seen most, its pixels) as
            the tote check counted them.
        min_pixels: See above.
        grip_fit_target: The fingers stopped as wide as the fitted target and felt no slip on
            the way.
        max_other_fraction: See above.
        rode_along_label: The label of the item seen lying on the target (-1: none).
    """
    object_pixels, target_pixels, other_label, other_pixels = (
        int(round(value)) for value in pixels_in_tote
    )
    record = {
        "object_pixels": object_pixels,
        "target_pixels": target_pixels,
        "other_label": other_label,
        "other_label_pixels": other_pixels,
        "min_pixels": int(min_pixels),
        "grip_fit_target": bool(grip_fit_target),
        "by_grip": False,
        "rode_along_label": int(rode_along_label),
        "rode_along": False,
    }
    if rode_along_label >= 0 and other_label == rode_along_label and other_pixels >= min_pixels:
        record["rode_along"] = True
        return False, (
            f"the head camera sees {other_pixels} pixels labelled item {other_label} inside the "
            f"tote ({target_pixels} the target): the item that lay on the target rode along"
        ), record
    if (target_pixels >= min_pixels and other_pixels >= min_pixels
            and other_pixels > max(max_other_fraction * object_pixels, target_pixels)):
        record["rode_along"] = True
        record["rode_along_label"] = other_label
        return False, (
            f"the head camera sees {other_pixels} of the {object_pixels} pixels inside the tote "
            f"labelled item {other_label} ({target_pixels} the target): another item rode along"
        ), record
    if object_pixels >= min_pixels and target_pixels >= min_pixels:
        return True, "", record
    if object_pixels >= min_pixels:
        if grip_fit_target and other_pixels <= max_other_fraction * object_pixels:
            record["by_grip"] = True
            return True, "", record
        vouched = (
            f"; the grip fit the target, but {other_pixels} pixels are labelled item "
            f"{other_label}" if grip_fit_target else ""
        )
        return False, (
            f"the head camera sees {object_pixels} pixels of something inside the tote, but only "
            f"{target_pixels} of them the target ({min_pixels} needed): another item is "
            f"there{vouched}"
        ), record
    return False, (
        f"the head camera sees {object_pixels} pixels of anything inside the tote "
        f"({target_pixels} of them the target; {min_pixels} needed): the item is not there"
    ), record
