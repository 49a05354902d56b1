"""APC 2016 pick-task files: read, check, and draw them the way the challenge did.

A task file is the challenge's JSON: ``{"bin_contents": {"bin_A": ["item", ...], ...},
"work_order": [{"bin": "bin_A", "item": "..."}, ...]}``. :func:`parse_task` rejects what a robot
could not act on (unknown bins or items, a bin over its capacity, a target not in its bin, a bin
or an entry twice in the work order) with a :class:`TaskFileError` naming the entry.
:func:`generate_task` draws a task as the challenge drew its pick tasks: every one of the 12 bins
holds 1 to 8 items, and the work order has one target per bin.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform

from shelfpick.models.catalog import item_names
from shelfpick.models.scene import sample_drop_poses
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W
from shelfpick.scenarios.schema import (
    MAX_ITEMS_PER_BIN,
    ScenarioError,
    bin_floor_allowance_m2,
    check_bin_items,
    item_footprint_m2,
)

GENERATED_ITEMS_PER_BIN: tuple[int, int] = (1, 8)
# How many times the generator starts a bin's draw over before it gives up on that count.
MAX_DRAWS_PER_BIN = 200
# A drawn bin is kept when one of this many drop-pose draws places its items.
DROP_CHECK_DRAWS = 5


class TaskFileError(ValueError):
    """A task file the robot cannot act on; the message names the entry."""


@dataclasses.dataclass(frozen=True)
class WorkOrderEntry:
    """One target: ``item`` out of ``bin``."""

    bin: str
    item: str


@dataclasses.dataclass(frozen=True)
class ApcTask:
    """A pick task: what every bin holds, and the targets in the order the file lists them.

    Attributes:
        bin_contents: Bin name -> the item names in it (a bin may hold an item twice).
        work_order: The targets.
    """

    bin_contents: dict[str, tuple[str, ...]]
    work_order: tuple[WorkOrderEntry, ...]

    def items_in_bin(self, bin_name: str) -> int:
        """How many items ``bin_name`` held at the start."""
        return len(self.bin_contents.get(bin_name, ()))

    def as_json(self) -> dict:
        """The task in the challenge's format."""
        return {
            "bin_contents": {name: list(items) for name, items in self.bin_contents.items()},
            "work_order": [{"bin": entry.bin, "item": entry.item} for entry in self.work_order],
        }


def _item_list(bin_name: str, items, source: str, known: set[str]) -> tuple[str, ...]:
    if not isinstance(items, list) or not all(isinstance(item, str) for item in items):
        raise TaskFileError(f"{source}: bin_contents.{bin_name} must be a list of item names, "
                            f"got {items!r}")
    for k, item in enumerate(items):
        if item not in known:
            raise TaskFileError(f"{source}: bin_contents.{bin_name}[{k}]: unknown item {item!r}")
    if len(items) > MAX_ITEMS_PER_BIN:
        raise TaskFileError(f"{source}: bin_contents.{bin_name} holds {len(items)} items, over "
                            f"a bin's capacity of {MAX_ITEMS_PER_BIN}")
    try:
        check_bin_items(bin_name, items)
    except ScenarioError as error:
        raise TaskFileError(f"{source}: {error}") from None
    return tuple(items)


def _work_order(order, contents: dict[str, tuple[str, ...]], source: str):
    if not isinstance(order, list):
        raise TaskFileError(f"{source}: work_order must be a list, got {type(order).__name__}")
    entries, seen_bins = [], {}
    for k, raw in enumerate(order):
        where = f"{source}: work_order[{k}]"
        if not isinstance(raw, dict) or set(raw) != {"bin", "item"}:
            raise TaskFileError(f"{where} must be {{\"bin\": ..., \"item\": ...}}, got {raw!r}")
        entry = WorkOrderEntry(bin=raw["bin"], item=raw["item"])
        if entry.bin not in contents:
            raise TaskFileError(f"{where}: bin {entry.bin!r} is not in bin_contents")
        if entry.item not in contents[entry.bin]:
            raise TaskFileError(f"{where}: {entry.item!r} is not in {entry.bin} (it holds "
                                f"{', '.join(contents[entry.bin]) or 'nothing'})")
        if entry.bin in seen_bins:
            raise TaskFileError(f"{where}: a second target in {entry.bin} (work_order"
                                f"[{seen_bins[entry.bin]}] is the first; one per bin)")
        seen_bins[entry.bin] = k
        entries.append(entry)
    return tuple(entries)


