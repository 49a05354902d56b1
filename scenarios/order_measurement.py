"""Where every item of a work order ended, from the plant's truth (measurement only).

:func:`item_ends` classifies each item of the station as in the tote, in a bin (and how far it
sticks out of that bin's front), or outside both (dropped); :func:`plant_output` writes the same
in the challenge's output format, so :func:`output_mismatches` can check the output file the
robot wrote from what it believes against what the plant holds.
"""

import collections

from shelfpick.models.items import item_box_corners_W
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W
from shelfpick.scenarios.apc_score import IN_BIN, IN_TOTE, OUTSIDE, ItemEnd
from shelfpick.scenarios.apc_task import ApcTask
from shelfpick.scenarios.measurement import IN_BIN_MARGIN_M, inside_tote


def item_end(station, plant_context, instance_name: str, place: OrderedPlace) -> ItemEnd:
    """Where one item of the station is now: tote, bin (with how far its box sticks out of the
    bin's front) or outside."""
    X_WItem = station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(instance_name))
    p_W = X_WItem.translation()
    item, start_bin = station.item_names[instance_name], station.item_bins[instance_name]
    if inside_tote(item, X_WItem, place):
        return ItemEnd(item, start_bin, IN_TOTE)
    for bin_name in BIN_NAMES:
        box = bin_inner_box_W(bin_name, station.X_WShelf)
        if not box.contains(p_W[None, :], margin_m=-IN_BIN_MARGIN_M)[0]:
            continue
        corners_W = item_box_corners_W(item, X_WItem)
        corners_Bin = box.X_ShelfBin.inverse().multiply(corners_W.T).T
        # The bin frame's +x points out of the picking face, whose plane is at +half depth.
        sticking_out = float(max(0.0, corners_Bin[:, 0].max() - box.half_size_m[0]))
        return ItemEnd(item, start_bin, IN_BIN, sticking_out, bin_name)
    return ItemEnd(item, start_bin, OUTSIDE)


def item_ends(station, plant_context, place: OrderedPlace) -> dict[str, ItemEnd]:
    """Instance name -> where it is now, for every item of the station."""
    return {name: item_end(station, plant_context, name, place) for name in station.items}


def plant_output(task: ApcTask, ends: dict[str, ItemEnd]) -> dict:
    """The challenge's output file as the plant holds it: each bin's items and the tote's."""
    contents: dict[str, list[str]] = {name: [] for name in task.bin_contents}
    tote = []
    for end in ends.values():
        if end.where == IN_TOTE:
            tote.append(end.item)
        elif end.where == IN_BIN:
            contents.setdefault(end.bin, []).append(end.item)
    return {"bin_contents": contents, "tote_contents": tote}


def output_mismatches(believed: dict, truth: dict) -> list[str]:
    """Where the output file the robot wrote differs from the plant's (empty when it matches):
    the tote's and each bin's items compared as multisets."""
    mismatches = []
    places = [("tote_contents", believed["tote_contents"], truth["tote_contents"])]
    for name in sorted(set(believed["bin_contents"]) | set(truth["bin_contents"])):
        places.append((name, believed["bin_contents"].get(name, []),
                       truth["bin_contents"].get(name, [])))
    for name, said, held in places:
        said_count, held_count = collections.Counter(said), collections.Counter(held)
        if said_count != held_count:
            missing = sorted((said_count - held_count).elements())
            extra = sorted((held_count - said_count).elements())
            mismatches.append(
                f"{name}: the output lists {missing} that the plant does not hold there, and "
                f"omits {extra} that it does"
            )
    return mismatches


__all__ = [
    "item_end",
    "item_ends",
    "output_mismatches",
    "plant_output",
]
