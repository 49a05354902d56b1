"""What a run writes: result.json, views.csv, the PNG figures, the Meshcat recording.

:class:`OutputWriter` writes each file on its own, so one that fails to write is recorded with its
error and never loses the others (nor ``result.json``).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from shelfpick.models.catalog import NUM_CLASSES, label_names, label_palette_rgb
from shelfpick.scenarios.measurement import VIEW_KEYS

# Per view, the single view's measures, completed ("baseline") and shell-only.
BASELINE_COLUMNS = tuple(
    f"{key}_{measure}"
    for key in ("baseline", "baseline_shell")
    for measure in ("box_iou", "volume_iou", "centroid_error_m")
)


class OutputWriter:
    """Writes a run's files into ``output_dir`` (created), keeping going past a failed one.

    Attributes:
        files: The names written.
        errors: Name -> the error of each file that could not be written.
    """

    def __init__(self, output_dir: Path):
        self.output_dir = Path(output_dir)
        self.output_dir.mkdir(parents=True, exist_ok=True)
        self.files: list[str] = []
        self.errors: dict[str, str] = {}

    def save(self, name: str, write: Callable[[Path], None]) -> None:
        """Calls ``write(path)`` for ``output_dir / name``; records the name or the error."""
        try:
            write(self.output_dir / name)
            self.files.append(name)
        except Exception as error:  # recorded in result.json; the other files still get written
            self.errors[name] = f"{type(error).__name__}: {error}"

    def write_json(self, name: str, value: dict) -> None:
        """Writes ``value`` as JSON (numpy values as plain numbers, NaN and inf as null)."""
        (self.output_dir / name).write_text(json.dumps(jsonable(value), indent=2))


def jsonable(value):
    """``value`` with numpy scalars and arrays as Python values and non-finite floats as None."""
    if isinstance(value, dict):
        return {str(key): jsonable(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_views_csv(path: Path, views: list[dict]) -> None:
    """One row per look-around view: the map's measures, the segmenter's target pixels, and
    the single view's measures completed and shell-only."""
    columns = ["view", *VIEW_KEYS, "target_pixels"]
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns + list(BASELINE_COLUMNS))
        for view in views:
            baseline = [
                view[key][measure]
                for key in ("baseline", "baseline_shell")
                for measure in ("box_iou", "volume_iou", "centroid_error_m")
            ]
            writer.writerow([view[key] for key in columns] + baseline)


def save_views_png(
    path: Path,
    color_rgb: np.ndarray,
    catalog_labels: np.ndarray,
    depth_m: np.ndarray,
    title: str = "",
) -> None:
    """Saves color | label | depth side by side with titles (matplotlib, no display needed)."""
    palette = label_palette_rgb(NUM_CLASSES)
    label_rgb = palette[np.clip(catalog_labels, 0, NUM_CLASSES - 1)]
    finite_depth = np.where(np.isfinite(depth_m), depth_m, np.nan)
    present = [int(label) for label in np.unique(catalog_labels) if 0 < label < NUM_CLASSES]
    names = label_names()

    # matplotlib's object API (no pyplot): no display and no global backend are involved.
    figure = Figure(figsize=(15, 4.4), constrained_layout=True)
    axes = figure.subplots(1, 3)
    axes[0].imshow(color_rgb)
    axes[0].set_title("color")
    axes[1].imshow(label_rgb, interpolation="nearest")
    axes[1].set_title("label (catalog ids)")
    for label in present:
        axes[1].plot([], [], "s", color=palette[label] / 255.0, label=f"{label} {names[label]}")
    if present:
        axes[1].legend(loc="lower left", fontsize=7, framealpha=0.8)
    depth_image = axes[2].imshow(finite_depth, cmap="viridis")
    axes[2].set_title("depth [m]")
    figure.colorbar(depth_image, ax=axes[2], fraction=0.046)
    for axis in axes:
        axis.set_xticks([])
        axis.set_yticks([])
    if title:
        figure.suptitle(title)
    figure.savefig(path, dpi=90)


def plot_iou_vs_time(path: Path, samples: list[dict], views: list[dict], title: str) -> None:
    """Box and volume IU of the map's target segment over time, the single views' box IU, the
    camera speed, and grey lines at the fused frames (the paper's figure)."""
    t = np.array([s["t"] for s in samples])
    figure = Figure(figsize=(9, 4.2), constrained_layout=True)
    axis = figure.subplots()
    for key, label, color in (
        ("box_iou", "box IU", "tab:blue"),
        ("volume_iou", "volume IU", "tab:green"),
    ):
        values = np.array([np.nan if s[key] is None else s[key] for s in samples])
        axis.plot(t, values, color=color, label=f"{label} (multi-view map)")
    for key, marker, label in (
        ("baseline", "o", "box IU, single view, completed"),
        ("baseline_shell", "x", "box IU, single view, shell only"),
    ):
        if views:
            axis.plot(
                [v["t"] for v in views],
                [np.nan if v[key]["box_iou"] is None else v[key]["box_iou"] for v in views],
                marker, linestyle="none", color="tab:orange", label=label,
            )
    for sample in samples:
        if sample["fused"]:
            axis.axvline(sample["t"], color="0.85", linewidth=0.8, zorder=0)
    axis.set_xlabel("time [s]")
    axis.set_ylabel("IU")
    axis.set_ylim(0, 1)
    twin = axis.twinx()
    twin.plot(t, [s["camera_speed"] for s in samples], color="tab:red", linewidth=0.8)
    twin.set_ylabel("camera speed [m/s]", color="tab:red")
    axis.legend(loc="upper left", fontsize=8)
    axis.set_title(f"{title} (grey lines: fused frames)")
    figure.savefig(path, dpi=90)


def save_meshcat_html(path: Path, meshcat, meshcat_visualizer) -> None:
    """Ends the recording and saves Meshcat's scene with it as one self-contained page."""
    meshcat_visualizer.StopRecording()
    meshcat_visualizer.PublishRecording()
    path.write_text(meshcat.StaticHtml())
