"""The shapes a model fit places, as plain geometry in the model frame ``M``.

A shape is a primitive (``box``, ``cylinder``, ``sphere``: its kind, its half extents along the
model's axes and, for a cylinder, its axis of revolution) or a ``composite``: the union of
primitive parts, each posed in the model frame, inside its envelope box (the half extents). A
composite stands in for an item whose envelope is a box with gaps (a dumbbell's bar between its
heads, a sippy cup's handles beside its body), where the camera sees free space inside the
envelope: only the parts are solid.

Arrays are in meters; points are (..., 3) rows.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

BOX, CYLINDER, SPHERE, COMPOSITE = "box", "cylinder", "sphere", "composite"
PRIMITIVE_KINDS = (BOX, CYLINDER, SPHERE)
SHAPE_KINDS = (*PRIMITIVE_KINDS, COMPOSITE)


@dataclasses.dataclass(frozen=True)
class Part:
    """One primitive of a composite, posed in the model frame.

    Attributes:
        kind: ``box``, ``cylinder`` or ``sphere``.
        half_size_m: (3,) half extents along the part's own axes.
        axis: The cylinder's axis of revolution in the part frame; None otherwise.
        R_MP: (3, 3) the part frame's orientation in the model frame.
        p_MP: (3,) the part frame's origin in the model frame.
    """

    kind: str
    half_size_m: np.ndarray
    axis: int | None
    R_MP: np.ndarray
    p_MP: np.ndarray


def part_from_solid(kind: str, params, X_MP) -> Part:
    """The :class:`Part` of one solid as ``shelfpick.models.items`` builds it: ``box`` (x, y, z
    sizes), ``cylinder`` (radius, length along the geometry's z) or ``sphere`` (radius,), posed by
    the (4, 4) ``X_MP``.

    Raises:
        ValueError: naming a kind without a part, or bad parameters.
    """
    params = tuple(float(value) for value in params)
    if not all(math.isfinite(value) and value > 0 for value in params):
        raise ValueError(f"a {kind} part needs finite positive parameters, got {params}")
    X = np.asarray(X_MP, dtype=np.float64)
    if kind == BOX and len(params) == 3:
        half, axis = 0.5 * np.array(params), None
    elif kind == CYLINDER and len(params) == 2:
        radius, length = params
        half, axis = np.array([radius, radius, 0.5 * length]), 2
    elif kind == SPHERE and len(params) == 1:
        half, axis = np.full(3, params[0]), None
    else:
        raise ValueError(
            f"no part for a {kind!r} solid with parameters {params}: expected box (3), "
            "cylinder (2) or sphere (1)"
        )
    return Part(kind, half, axis, X[:3, :3].copy(), X[:3, 3].copy())


def signed_distance_M(
    kind: str, half_size_m: np.ndarray, axis: int | None, points_M, parts: tuple[Part, ...] = ()
) -> np.ndarray:
    """Signed distance (m; < 0 inside) of points (..., 3) in the model frame to a shape.

    Args:
        kind: ``box``, ``cylinder``, ``sphere`` or ``composite``.
        half_size_m: (3,) half extents along the model's x, y, z (a composite's envelope).
        axis: The cylinder's axis of revolution (0, 1 or 2); unused otherwise.
        points_M: (..., 3) points in the model frame.
        parts: A composite's parts (its distance is the smallest of theirs: exact outside the
            union, and inside it the depth in the part the point is deepest in).
    """
    points_M = np.asarray(points_M, dtype=np.float64)
    if kind == COMPOSITE:
        if not parts:
            raise ValueError("a composite shape needs at least one part")
        distances = [
            signed_distance_M(part.kind, part.half_size_m, part.axis, (points_M - part.p_MP)
                              @ part.R_MP)
            for part in parts
        ]
        return np.minimum.reduce(distances)
    if kind == BOX:
        q = np.abs(points_M) - half_size_m
        return _box_distance(q)
    if kind == CYLINDER:
        a, b = [i for i in range(3) if i != axis]
        radial = np.sqrt(points_M[..., a] ** 2 + points_M[..., b] ** 2) - half_size_m[a]
        axial = np.abs(points_M[..., axis]) - half_size_m[axis]
        return _box_distance(np.stack([radial, axial], axis=-1))
    if kind == SPHERE:
        return np.sqrt(np.sum(points_M**2, axis=-1)) - half_size_m[0]
    raise ValueError(f"unknown shape kind {kind!r}: expected one of {SHAPE_KINDS}")


def _box_distance(q: np.ndarray) -> np.ndarray:
    """The box SDF from ``q = |p| - half`` (any number of axes in the last dimension)."""
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=-1))
    return outside + np.minimum(q.max(axis=-1), 0.0)


def half_extents_Bin(kind: str, half_size_m, axis: int | None, R_BinModel) -> np.ndarray:
    """(P, 3) half extents along the bin axes of the shape rotated by (P, 3, 3) rotations (a
    composite's are its envelope box's)."""
    R = np.asarray(R_BinModel, dtype=np.float64).reshape(-1, 3, 3)
    if kind in (BOX, COMPOSITE):
        return np.abs(R) @ half_size_m
    if kind == CYLINDER:
        radius = half_size_m[(axis + 1) % 3]
        a = np.abs(R[:, :, axis])
        return half_size_m[axis] * a + radius * np.sqrt(np.clip(1.0 - a**2, 0.0, 1.0))
    return np.full((R.shape[0], 3), half_size_m[0])


def primitive_volume_m3(kind: str, half_size_m, axis: int | None) -> float:
    """The volume of a box, cylinder or sphere (a composite's is :func:`interior_samples_M`'s
    business: its parts overlap)."""
    if kind == BOX:
        return float(np.prod(2.0 * np.asarray(half_size_m)))
    if kind == CYLINDER:
        radius = half_size_m[(axis + 1) % 3]
        return math.pi * radius**2 * 2.0 * half_size_m[axis]
    if kind == SPHERE:
        return 4.0 / 3.0 * math.pi * half_size_m[0] ** 3
    raise ValueError(f"no closed-form volume for a {kind!r} shape")


def interior_samples_M(
    kind: str, half_size_m, axis: int | None, max_samples: int, voxel_size_m: float,
    parts: tuple[Part, ...] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """A lattice of the shape's interior, about ``max_samples`` points (no finer than a voxel),
    and each sample's share of the shape's volume in voxels.

    Every axis gets at least two layers: a single middle layer would not see a thin item's faces
    enter carved space until its middle did. A composite's lattice spans its envelope and keeps
    the points inside a part; its volume is the envelope's times the share kept.
    """
    sizes = 2.0 * np.asarray(half_size_m, dtype=np.float64)
    spacing = max(voxel_size_m, (np.prod(sizes) / max_samples) ** (1.0 / 3.0))
    for _ in range(3):
        counts = np.maximum(2, np.ceil(sizes / spacing - 1e-9)).astype(int)
        free_axes = np.count_nonzero(counts > 2)
        if np.prod(counts) <= 1.3 * max_samples or free_axes == 0:
            break
        # The forced layers of thin axes take their share: coarsen the others.
        spacing *= (np.prod(counts) / max_samples) ** (1.0 / free_axes)
    axes = [
        -h + (np.arange(n) + 0.5) * (2.0 * h / n)
        for h, n in zip(half_size_m, counts, strict=True)
    ]
    grids = np.meshgrid(*axes, indexing="ij")
    lattice = np.stack([g.reshape(-1) for g in grids], axis=1)
    samples = lattice[signed_distance_M(kind, half_size_m, axis, lattice, parts) < 0]
    if kind == COMPOSITE:
        volume_m3 = float(np.prod(sizes)) * samples.shape[0] / lattice.shape[0]
    else:
        volume_m3 = primitive_volume_m3(kind, half_size_m, axis)
    # The samples share the shape's volume: the cost is an integral whatever their number.
    volume_voxels = volume_m3 / voxel_size_m**3
    return samples, np.full(samples.shape[0], volume_voxels / max(samples.shape[0], 1))