def parse_task(data, source: str = "<task>") -> ApcTask:
    """Checks a task file's content and returns the task.

    Args:
        data: The parsed JSON.
        source: How messages name the file.

    Raises:
        TaskFileError: naming the first entry the robot cannot act on.
    """
    if not isinstance(data, dict) or set(data) != {"bin_contents", "work_order"}:
        keys = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise TaskFileError(f"{source}: a task file has exactly the keys bin_contents and "
                            f"work_order, got {keys}")
    raw_contents = data["bin_contents"]
    if not isinstance(raw_contents, dict):
        raise TaskFileError(f"{source}: bin_contents must map bin names to item lists")
    known = set(item_names())
    contents = {}
    for bin_name, items in raw_contents.items():
        if bin_name not in BIN_NAMES:
            raise TaskFileError(f"{source}: bin_contents: unknown bin {bin_name!r} (the shelf "
                                f"has {BIN_NAMES[0]} to {BIN_NAMES[-1]})")
        contents[bin_name] = _item_list(bin_name, items, source, known)
    return ApcTask(bin_contents=contents,
                   work_order=_work_order(data["work_order"], contents, source))


def load_task(path: str | Path) -> ApcTask:
    """Reads and checks a task file.

    Raises:
        FileNotFoundError: when there is no such file.
        TaskFileError: when it is not JSON or the robot cannot act on it.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise TaskFileError(f"{path}: not JSON: {error}") from error
    return parse_task(data, str(path))


def _draw_bin_items(rng: np.random.Generator, bin_name: str, count: int) -> tuple[str, ...]:
    """``count`` distinct items that fit ``bin_name`` together: each drawn among the items whose
    footprint fits the floor still free (the draw starts over when none does)."""
    names = item_names()
    footprints = np.array([item_footprint_m2(name) for name in names])
    allowance = bin_floor_allowance_m2(bin_name)
    for _ in range(MAX_DRAWS_PER_BIN):
        chosen: list[int] = []
        for _ in range(count):
            free = allowance - footprints[chosen].sum()
            candidates = [k for k in range(len(names)) if k not in chosen and footprints[k] <= free]
            if not candidates:
                break
            chosen.append(int(rng.choice(candidates)))
        if len(chosen) == count:
            items = tuple(names[k] for k in chosen)
            check_bin_items(bin_name, list(items))
            if _droppable(bin_name, items):
                return items
    raise ValueError(f"no draw of {count} items fits {bin_name} in {MAX_DRAWS_PER_BIN} tries")


def _droppable(bin_name: str, items: tuple[str, ...]) -> bool:
    """Whether the items can be put at drop poses in the bin (side by side, or stacked on flat
    tops) by some of a few fixed draws."""
    box_W = bin_inner_box_W(bin_name, RigidTransform())
    for attempt in range(DROP_CHECK_DRAWS):
        try:
            sample_drop_poses(np.random.default_rng(attempt), box_W, list(items))
        except ValueError:
            continue
        return True
    return False


def generate_task(rng: np.random.Generator) -> ApcTask:
    """Draws a task as the challenge did: every bin holds 1 to 8 distinct items that fit it
    together (their footprints within the floor's share a scenario allows, and some draw of
    drop poses places them), one of them the bin's target."""
    contents, order = {}, []
    for bin_name in BIN_NAMES:
        count = int(rng.integers(GENERATED_ITEMS_PER_BIN[0], GENERATED_ITEMS_PER_BIN[1] + 1))
        items = _draw_bin_items(rng, bin_name, count)
        contents[bin_name] = items
        order.append(WorkOrderEntry(bin=bin_name, item=items[int(rng.integers(count))]))
    return ApcTask(bin_contents=contents, work_order=tuple(order))


def write_generated_tasks(out_dir: str | Path, num: int, seed: int) -> list[Path]:
    """Writes ``num`` tasks drawn from ``seed`` as ``task_000.json``...; task ``i`` comes from
    ``numpy.random.default_rng([seed, i])`` alone."""
    if num < 1:
        raise ValueError(f"--generate must be >= 1, got {num}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for index in range(num):
        task = generate_task(np.random.default_rng([seed, index]))
        path = out_dir / f"task_{index:03d}.json"
        path.write_text(json.dumps(task.as_json(), indent=2) + "\n")
        paths.append(path)
    return paths


__all__ = [
    "ApcTask",
    "GENERATED_ITEMS_PER_BIN",
    "TaskFileError",
    "WorkOrderEntry",
    "generate_task",
    "load_task",
    "parse_task",
    "write_generated_tasks",
]
