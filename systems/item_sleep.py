"""Items at rest sleep: the simulation stops integrating an item that lies still far from the robot.

Most of a pick the robot looks around or carries an item to the tote while everything in the
shelf lies still, and yet each step the plant solves every item's contact with the shelf: that
was the largest share of the physics cost. As physics engines put resting bodies to sleep, an
:class:`ItemSleeper`, called by the runner between simulator steps, locks the floating joint of
an item that has stayed quiet (within ``max_drift_m`` and ``max_drift_deg`` of the pose where it
came to rest, for ``quiet_time_s``: an item rocking in place on its contact is quiet too) while
no geometry of the robot, no moving item and no item the robot is near came within
``wake_distance_m`` of it, and filters its collisions with the static world (its pose and the
contact it rests on are kept exactly; other bodies still collide with it as with a fixed body).
It wakes the item (unlocked, its contacts back, its velocity zero as it was) as soon as one of
them comes that near.

Nearness is measured between bounding spheres: one per collision geometry of the robot, one per
item about its geometries, so the check is cheap and conservative. It is simulation bookkeeping
only: no robot system reads it, and ``result.json`` records what it did (``item_sleep``).
"""

import dataclasses

import numpy as np
from pydrake.geometry import (
    Box,
    Capsule,
    CollisionFilterDeclaration,
    Convex,
    Cylinder,
    Ellipsoid,
    GeometrySet,
    Mesh,
    Sphere,
)
from pydrake.systems.framework import Context

from shelfpick.systems.station import Station


@dataclasses.dataclass
class ItemSleepConfig:
    """When an item at rest sleeps and when it wakes.

    Attributes:
        enabled: Put resting items to sleep (off: every item is integrated every step).
        max_drift_m: An item whose position stays this near where it was when it last moved
            (and its orientation within ``max_drift_deg``) is quiet; farther, it is moving.
        max_drift_deg: See ``max_drift_m``.
        quiet_time_s: How long an item stays quiet before it may sleep.
        wake_distance_m: A sleeping item wakes when a robot geometry or a moving item comes this
            near (between bounding spheres); an item this near them does not fall asleep.
    """

    enabled: bool = True
    max_drift_m: float = 0.001
    max_drift_deg: float = 0.5
    quiet_time_s: float = 0.5
    wake_distance_m: float = 0.1

    def validate(self, prefix: str = "item_sleep") -> None:
        """Raises ValueError naming the first bad value."""
        for name in ("max_drift_m", "max_drift_deg", "wake_distance_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}.{name} must be a positive number, got {value!r}")
        if not (np.isfinite(self.quiet_time_s) and self.quiet_time_s >= 0):
            raise ValueError(
                f"{prefix}.quiet_time_s must be a number >= 0, got {self.quiet_time_s!r}"
            )


def bounding_radius_m(shape) -> float:
    """The radius of a sphere about the shape's own origin that holds the whole shape."""
    if isinstance(shape, Sphere):
        return float(shape.radius())
    if isinstance(shape, Box):
        return float(np.linalg.norm(shape.size()) / 2)
    if isinstance(shape, Cylinder):
        return float(np.hypot(shape.radius(), shape.length() / 2))
    if isinstance(shape, Capsule):
        return float(shape.radius() + shape.length() / 2)
    if isinstance(shape, Ellipsoid):
        return float(max(shape.a(), shape.b(), shape.c()))
    if isinstance(shape, (Mesh, Convex)):
        vertices = shape.GetConvexHull().vertices()
        return float(max(np.linalg.norm(vertex) for vertex in vertices))
    raise ValueError(f"no bounding radius for a {type(shape).__name__} collision geometry")


@dataclasses.dataclass
class _Spheres:
    """Bounding spheres fixed in bodies: the body of each, its center in that body, its radius."""

    bodies: list
    p_BC: np.ndarray
    radius_m: np.ndarray

    def centers_W(self, plant, plant_context: Context) -> np.ndarray:
        return np.array([
            plant.EvalBodyPoseInWorld(plant_context, body) @ p
            for body, p in zip(self.bodies, self.p_BC, strict=True)
        ]).reshape(-1, 3)


