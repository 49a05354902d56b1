"""The file format of a label occupancy map: one zip-compressed ``.npz``, exact.

Compressed because a bin's map is mostly prior and unobserved voxels. The file holds the format
version, the map's config as JSON, its target label (-1 for a map of all labels), the clip box
and the map's arrays by name. :meth:`LabelOccupancyMap.save
<shelfpick.perception.label_map.LabelOccupancyMap.save>` and ``load`` are the entry points; this
module knows the format alone, not the map.

Format 3 adds the map's ``observed`` mask. Format 2 (still read, without the mask) keeps the
target label beside the config; format 1 (still read) kept it in the config with the shadow
settings of a completion since removed, whose arrays are ignored.
"""

import dataclasses
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

FILE_FORMAT_VERSION = 3
READABLE_FORMAT_VERSIONS = (1, 2, 3)
_NO_TARGET = -1


@dataclasses.dataclass
class MapFileContents:
    """What a map file holds.

    Attributes:
        config_fields: The ``LabelMapConfig`` fields by name.
        target_label: The label a target-only map keeps, None for a map of all labels.
        X_WBox: The clip box pose, 4x4.
        size_m: The clip box's (3,) edge lengths.
        frames_integrated: Frames fused into the map.
        arrays: The map's arrays by name.
    """

    config_fields: dict
    target_label: int | None
    X_WBox: np.ndarray
    size_m: np.ndarray
    frames_integrated: int
    arrays: dict[str, np.ndarray]


def write_map_file(path, contents: MapFileContents) -> None:
    """Writes ``contents`` to ``path`` in the current format."""
    target_label = _NO_TARGET if contents.target_label is None else contents.target_label
    np.savez_compressed(
        Path(path),
        format_version=np.array(FILE_FORMAT_VERSION),
        config_json=np.array(json.dumps(contents.config_fields)),
        target_label=np.array(target_label, dtype=np.int64),
        X_WBox=contents.X_WBox,
        size_m=contents.size_m,
        frames_integrated=np.array(contents.frames_integrated, dtype=np.int64),
        **contents.arrays,
    )


def read_map_file(
    path, array_names: Iterable[str], optional_names: Iterable[str] = ()
) -> MapFileContents:
    """Reads a map file of a readable format.

    Args:
        path: The ``.npz`` file.
        array_names: The arrays to read (others in the file are ignored).
        optional_names: Those of ``array_names`` that files of earlier formats may lack; a
            missing one is left out of the returned arrays.

    Raises:
        ValueError: If the file is not a label map of a readable format or lacks an array
            that is not optional.
    """
    with np.load(Path(path), allow_pickle=False) as data:
        version = int(data["format_version"]) if "format_version" in data else None
        if version not in READABLE_FORMAT_VERSIONS:
            raise ValueError(f"{path} is not a label map file of format {READABLE_FORMAT_VERSIONS}")
        fields = json.loads(str(data["config_json"]))
        if version == 1:
            target_label = fields.pop("target_label")
            fields.pop("track_shadows", None)
            fields.pop("shadow_thickness_m", None)
            fields["target_only"] = target_label is not None
        else:
            stored = int(data["target_label"])
            target_label = None if stored == _NO_TARGET else stored
        optional = set(optional_names)
        present = [name for name in array_names if name in data]
        missing = [name for name in array_names if name not in data and name not in optional]
        if missing:
            raise ValueError(f"{path}: the label map file lacks {', '.join(missing)}")
        return MapFileContents(
            config_fields=fields,
            target_label=target_label,
            X_WBox=np.array(data["X_WBox"]),
            size_m=np.array(data["size_m"]),
            frames_integrated=int(data["frames_integrated"]),
            arrays={name: np.array(data[name]) for name in present},
        )
