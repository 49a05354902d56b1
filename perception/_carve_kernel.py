"""The compiled (numba) projective carving pass of the label map (see ``map_integrator``).

:func:`carve_free_voxels` runs over every voxel of the clip box, one column of voxels (fixed
``i, j``, every ``k``, contiguous in the map's arrays) at a time, in two phases: first each voxel's
pixel, by arithmetic alone (the compiler runs it on vectors), then the depth comparisons and
updates (the numpy passes it replaced wrote and re-read a dozen whole-grid arrays). Tried and not
faster (5 mm, the machine loaded: 1.85 against 1.65 ms a frame): the second phase as branch-free
vector loops, the depth gathered per voxel and the update as selects over each column with a free
voxel.

Hit voxels of this frame are those whose stamp in the slot scratch is above the frame's base (see
``_map_kernels``).
"""

import numpy as np

from shelfpick.perception._kernel_support import jit


@jit(inline="always")
def _column_pixels(x_ij, y_ij, z_ij, terms_k, camera, image_size, pixels):
    """The pixel of each voxel of a column (-1 out of view), for :func:`carve_free_voxels`.

    Arithmetic only, no memory reads and no branches: the compiler runs it on vectors.
    """
    one = np.float32(1.0)
    min_z = np.float32(1e-6)
    width, height = np.float32(image_size[0]), np.float32(image_size[1])
    for k in range(pixels.size):
        z = z_ij + terms_k[2, k]
        inverse_z = one / z
        u = (terms_k[0, k] + x_ij) * inverse_z
        u = u * camera[0] + camera[2]
        v = (terms_k[1, k] + y_ij) * inverse_z
        v = v * camera[1] + camera[3]
        # int(u) - 1 is in [0, width) exactly when 1 <= u < width + 1 (NaN fails).
        in_view = (z > min_z) & (u >= one) & (u < width + one) & (v >= one) & (v < height + one)
        # Out of view the conversions are discarded (they may be of NaN or inf).
        column = np.int64(u) if in_view else 1
        row = np.int64(v) if in_view else 1
        pixels[k] = (row - 1) * image_size[0] + (column - 1) if in_view else -1


@jit()
def carve_free_voxels(
    axis_terms,
    camera,
    image_size,
    depth_flat,
    depth_limits,
    margin_m,
    stamps,
    slot_base,
    miss_shift,
    log_odds_miss,
    shift_floor,
    miss_count,
    observed,
):
    """The projective carving pass: misses every voxel seen in front of a return; returns their
    count.

    Voxel ``(i, j, k)``'s center in the camera frame is, per coordinate ``a``,
    ``(axis_terms[0][a, i] + axis_terms[1][a, j]) + axis_terms[2][a, k]`` in float32. It projects
    to the nearest pixel ``(int(y / z * fy + cy + 1.5) - 1, int(x / z * fx + cx + 1.5) - 1)`` (the
    truncation is the floor for every pixel in view); it is free when ``z > 1e-6``, the pixel is
    in the image and holds a return (finite, in ``(min, max]``), and ``z < depth - margin_m``. A
    free voxel that holds a return in this frame (a stamp above ``slot_base``) is not carved:
    occupied wins. A carved voxel gets ``shift = max(shift + log_odds_miss, shift_floor)``, its
    saturating ``miss_count`` + 1 and ``observed``. The numpy passes this replaced did the same
    float32 operations in the same order, and chose the same voxels.

    Args:
        axis_terms: ((3, nx), (3, ny), (3, nz)) float32: each grid axis' term of the centers.
        camera: (4,) float32 ``(fx, fy, cx + 1.5, cy + 1.5)``.
        image_size: (2,) int64 ``(width, height)``.
        depth_flat: (H W,) float32 z-depth per pixel.
        depth_limits: (2,) float32 ``(min_depth_m, max_depth_m)`` of a return.
        margin_m: float32 carving margin.
        stamps: (V,) int32 slot scratch; above ``slot_base`` at this frame's hit voxels.
        slot_base: The frame's stamp base.
        miss_shift: (V,) float32.
        log_odds_miss: float32 ``logit(p_miss)``.
        shift_floor: float32 ``logit(p_min) - logit(p_max)``.
        miss_count: (V,) uint16.
        observed: (V,) bool.
    """
    terms_i, terms_j, terms_k = axis_terms
    min_depth_m, max_depth_m = depth_limits[0], depth_limits[1]
    infinity = np.float32(np.inf)
    count_max = np.uint16(65535)
    nj, nk = terms_j.shape[1], terms_k.shape[1]
    pixels = np.empty(nk, dtype=np.int64)
    carved = 0
    for i in range(terms_i.shape[1]):
        for j in range(nj):
            x_ij = terms_i[0, i] + terms_j[0, j]
            y_ij = terms_i[1, i] + terms_j[1, j]
            z_ij = terms_i[2, i] + terms_j[2, j]
            _column_pixels(x_ij, y_ij, z_ij, terms_k, camera, image_size, pixels)
            voxel = (i * nj + j) * nk
            for k in range(nk):
                if pixels[k] < 0:
                    continue
                measured = depth_flat[pixels[k]]
                # NaN fails every comparison.
                if not (measured > min_depth_m and measured <= max_depth_m and measured < infinity):
                    continue
                voxel_k = voxel + k
                z = z_ij + terms_k[2, k]
                if z < measured - margin_m and stamps[voxel_k] <= slot_base:
                    miss_shift[voxel_k] = max(miss_shift[voxel_k] + log_odds_miss, shift_floor)
                    if miss_count[voxel_k] < count_max:
                        miss_count[voxel_k] += np.uint16(1)
                    observed[voxel_k] = True
                    carved += 1
    return carved


def compile_carve_kernel() -> None:
    """Compiles (or loads from the disk cache) :func:`carve_free_voxels` for its argument types."""
    terms = np.zeros((3, 2), dtype=np.float32)
    carve_free_voxels(
        (terms, terms, terms), np.ones(4, dtype=np.float32), np.ones(2, dtype=np.int64),
        np.zeros(1, dtype=np.float32), np.ones(2, dtype=np.float32), np.float32(0.0),
        np.zeros(8, dtype=np.int32), 0, np.zeros(8, dtype=np.float32), np.float32(-0.4),
        np.float32(-5.0), np.zeros(8, dtype=np.uint16), np.zeros(8, dtype=bool),
    )
