"""The active look-around's settings: a scenario's ``look_around.active`` block.

Kept apart from :mod:`shelfpick.planning.next_best_view` (which uses them) so that
:class:`~shelfpick.planning.look_around.LookAroundConfig` can hold them without an import cycle.
This module is loaded with ``yaml_load_typed``, so it keeps real annotations.
"""

import dataclasses
import math

from shelfpick.models.humanoid import SQUAT_RANGE_M
from shelfpick.planning.view_information import ViewInformationConfig

MAX_PITCH_OFFSET_DEG = 60.0
"""Largest head pitch offset (deg) a look-around view may take about its aiming pitch."""
_MAX_BASE_SHIFT_M = 0.20


@dataclasses.dataclass
class ActiveLookConfig:
    """Where the active look-around may look from, and when it stops.

    Candidate views are every combination of a standing point shifted sideways along the shelf
    (``base_shifts_m``), a torso height (``squat_m``) and a head pitch offset about the pitch that
    aims the camera at the target (its believed center, the bin's center before it is seen); the
    head pans toward it.

    Attributes:
        squat_m: ``squat`` joint targets (m; negative lowers the legs, positive lifts the torso).
        head_pitch_offsets_deg: Pitch offsets about the aiming pitch (deg, + looks down).
        base_shifts_m: Sideways shifts of the standing point along the shelf's width (m; the
            robot steps back to its standing point before it reaches).
        max_views: The view budget (views fused at most).
        min_views: Views taken before the look-around may stop as converged.
        converged_shift_m: The target's estimate (fitted center, else segment centroid) moved less
            than this over the last view.
        min_gain_fraction: ... and the best next view would gain less than this fraction of what
            the first view chosen once the target was seen would gain.
        motion_cost_per_s: Score lost per second of motion to a view (the score is the view's
            gain over the best candidate's gain, minus this times the motion time), once the
            target has been seen; ``search_motion_cost_per_s`` before (while searching, a far
            view is worth its motion).
        min_separation_m: A candidate whose camera stands within this distance of a view taken
            and ...
        min_separation_deg: ... looks within this angle of it is not taken again (the map fuses
            one frame per still period, so a view repeated adds nothing).
        information: How a view's information is computed.
        search_fixed_views: When the look-around ends without the target, it first takes the
            fixed look-around's views it has not taken (from the standing point), one by one
            until the target is seen, before a declutter move or giving up.
        max_declutter_moves: When the look-around ends without the target (or with fewer than
            ``sliver_voxels`` of it), the item hiding the most of the unseen bin is moved aside
            within the bin and the look-around starts again, at most this many times (0: never).
        sliver_voxels: Fewer occupied target voxels than this (a sliver: too few for the model
            fit) count as not found, for the search and the declutter.
        set_down_clearance_m: A moved item is set down this far from the bin's walls at least.
    """

    squat_m: list[float] = dataclasses.field(
        default_factory=lambda: [-0.15, -0.10, -0.05, 0.0, 0.05, 0.10]
    )
    head_pitch_offsets_deg: list[float] = dataclasses.field(
        default_factory=lambda: [-10.0, 0.0, 10.0]
    )
    base_shifts_m: list[float] = dataclasses.field(default_factory=lambda: [-0.10, 0.0, 0.10])
    max_views: int = 5
    min_views: int = 3
    converged_shift_m: float = 0.005
    min_gain_fraction: float = 0.5
    motion_cost_per_s: float = 0.15
    search_motion_cost_per_s: float = 0.0
    min_separation_m: float = 0.03
    min_separation_deg: float = 5.0
    information: ViewInformationConfig = dataclasses.field(
        default_factory=ViewInformationConfig
    )
    search_fixed_views: bool = True
    max_declutter_moves: int = 1
    sliver_voxels: int = 20
    set_down_clearance_m: float = 0.03

    def validate(self, prefix: str = "ActiveLookConfig") -> None:
        """Raises ValueError naming the first bad field and its value."""
        lists = (
            ("squat_m", SQUAT_RANGE_M[0], SQUAT_RANGE_M[1]),
            ("head_pitch_offsets_deg", -MAX_PITCH_OFFSET_DEG, MAX_PITCH_OFFSET_DEG),
            ("base_shifts_m", -_MAX_BASE_SHIFT_M, _MAX_BASE_SHIFT_M),
        )
        for name, low, high in lists:
            values = getattr(self, name)
            if not values:
                raise ValueError(f"{prefix}.{name} must not be empty, got {values!r}")
            for index, value in enumerate(values):
                if not (math.isfinite(value) and low - 1e-12 <= value <= high + 1e-12):
                    raise ValueError(
                        f"{prefix}.{name}[{index}] must be in [{low:g}, {high:g}], got {value!r}"
                    )
        for name in ("max_views", "min_views"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{prefix}.{name} must be a positive integer, got {value!r}")
        for name in ("max_declutter_moves", "sliver_voxels"):
            value = getattr(self, name)
            if int(value) != value or value < 0:
                raise ValueError(f"{prefix}.{name} must be an integer >= 0, got {value!r}")
        if self.min_views > self.max_views:
            raise ValueError(
                f"{prefix}.min_views ({self.min_views}) must be <= max_views ({self.max_views})"
            )
        for name in ("converged_shift_m", "motion_cost_per_s", "search_motion_cost_per_s",
                     "min_separation_m",
                     "min_separation_deg", "set_down_clearance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{name} must be finite and >= 0, got {value!r}")
        if not (0.0 <= self.min_gain_fraction <= 1.0):
            raise ValueError(
                f"{prefix}.min_gain_fraction must be in [0, 1], got {self.min_gain_fraction!r}"
            )
        self.information.validate(f"{prefix}.information")