class ItemSleeper:
    """Puts the station's resting items to sleep and wakes them (see the module docstring).

    Args:
        station: The station whose items sleep.
        config: When they sleep and wake.
    """

    def __init__(self, station: Station, config: ItemSleepConfig):
        config.validate()
        self._station = station
        self._config = config
        plant = station.plant
        inspector = station.scene_graph.model_inspector()
        self._names = list(station.items)
        self._joints = []
        self._geometries = []
        self._item_bodies = []
        radii = []
        for name in self._names:
            instance = station.items[name]
            self._joints.append([
                plant.get_joint(index) for index in plant.GetJointIndices(instance)
                if plant.get_joint(index).num_velocities() > 0
            ])
            body = station.item_body(name)
            ids = plant.GetCollisionGeometriesForBody(body)
            self._geometries.append(ids)
            # One sphere about the body's origin holding every geometry of the item.
            reach = [np.linalg.norm(inspector.GetPoseInFrame(g).translation())
                     + bounding_radius_m(inspector.GetShape(g)) for g in ids]
            self._item_bodies.append(body)
            radii.append(max(reach, default=0.0))
        self._item_radius_m = np.array(radii)
        robot = ([], [], [])
        for index in plant.GetBodyIndices(station.humanoid):
            body = plant.get_body(index)
            for g in plant.GetCollisionGeometriesForBody(body):
                robot[0].append(body)
                robot[1].append(inspector.GetPoseInFrame(g).translation())
                robot[2].append(bounding_radius_m(inspector.GetShape(g)))
        self._robot = _Spheres(robot[0], np.array(robot[1]).reshape(-1, 3), np.array(robot[2]))
        moving = {station.humanoid, *station.items.values()}

        def is_static(geometry_id) -> bool:
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry_id))
            return body is None or body.model_instance() not in moving

        self._static = GeometrySet([
            g for g in inspector.GetAllGeometryIds()
            if inspector.GetProximityProperties(g) is not None and is_static(g)
        ])
        self._quiet_s = np.zeros(len(self._names))
        self._anchors = [None] * len(self._names)
        self._filters = [None] * len(self._names)
        self._last_time_s = None
        self.sleeps = 0
        self.wakes = 0
        self.asleep_item_s = 0.0

    def asleep(self) -> list[str]:
        """The instance names of the items asleep now."""
        return [name for name, f in zip(self._names, self._filters, strict=True) if f is not None]

    def update(self, diagram_context: Context) -> None:
        """Wakes the items the robot or a moving item came near, and puts to sleep the items
        that stayed quiet long enough far from both. Call it between simulator steps."""
        if not self._config.enabled or not self._names:
            return
        plant = self._station.plant
        plant_context = plant.GetMyMutableContextFromRoot(diagram_context)
        time_s = diagram_context.get_time()
        dt = 0.0 if self._last_time_s is None else time_s - self._last_time_s
        self._last_time_s = time_s
        asleep = np.array([f is not None for f in self._filters])
        self.asleep_item_s += dt * int(asleep.sum())
        X_WItems = [plant.EvalBodyPoseInWorld(plant_context, body) for body in self._item_bodies]
        moving = np.array([not asleep[i] and self._moved(i, X_WItem)
                           for i, X_WItem in enumerate(X_WItems)])
        self._quiet_s = np.where(moving, 0.0, self._quiet_s + dt)
        # Each item's sphere is about its body's origin.
        items_W = np.array([X_WItem.translation() for X_WItem in X_WItems]).reshape(-1, 3)
        near = self._near_robot(plant, plant_context, items_W)
        gap = (np.linalg.norm(items_W[:, None] - items_W[None], axis=2)
               - self._item_radius_m[:, None] - self._item_radius_m[None])
        touching = (gap < self._config.wake_distance_m) & ~np.eye(len(self._names), dtype=bool)
        # A moving item wakes what it comes near, and so does an item the robot comes near (the
        # robot may push it into them before the next call).
        pushed = moving | near
        awake_needed = near | (touching & pushed[None]).any(axis=1)
        for i in np.flatnonzero(asleep & awake_needed):
            self._wake(i, plant_context, diagram_context)
        may_sleep = ~asleep & ~awake_needed & (self._quiet_s >= self._config.quiet_time_s)
        for i in np.flatnonzero(may_sleep):
            self._sleep(i, plant_context, diagram_context)

    def wake(self, instance_name: str, diagram_context: Context) -> None:
        """Wakes item ``instance_name`` now (nothing happens when it is awake)."""
        i = self._names.index(instance_name)
        if self._filters[i] is not None:
            plant_context = self._station.plant.GetMyMutableContextFromRoot(diagram_context)
            self._wake(i, plant_context, diagram_context)

    def record(self) -> dict:
        """What the sleeper did, for ``result.json``."""
        return {
            "enabled": self._config.enabled,
            "sleeps": self.sleeps,
            "wakes": self.wakes,
            "asleep_item_s": round(self.asleep_item_s, 3),
            "asleep_at_end": self.asleep(),
        }

    def _moved(self, i: int, X_WItem) -> bool:
        """Whether item ``i`` left its anchor pose (which then moves to where it is)."""
        anchor = self._anchors[i]
        if anchor is not None:
            R = anchor.rotation().inverse() @ X_WItem.rotation()
            angle_deg = np.degrees(abs(R.ToAngleAxis().angle()))
            if (np.linalg.norm(X_WItem.translation() - anchor.translation())
                    <= self._config.max_drift_m and angle_deg <= self._config.max_drift_deg):
                return False
        self._anchors[i] = X_WItem
        return True

    def _near_robot(self, plant, plant_context: Context, items_W: np.ndarray) -> np.ndarray:
        robot_W = self._robot.centers_W(plant, plant_context)
        gap = (np.linalg.norm(items_W[:, None] - robot_W[None], axis=2)
               - self._item_radius_m[:, None] - self._robot.radius_m[None])
        return (gap < self._config.wake_distance_m).any(axis=1)

    def _filter_manager(self, diagram_context: Context):
        """The collision filters of the scene graph's context (the transient declarations)."""
        scene_graph = self._station.scene_graph
        return scene_graph.collision_filter_manager(
            scene_graph.GetMyMutableContextFromRoot(diagram_context)
        )

    def _sleep(self, i: int, plant_context: Context, diagram_context: Context) -> None:
        for joint in self._joints[i]:
            joint.Lock(plant_context)
        self._filters[i] = self._filter_manager(diagram_context).ApplyTransient(
            CollisionFilterDeclaration().ExcludeBetween(GeometrySet(self._geometries[i]),
                                                         self._static)
        )
        self.sleeps += 1

    def _wake(self, i: int, plant_context: Context, diagram_context: Context) -> None:
        self._filter_manager(diagram_context).RemoveDeclaration(self._filters[i])
        self._filters[i] = None
        for joint in self._joints[i]:
            joint.Unlock(plant_context)
        self._quiet_s[i] = 0.0
        self.wakes += 1
