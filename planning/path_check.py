"""Does the robot's joint-space path between two planned postures stay clear of the shelf (and
the tote, when the planning model holds it)?

The reach IK keeps each posture clear of the shelf, but the controller interpolates between
postures in joint space, and the interpolation can sweep a hand through a divider (two postures
of a yawed approach, a wrist turning over). This samples every segment of a path on the
planning model and reports the closest approach, so a plan that would hit the shelf is refused
(and the next grasp candidate tried) instead of executed.
"""

import dataclasses

import numpy as np

from shelfpick.planning.reach import PlanningModel


@dataclasses.dataclass(frozen=True)
class PathClearance:
    """The closest the robot comes to the shelf along a path.

    Attributes:
        distance_m: The smallest signed distance (negative: penetration).
        segment: The segment (``k`` is from waypoint ``k`` to ``k + 1``) where it occurs.
        fraction: Where along that segment (0 to 1).
        bodies: ``"robot body | shelf geometry"`` of the closest pair ("" when none is near).
    """

    distance_m: float
    segment: int
    fraction: float
    bodies: str


def _closest_pair(model: PlanningModel, q: np.ndarray, influence_m: float) -> tuple[float, str]:
    plant = model.plant
    context = model.plant_context()
    plant.SetPositions(context, np.asarray(q, dtype=float))
    query = plant.get_geometry_query_input_port().Eval(context)
    inspector = query.inspector()
    best = (np.inf, "")
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(influence_m):
        if pair.distance < best[0]:
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(pair.id_A)).name()
            best = (float(pair.distance), f"{body} | {inspector.GetName(pair.id_B)}")
    return best


def path_clearance(
    model: PlanningModel,
    waypoints: list[np.ndarray],
    samples_per_segment: int = 12,
    influence_m: float = 0.05,
) -> PathClearance:
    """Samples the straight joint-space segments between ``waypoints`` (the humanoid's positions)
    and returns the closest approach to the shelf (``inf`` when nothing comes within
    ``influence_m``).

    Raises:
        ValueError: for fewer than two waypoints or fewer than two samples per segment.
    """
    if len(waypoints) < 2:
        raise ValueError(f"a path needs at least 2 waypoints, got {len(waypoints)}")
    if samples_per_segment < 2:
        raise ValueError(f"samples_per_segment must be >= 2, got {samples_per_segment}")
    best = PathClearance(np.inf, 0, 0.0, "")
    for k in range(len(waypoints) - 1):
        q_a, q_b = np.asarray(waypoints[k], float), np.asarray(waypoints[k + 1], float)
        for s in np.linspace(0.0, 1.0, samples_per_segment):
            distance, bodies = _closest_pair(model, (1.0 - s) * q_a + s * q_b, influence_m)
            if distance < best.distance_m:
                best = PathClearance(distance, k, float(s), bodies)
    return best


__all__ = ["PathClearance", "path_clearance"]
