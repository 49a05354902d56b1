"""The 40-label object catalog: background plus the 39 APC 2016 items.

The table lives in ``catalog.yaml`` beside this file; this module is the only reader. Everything
that needs an item's name, label id, stand-in shape, size, mass or color asks here.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
from pathlib import Path

import numpy as np
import yaml

BACKGROUND_LABEL = 0
NUM_CLASSES = 40

_CATALOG_PATH = Path(__file__).with_name("catalog.yaml")


@dataclasses.dataclass(frozen=True)
class CatalogItem:
    """One APC 2016 item and the stand-in model built for it.

    Attributes:
        name: The APC 2016 item name, e.g. ``cherokee_easy_tee_shirt``.
        label: The class id, 1..39, in the authors' label order.
        shape: The stand-in geometry kind (``box``, ``cylinder``, ``cup``, ...).
        dims_m: Outer size ``(longest, middle, shortest)`` in meters.
        mass_kg: The weighed mass.
        colors: Dominant RGB colors in 0..1, the first is the main one.
        no_usable_depth: True for items real depth sensors cannot see (transparent, mesh, mirror).
        deformable: True for soft items (cloth, plush).
        dark: True for dark items.
        description: A short note on the real item's shape.
    """

    name: str
    label: int
    shape: str
    dims_m: tuple[float, float, float]
    mass_kg: float
    colors: tuple[tuple[float, float, float], ...]
    no_usable_depth: bool
    deformable: bool
    dark: bool
    description: str


@functools.lru_cache(maxsize=1)
def load_catalog() -> tuple[CatalogItem, ...]:
    """Returns the 39 items ordered by label id."""
    data = yaml.safe_load(_CATALOG_PATH.read_text())
    items = []
    for entry in data["items"]:
        items.append(
            CatalogItem(
                name=entry["name"],
                label=int(entry["label"]),
                shape=entry["shape"],
                dims_m=tuple(float(x) for x in entry["dims_m"]),
                mass_kg=float(entry["mass_kg"]),
                colors=tuple(tuple(float(c) for c in rgb) for rgb in entry["colors"]),
                no_usable_depth=bool(entry["no_usable_depth"]),
                deformable=bool(entry["deformable"]),
                dark=bool(entry["dark"]),
                description=entry["description"],
            )
        )
    items.sort(key=lambda item: item.label)
    return tuple(items)


def item_names() -> tuple[str, ...]:
    """Returns the 39 item names ordered by label id."""
    return tuple(item.name for item in load_catalog())


def label_names() -> tuple[str, ...]:
    """Returns the 40 class names indexed by label id (0 is ``__background__``)."""
    return ("__background__",) + item_names()


def item_by_name(name: str) -> CatalogItem:
    """Returns the catalog entry of ``name``.

    Raises:
        KeyError: naming the unknown item, with the closest known names.
    """
    for item in load_catalog():
        if item.name == name:
            return item
    close = difflib.get_close_matches(name, item_names(), n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise KeyError(f"unknown item {name!r}: not in the 39-item catalog{hint}")


def item_by_label(label: int) -> CatalogItem:
    """Returns the catalog entry with class id ``label`` (1..39)."""
    for item in load_catalog():
        if item.label == label:
            return item
    raise KeyError(f"unknown label id {label!r}: catalog ids are 1..{NUM_CLASSES - 1}")


def label_palette_rgb(num_labels: int = NUM_CLASSES) -> np.ndarray:
    """The project's one label palette: (num_labels, 3) uint8, indexed by label id.

    Gray for the background, each catalog item's main color for its label, and a deterministic
    hue cycle for labels beyond the catalog. Where a label's color is already an earlier label's
    (two items of the same color), it is darkened until it differs, so no two labels look alike.
    """
    palette = np.zeros((num_labels, 3), dtype=np.uint8)
    palette[0] = (128, 128, 128)
    used = {tuple(palette[0])}
    for label in range(1, num_labels):
        try:
            rgb = np.asarray(item_by_label(label).colors[0], dtype=float)
        except KeyError:
            rgb = np.asarray(_hsv_to_rgb((label * 0.618034) % 1.0, 0.8, 0.9))
        color = np.clip(np.round(rgb * 255.0), 0, 255)
        while tuple(color.astype(np.uint8)) in used:
            color = np.floor(color * 0.8)
        palette[label] = color
        used.add(tuple(palette[label]))
    return palette


def _hsv_to_rgb(hue: float, saturation: float, value: float) -> tuple[float, float, float]:
    sector = int(hue * 6.0) % 6
    fraction = hue * 6.0 - int(hue * 6.0)
    p = value * (1 - saturation)
    q = value * (1 - fraction * saturation)
    t = value * (1 - (1 - fraction) * saturation)
    return [
        (value, t, p),
        (q, value, p),
        (p, value, t),
        (p, q, value),
        (t, p, value),
        (value, p, q),
    ][sector]
