"""Scoring an APC 2016 pick task, and the output file the robot writes.

The points (the challenge's pick-task rules, as the README states them): a target moved into the
tote scores 10 when its bin held 1 or 2 items at the start, 15 for 3 or 4, 20 for 5 or more; each
non-target item in the tote costs 12; each item dropped outside the bins and the tote costs 5, as
does each item left sticking out of its bin's front by more than 1 cm.

:func:`score_task` judges from where every item ended (the plant's ground truth, measured by
the caller), never from what the robot believes; :func:`apc_output` writes what the robot
believes it did, in the challenge's output format.
"""

import dataclasses

from shelfpick.scenarios.apc_task import ApcTask
from shelfpick.systems.pick_memory import BELIEVED_IN_BIN, BELIEVED_IN_TOTE, BELIEVED_OUTSIDE

NON_TARGET_IN_TOTE_POINTS = -12
DROPPED_POINTS = -5
STICKING_OUT_POINTS = -5
STICKING_OUT_LIMIT_M = 0.01

# Where the robot may believe a target ended (see TargetTry).
BELIEVED_PLACES = (BELIEVED_IN_TOTE, BELIEVED_IN_BIN, BELIEVED_OUTSIDE)

IN_TOTE = "tote"
IN_BIN = "bin"
OUTSIDE = "outside"


def target_points(items_in_bin: int) -> int:
    """Points for a target moved into the tote from a bin that held ``items_in_bin`` items."""
    if items_in_bin < 1:
        raise ValueError(f"a target's bin holds at least the target, got {items_in_bin} items")
    if items_in_bin <= 2:
        return 10
    return 15 if items_in_bin <= 4 else 20


@dataclasses.dataclass(frozen=True)
class ItemEnd:
    """Where one item ended (ground truth).

    Attributes:
        item: Its name.
        start_bin: The bin it started in (an item name may be in several bins).
        where: ``"tote"``, ``"bin"`` (any bin of the shelf) or ``"outside"`` (the floor, the
            robot, anywhere else).
        sticking_out_m: How far it reaches past its bin's front (0 when inside, or not in a bin).
        bin: The bin it is in now (when ``where`` is ``"bin"``; "" otherwise).
    """

    item: str
    start_bin: str
    where: str
    sticking_out_m: float = 0.0
    bin: str = ""

    def __post_init__(self):
        if self.where not in (IN_TOTE, IN_BIN, OUTSIDE):
            raise ValueError(f"ItemEnd.where must be tote, bin or outside, got {self.where!r}")


@dataclasses.dataclass(frozen=True)
class TargetTry:
    """What the run did for one work-order entry (time in sim seconds; failure reason "" when
    the robot believes it moved the target into the tote, "not_tried" when time ran out), and
    where the robot believes the target ended: ``"tote"``, ``"bin"`` (it never left, or fell
    back in) or ``"outside"`` (it slipped out on the way to the tote); ``rode_along`` names the
    item the robot saw lying on the target before the grasp and then in the tote beside it."""

    bin: str
    item: str
    time_s: float
    failure_reason: str
    believed_at: str = ""
    rode_along: str = ""

    def __post_init__(self):
        if not self.believed_at:  # frozen: the default is set once, here
            object.__setattr__(self, "believed_at",
                               BELIEVED_IN_TOTE if self.failure_reason == "" else BELIEVED_IN_BIN)
        if self.believed_at not in BELIEVED_PLACES:
            raise ValueError(f"TargetTry.believed_at must be one of {BELIEVED_PLACES}, got "
                             f"{self.believed_at!r}")


def score_task(task: ApcTask, ends: list[ItemEnd], tries: list[TargetTry]) -> dict:
    """The run's score from where every item ended.

    Args:
        task: The task.
        ends: Where each of the task's items ended, one per item.
        tries: The run's tries, at most one per work-order entry.

    Returns:
        ``score.json``'s content: ``total``, ``targets`` (per work-order entry: bin, item,
        points, time, failure reason) and ``penalties`` (each with its item and reason).
    """
    tried = {(t.bin, t.item): t for t in tries}
    in_tote = {(end.start_bin, end.item) for end in ends if end.where == IN_TOTE}
    targets_of_bins = {(entry.bin, entry.item) for entry in task.work_order}
    targets = []
    for entry in task.work_order:
        attempt = tried.get((entry.bin, entry.item))
        moved = (entry.bin, entry.item) in in_tote
        reason = "not_tried" if attempt is None else attempt.failure_reason
        targets.append({
            "bin": entry.bin,
            "item": entry.item,
            "points": target_points(task.items_in_bin(entry.bin)) if moved else 0,
            "time_s": None if attempt is None else round(attempt.time_s, 2),
            "failure_reason": "" if moved else (reason or "not_in_tote"),
        })
    penalties = []
    for end in ends:
        if end.where == IN_TOTE and (end.start_bin, end.item) not in targets_of_bins:
            penalties.append(
                _penalty(end, NON_TARGET_IN_TOTE_POINTS, "a non-target item in the tote")
            )
        elif end.where == OUTSIDE:
            penalties.append(_penalty(end, DROPPED_POINTS, "dropped outside the bins and the tote"))
        elif end.where == IN_BIN and end.sticking_out_m > STICKING_OUT_LIMIT_M:
            penalties.append(_penalty(
                end, STICKING_OUT_POINTS,
                f"sticks out of its bin's front by {end.sticking_out_m * 100:.1f} cm",
            ))
    total = sum(t["points"] for t in targets) + sum(p["points"] for p in penalties)
    return {"total": total, "targets": targets, "penalties": penalties}


def _penalty(end: ItemEnd, points: int, reason: str) -> dict:
    return {"item": end.item, "start_bin": end.start_bin, "points": points, "reason": reason}


def apc_output(task: ApcTask, tries: list[TargetTry]) -> dict:
    """The challenge's output file from what the robot believes: each target it believes it
    moved leaves its bin for the tote, and each it felt slip out of its hand on the way to the
    tote (``believed_at`` outside) leaves its bin for neither; an item it saw ride along into
    the tote (``rode_along``) leaves the target's bin for the tote too."""
    contents = {name: list(items) for name, items in task.bin_contents.items()}
    tote = []
    for attempt in tries:
        if attempt.believed_at != BELIEVED_IN_BIN and attempt.item in contents.get(attempt.bin, []):
            contents[attempt.bin].remove(attempt.item)
            if attempt.believed_at == BELIEVED_IN_TOTE:
                tote.append(attempt.item)
        if attempt.rode_along and attempt.rode_along in contents.get(attempt.bin, []):
            contents[attempt.bin].remove(attempt.rode_along)
            tote.append(attempt.rode_along)
    return {"bin_contents": contents, "tote_contents": tote}


__all__ = [
    "BELIEVED_PLACES",
    "DROPPED_POINTS",
    "IN_BIN",
    "IN_TOTE",
    "ItemEnd",
    "NON_TARGET_IN_TOTE_POINTS",
    "OUTSIDE",
    "STICKING_OUT_LIMIT_M",
    "STICKING_OUT_POINTS",
    "TargetTry",
    "apc_output",
    "score_task",
    "target_points",
]
