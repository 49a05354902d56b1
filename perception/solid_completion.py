"""Solid segments: completes a label's interior from the evidence kept in the map (beyond paper).

A depth camera only ever returns an object's surface, so the map occupies a shell one voxel thick
while the object is solid; the paper's box IU stays near 0.11 for that reason. The integrator
keeps, per voxel, how often it was carved free (``miss_count``), how often its line of sight was
blocked at or before it (``blocked_count``), and how often its center lay behind a return of each
label by at most ``shadow_thickness_m`` (``shadow_count``). A voxel inside an object is never
carved and, from every view whose ray to it was blocked, sits in that object's shadow; a voxel
beside or behind the object is carved by some view, shadowed by something else (a neighbor), or
lies deeper behind the surface than the thickness limit in some view. What no view can tell
apart is the space right behind the object within that limit: set ``shadow_thickness_m`` from
the target's size when it is known.

:func:`complete_solid` is a pure function of the map: the voxels with that evidence (by default
kept only where connected to the label's occupied shell), optionally with the shell itself.
About half of the shell voxels have their centers outside the object, so leaving the shell out
raises the IU; the shell voxels whose centers lie behind the surface in every view pass the
shadow test anyway.

Measured (``tests/test_solid_completion.py``: a 12 x 9 x 8 cm box on a bin floor, four views
through the opening, 5 mm voxels, 90 % soft labels): box IU of the occupied shell 0.045 after one
view and 0.087 after four (the paper reports about 0.05 and 0.11); of the completed solid 0.73,
0.86 and 0.86 after two, three and four views with ``shadow_thickness_m`` = 0.12 (the box's
longest edge); 0.69, 0.75 and 0.73 with the default 0.10.
"""

import dataclasses

import numpy as np
import scipy.ndimage

from shelfpick.perception.label_map import NO_LABEL, LabelOccupancyMap


@dataclasses.dataclass
class SolidCompletionConfig:
    """Settings of :func:`complete_solid`.

    Attributes:
        min_shadow_views: Frames a voxel must have been shadowed by the label in.
        min_shadow_fraction: Of the frames that blocked the voxel's line of sight, the fraction
            whose blocker was the label (1.0: every one of them).
        max_miss_count: Frames a candidate may have been carved free in (0: never; more tolerates
            depth noise at the silhouette).
        keep_connected_to_surface: Keep only the filled components (26-connected) that touch the
            label's occupied voxels.
        include_surface: Add every occupied voxel of the label. Off by default: about half of
            the shell voxels have their centers outside the object (the surface crosses them);
            the shadow test keeps those whose centers lie behind the surface in every view.
    """

    min_shadow_views: int = 2
    min_shadow_fraction: float = 1.0
    max_miss_count: int = 0
    keep_connected_to_surface: bool = True
    include_surface: bool = False

    def validate(self) -> None:
        """Raises ValueError naming the bad field and value."""
        if int(self.min_shadow_views) != self.min_shadow_views or self.min_shadow_views < 1:
            raise ValueError(
                f"SolidCompletionConfig.min_shadow_views must be an integer >= 1, got "
                f"{self.min_shadow_views}"
            )
        if not (0.0 <= self.min_shadow_fraction <= 1.0):
            raise ValueError(
                f"SolidCompletionConfig.min_shadow_fraction must be in [0, 1], got "
                f"{self.min_shadow_fraction}"
            )
        if int(self.max_miss_count) != self.max_miss_count or self.max_miss_count < 0:
            raise ValueError(
                f"SolidCompletionConfig.max_miss_count must be an integer >= 0, got "
                f"{self.max_miss_count}"
            )


def interior_candidates(
    label_map: LabelOccupancyMap, label: int, config: SolidCompletionConfig | None = None
) -> np.ndarray:
    """(V,) bool: voxels the shadow evidence says are inside ``label`` (shell not included).

    Raises:
        ValueError: If the map does not keep ``label`` or the config is bad.
    """
    config = config if config is not None else SolidCompletionConfig()
    config.validate()
    channel = label_map.channel_of(label)
    labels = label_map.label_flat()
    other_label = (labels != NO_LABEL) & (labels != label)
    shadow = label_map.shadow_count[:, channel].astype(np.int32)
    blocked = label_map.blocked_count.astype(np.int32)
    return (
        (label_map.miss_count.astype(np.int32) <= config.max_miss_count)
        & (shadow >= config.min_shadow_views)
        & (shadow >= config.min_shadow_fraction * blocked)
        & ~other_label
    )


def complete_solid(
    label_map: LabelOccupancyMap, label: int, config: SolidCompletionConfig | None = None
) -> np.ndarray:
    """The solid segment of ``label``: its occupied voxels plus the interior the map supports.

    Args:
        label_map: A map integrated with ``track_shadows`` (otherwise the result is the occupied
            shell alone).
        label: The label to complete.
        config: The completion's settings.

    Returns:
        (nx, ny, nz) bool grid of the completed segment.
    """
    config = config if config is not None else SolidCompletionConfig()
    surface = label_map.occupied_mask(label).reshape(-1)
    filled = interior_candidates(label_map, label, config)
    if config.include_surface:
        filled |= surface
    filled = filled.reshape(label_map.grid.shape)
    if config.keep_connected_to_surface and filled.any():
        # Components of fill and shell together, so that fill touching the shell counts even
        # when the shell itself is left out.
        components, _ = scipy.ndimage.label(
            filled | surface.reshape(filled.shape), structure=np.ones((3, 3, 3), dtype=bool)
        )
        touching = np.unique(components.reshape(-1)[surface])
        filled &= np.isin(components, touching[touching > 0])
    return filled


def completion_points_W(label_map: LabelOccupancyMap, filled: np.ndarray) -> np.ndarray:
    """(N, 3) float32 world centers of a completed voxel set."""
    return label_map.grid.centers_W(np.flatnonzero(np.asarray(filled).reshape(-1)))
