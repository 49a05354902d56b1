"""Pinhole camera model: intrinsics, depth registration, projection, and a tiny box ray-caster.

The camera frame C follows Drake's (and OpenCV's) convention: +z forward along the optical axis,
+x right, +y down in the image. Pixel centers sit at integer coordinates ``(u, v)``, ``u`` the
column and ``v`` the row, so pixel ``(u, v)`` looks along ``((u - cx) / fx, (v - cy) / fy, 1)``.
Depth images hold the z-depth in meters (the distance along +z, not along the ray), as Drake's
``RgbdSensor`` renders it; NaN, inf, zero and values outside ``[min_depth_m, max_depth_m]`` mean
"no return".

Poses are accepted as ``pydrake.math.RigidTransform`` or as 4x4 homogeneous arrays everywhere
(see :func:`as_pose_matrix`).

The ray-caster (:func:`render_boxes`) renders oriented boxes into depth, a label image and a
probability image; it exists for tests and benchmarks of the label map, where an exact scene with
known answers is worth more than realism.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import numpy as np
from pydrake.systems.sensors import CameraInfo

_ROTATION_TOLERANCE = 1e-5


def as_pose_matrix(X, name: str = "X") -> np.ndarray:
    """Converts a pose to a validated 4x4 float64 homogeneous matrix.

    Args:
        X: A ``pydrake.math.RigidTransform`` or a 4x4 array ``[[R, p], [0, 0, 0, 1]]``.
        name: The argument's name, used in error messages (e.g. ``"X_WC"``).

    Returns:
        A new (4, 4) float64 array.

    Raises:
        ValueError: If the pose has the wrong shape, is not finite, its last row is not
            ``[0, 0, 0, 1]`` or its rotation is not orthonormal with determinant +1.
    """
    # Duck-typed so that this module does not import pydrake (the math needs only numpy).
    if hasattr(X, "GetAsMatrix4"):
        matrix = np.array(X.GetAsMatrix4(), dtype=np.float64)
    else:
        try:
            matrix = np.array(X, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(
                f"{name} must be a RigidTransform or a 4x4 array, got {X!r}"
            ) from error
    if matrix.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 pose matrix, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite, got {matrix.tolist()}")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name} last row must be [0, 0, 0, 1], got {matrix[3].tolist()}")
    R = matrix[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=_ROTATION_TOLERANCE) or np.linalg.det(R) < 0:
        raise ValueError(f"{name} rotation is not a proper rotation matrix: {R.tolist()}")
    return matrix


def invert_pose(X: np.ndarray) -> np.ndarray:
    """Returns the inverse of a 4x4 rigid pose (``X_AB`` -> ``X_BA``)."""
    R = X[:3, :3]
    inverse = np.eye(4)
    inverse[:3, :3] = R.T
    inverse[:3, 3] = -R.T @ X[:3, 3]
    return inverse


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a camera without distortion.

    Attributes:
        width: Image width in pixels (columns).
        height: Image height in pixels (rows).
        fx: Focal length along x in pixels.
        fy: Focal length along y in pixels.
        cx: Principal point column in pixels (pixel centers at integers).
        cy: Principal point row in pixels.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self):
        for field in ("width", "height"):
            value = getattr(self, field)
            if int(value) != value or value <= 0:
                raise ValueError(
                    f"CameraIntrinsics.{field} must be a positive integer, got {value}"
                )
        for field in ("fx", "fy"):
            value = getattr(self, field)
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"CameraIntrinsics.{field} must be finite and > 0, got {value}")
        for field in ("cx", "cy"):
            value = getattr(self, field)
            if not math.isfinite(value):
                raise ValueError(f"CameraIntrinsics.{field} must be finite, got {value}")

    @staticmethod
    def from_fov_y(width: int, height: int, fov_y_rad: float) -> CameraIntrinsics:
        """Intrinsics with square pixels and the principal point at the image center.

        Matches ``pydrake.systems.sensors.CameraInfo(width, height, fov_y)``.
        """
        if not (0.0 < fov_y_rad < math.pi):
            raise ValueError(f"fov_y_rad must be in (0, pi), got {fov_y_rad}")
        focal = height / (2.0 * math.tan(fov_y_rad / 2.0))
        return CameraIntrinsics(
            width=width,
            height=height,
            fx=focal,
            fy=focal,
            cx=width / 2.0 - 0.5,
            cy=height / 2.0 - 0.5,
        )

    @staticmethod
    def coerce(intrinsics) -> CameraIntrinsics:
        """Returns ``intrinsics`` as CameraIntrinsics, converting a Drake ``CameraInfo``.

        Raises:
            ValueError: naming the value when it is neither.
        """
        if isinstance(intrinsics, CameraInfo):
            return CameraIntrinsics.from_camera_info(intrinsics)
        if not isinstance(intrinsics, CameraIntrinsics):
            raise ValueError(
                f"intrinsics must be a CameraIntrinsics or CameraInfo, got {intrinsics!r}"
            )
        return intrinsics

    @staticmethod
    def from_camera_info(camera_info: CameraInfo) -> CameraIntrinsics:
        """Converts a ``pydrake.systems.sensors.CameraInfo``."""
        return CameraIntrinsics(
            width=int(camera_info.width()),
            height=int(camera_info.height()),
            fx=float(camera_info.focal_x()),
            fy=float(camera_info.focal_y()),
            cx=float(camera_info.center_x()),
            cy=float(camera_info.center_y()),
        )

    def to_camera_info(self) -> CameraInfo:
        """Returns the equivalent ``pydrake.systems.sensors.CameraInfo``."""
        return CameraInfo(
            width=self.width,
            height=self.height,
            focal_x=self.fx,
            focal_y=self.fy,
            center_x=self.cx,
            center_y=self.cy,
        )

    def matrix(self) -> np.ndarray:
        """Returns the 3x3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=8)
def pixel_rays_C(intrinsics: CameraIntrinsics) -> np.ndarray:
    """Ray directions of all pixels with unit z: a read-only (3, H*W) float32 array.

    Column ``v * W + u`` is ``((u - cx) / fx, (v - cy) / fy, 1)``, so a pixel's point in C is its
    z-depth times its ray.
    """
    u = (np.arange(intrinsics.width, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(intrinsics.height, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    rays = np.empty((3, intrinsics.height, intrinsics.width), dtype=np.float32)
    rays[0] = u[np.newaxis, :]
    rays[1] = v[:, np.newaxis]
    rays[2] = 1.0
    rays = rays.reshape(3, -1)
    rays.flags.writeable = False
    return rays


def check_depth_image(depth: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Validates a depth image's shape against the intrinsics; returns it as float32 (H, W)."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    expected = (intrinsics.height, intrinsics.width)
    if depth.shape != expected:
        raise ValueError(
            f"depth image shape {depth.shape} does not match the intrinsics {expected}"
        )
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth image must hold float meters, got dtype {depth.dtype}")
    return np.asarray(depth, dtype=np.float32)


def valid_depth_mask(
    depth: np.ndarray, min_depth_m: float = 0.0, max_depth_m: float = math.inf
) -> np.ndarray:
    """True where a depth value is a return: finite, > ``min_depth_m`` and <= ``max_depth_m``."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > max(min_depth_m, 0.0)) & (depth <= max_depth_m)


def depth_image_to_points_C(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    min_depth_m: float = 0.0,
    max_depth_m: float = math.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Back-projects the valid pixels of a depth image into the camera frame.

    Args:
        depth: (H, W) float z-depth in meters.
        intrinsics: The camera's intrinsics; H and W must match.
        min_depth_m: Returns at or below this depth are ignored (0 always is).
        max_depth_m: Returns beyond this depth are ignored.

    Returns:
        ``(points_C, pixel_indices)``: (N, 3) float32 points and the (N,) int64 flat pixel index
        ``v * W + u`` of each, in row-major pixel order.
    """
    depth = check_depth_image(depth, intrinsics)
    pixel_indices = np.flatnonzero(valid_depth_mask(depth, min_depth_m, max_depth_m))
    z = depth.reshape(-1)[pixel_indices]
    rays = pixel_rays_C(intrinsics)
    points_C = np.empty((pixel_indices.size, 3), dtype=np.float32)
    points_C[:, 0] = rays[0, pixel_indices] * z
    points_C[:, 1] = rays[1, pixel_indices] * z
    points_C[:, 2] = z
    return points_C, pixel_indices


def transform_points(X_AB, points_B: np.ndarray, name: str = "X_AB") -> np.ndarray:
    """Returns ``points_A = X_AB * points_B`` for (N, 3) points, as float32."""
    X = as_pose_matrix(X_AB, name)
    points_B = np.asarray(points_B, dtype=np.float32)
    return (points_B @ X[:3, :3].T.astype(np.float32) + X[:3, 3].astype(np.float32)).astype(
        np.float32, copy=False
    )


def depth_image_to_points_W(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_WC,
    min_depth_m: float = 0.0,
    max_depth_m: float = math.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Back-projects the valid pixels of a depth image into the world frame.

    Args:
        depth: (H, W) float z-depth in meters.
        intrinsics: The camera's intrinsics.
        X_WC: The camera pose in world.
        min_depth_m: Returns at or below this depth are ignored.
        max_depth_m: Returns beyond this depth are ignored.

    Returns:
        ``(points_W, pixel_indices)``: (N, 3) float32 and (N,) int64 flat pixel indices.
    """
    X_WC = as_pose_matrix(X_WC, "X_WC")
    points_C, pixel_indices = depth_image_to_points_C(depth, intrinsics, min_depth_m, max_depth_m)
    return transform_points(X_WC, points_C, "X_WC"), pixel_indices


@dataclasses.dataclass
class RegisteredPoints:
    """Points of one frame with the probability vector of the pixel each came from.

    Attributes:
        points_W: (N, 3) float32 positions in world.
        probabilities: (N, L) float32 class probabilities, a row per point.
        pixel_indices: (N,) int64 flat pixel index ``v * W + u`` of each point.
    """

    points_W: np.ndarray
    probabilities: np.ndarray | None
    pixel_indices: np.ndarray


def check_probability_image(
    probabilities: np.ndarray, intrinsics: CameraIntrinsics, num_labels: int | None = None
) -> np.ndarray:
    """Validates a (H, W, N) probability image; returns it as float32 (no copy when it already is).

    Raises:
        ValueError: On a wrong rank, size or class count, or a non-float dtype.
    """
    probabilities = np.asarray(probabilities)
    expected = (intrinsics.height, intrinsics.width)
    if probabilities.ndim != 3:
        raise ValueError(
            f"probability image must be (H, W, N), got shape {probabilities.shape}"
        )
    if probabilities.shape[:2] != expected:
        raise ValueError(
            f"probability image size {probabilities.shape[:2]} does not match the depth image "
            f"and intrinsics {expected}"
        )
    if num_labels is not None and probabilities.shape[2] != num_labels:
        raise ValueError(
            f"probability image has {probabilities.shape[2]} classes, expected num_labels="
            f"{num_labels}"
        )
    if not np.issubdtype(probabilities.dtype, np.floating):
        raise ValueError(f"probability image must be float, got dtype {probabilities.dtype}")
    return np.asarray(probabilities, dtype=np.float32)


def register_frame(
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_WC,
    min_depth_m: float = 0.0,
    max_depth_m: float = math.inf,
) -> RegisteredPoints:
    """Registers a depth + probability frame: each valid pixel becomes a point with its vector.

    Args:
        depth: (H, W) float z-depth in meters.
        probabilities: (H, W, N) float32 softmax output for the same pixels.
        intrinsics: The camera's intrinsics.
        X_WC: The camera pose in world.
        min_depth_m: Returns at or below this depth are ignored.
        max_depth_m: Returns beyond this depth are ignored.

    Returns:
        The frame's :class:`RegisteredPoints`.
    """
    depth = check_depth_image(depth, intrinsics)
    probabilities = check_probability_image(probabilities, intrinsics)
    points_W, pixel_indices = depth_image_to_points_W(
        depth, intrinsics, X_WC, min_depth_m, max_depth_m
    )
    rows = probabilities.reshape(-1, probabilities.shape[2])[pixel_indices]
    return RegisteredPoints(points_W=points_W, probabilities=rows, pixel_indices=pixel_indices)


def project_points_W(
    points_W: np.ndarray, intrinsics: CameraIntrinsics, X_WC
) -> tuple[np.ndarray, np.ndarray]:
    """Projects world points into the image.

    Args:
        points_W: (N, 3) positions in world.
        intrinsics: The camera's intrinsics.
        X_WC: The camera pose in world.

    Returns:
        ``(pixels_uv, depth_m)``: (N, 2) float64 continuous pixel coordinates ``(u, v)`` and the
        (N,) z-depth of each point in C. Points with z <= 0 get NaN pixel coordinates.
    """
    X_CW = invert_pose(as_pose_matrix(X_WC, "X_WC"))
    points_W = np.asarray(points_W, dtype=np.float64).reshape(-1, 3)
    points_C = points_W @ X_CW[:3, :3].T + X_CW[:3, 3]
    z = points_C[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        in_front = z > 0
        u = np.where(in_front, intrinsics.fx * points_C[:, 0] / z + intrinsics.cx, np.nan)
        v = np.where(in_front, intrinsics.fy * points_C[:, 1] / z + intrinsics.cy, np.nan)
    return np.stack([u, v], axis=1), z


def points_in_box_mask(points_W: np.ndarray, X_WBox, size_m) -> np.ndarray:
    """True for points inside an oriented box (frame at its center, closed lower faces).

    Args:
        points_W: (N, 3) positions in world.
        X_WBox: The box's pose; the box spans ``[-size/2, size/2)`` along each of its axes.
        size_m: The box's (3,) edge lengths.
    """
    X_BoxW = invert_pose(as_pose_matrix(X_WBox, "X_WBox"))
    half = 0.5 * np.asarray(size_m, dtype=np.float64)
    points_Box = np.asarray(points_W, dtype=np.float64).reshape(-1, 3) @ X_BoxW[:3, :3].T
    points_Box += X_BoxW[:3, 3]
    return np.all((points_Box >= -half) & (points_Box < half), axis=1)


@dataclasses.dataclass(frozen=True)
class SceneBox:
    """An oriented box of the synthetic scene.

    Attributes:
        X_WB: Pose of the box frame (at the box center) in world, RigidTransform or 4x4.
        size_m: Edge lengths (3,) along the box frame's axes.
        label: The class id rendered for the box (0 for background such as walls).
    """

    X_WB: object
    size_m: tuple[float, float, float]
    label: int


@dataclasses.dataclass
class RenderedFrame:
    """What :func:`render_boxes` returns.

    Attributes:
        depth: (H, W) float32 z-depth in meters; inf where a ray hits nothing.
        label_image: (H, W) int32 true class per pixel (``background_label`` where nothing is hit).
        probabilities: (H, W, N) float32 rows that sum to 1 (see :func:`render_boxes`), or
            None when not asked for.
    """

    depth: np.ndarray
    label_image: np.ndarray
    probabilities: np.ndarray | None


def label_image_to_probabilities(
    label_image: np.ndarray, num_labels: int, true_label_probability: float = 1.0
) -> np.ndarray:
    """Turns a label image into a (H, W, N) probability image.

    The true label of each pixel gets ``true_label_probability`` and the other N-1 classes share
    the rest equally, so every row sums to 1 (one-hot when the probability is 1).
    """
    if not (1.0 / num_labels <= true_label_probability <= 1.0):
        raise ValueError(
            f"true_label_probability must be in [1/num_labels, 1], got {true_label_probability}"
        )
    label_image = np.asarray(label_image)
    if label_image.size and (label_image.min() < 0 or label_image.max() >= num_labels):
        raise ValueError(
            f"label image values must be in [0, {num_labels}), got "
            f"[{label_image.min()}, {label_image.max()}]"
        )
    others = (1.0 - true_label_probability) / (num_labels - 1)
    probabilities = np.full(label_image.shape + (num_labels,), others, dtype=np.float32)
    np.put_along_axis(
        probabilities, label_image[..., np.newaxis].astype(np.int64), true_label_probability, -1
    )
    return probabilities


def render_boxes(
    boxes: Sequence[SceneBox],
    intrinsics: CameraIntrinsics,
    X_WC,
    num_labels: int = 40,
    true_label_probability: float = 1.0,
    background_label: int = 0,
    make_probabilities: bool = True,
) -> RenderedFrame:
    """Ray-casts oriented boxes: exact depth, labels and probabilities for tests and benchmarks.

    Each pixel's ray (through the pixel center) is intersected with every box by the slab
    method; the nearest hit wins.

    Args:
        boxes: The scene.
        intrinsics: The camera's intrinsics.
        X_WC: The camera pose in world.
        num_labels: N, the probability image's class count.
        true_label_probability: The probability given to each pixel's true label; the other
            classes share the rest (1.0 gives one-hot rows).
        background_label: The label of pixels that hit nothing.
        make_probabilities: False leaves ``probabilities`` None (saves the (H, W, N) image).

    Returns:
        The :class:`RenderedFrame`.

    Raises:
        ValueError: If the camera is inside a box (it would see that box from within), or a box
            has a non-positive size or a label outside ``[0, num_labels)``.
    """
    X_WC = as_pose_matrix(X_WC, "X_WC")
    rays_C = pixel_rays_C(intrinsics).astype(np.float64)
    depth = np.full(rays_C.shape[1], np.inf)
    labels = np.full(rays_C.shape[1], background_label, dtype=np.int32)
    for index, box in enumerate(boxes):
        size_m = np.asarray(box.size_m, dtype=np.float64)
        if size_m.shape != (3,) or not np.all(size_m > 0):
            raise ValueError(f"boxes[{index}].size_m must be 3 positive lengths, got {box.size_m}")
        if not (0 <= box.label < num_labels):
            raise ValueError(f"boxes[{index}].label must be in [0, {num_labels}), got {box.label}")
        X_BC = invert_pose(as_pose_matrix(box.X_WB, f"boxes[{index}].X_WB")) @ X_WC
        origin_B = X_BC[:3, 3]
        half = 0.5 * size_m
        if np.all(np.abs(origin_B) < half):
            raise ValueError(f"the camera is inside boxes[{index}] (label {box.label})")
        # With rays of unit z in C, the ray parameter t is the z-depth itself.
        directions_B = X_BC[:3, :3] @ rays_C
        safe = np.where(np.abs(directions_B) < 1e-12, 1e-12, directions_B)
        t_low = (-half[:, np.newaxis] - origin_B[:, np.newaxis]) / safe
        t_high = (half[:, np.newaxis] - origin_B[:, np.newaxis]) / safe
        t_near = np.max(np.minimum(t_low, t_high), axis=0)
        t_far = np.min(np.maximum(t_low, t_high), axis=0)
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < depth)
        depth[hit] = t_near[hit]
        labels[hit] = box.label
    label_image = labels.reshape(intrinsics.height, intrinsics.width)
    return RenderedFrame(
        depth=depth.astype(np.float32).reshape(intrinsics.height, intrinsics.width),
        label_image=label_image,
        probabilities=(
            label_image_to_probabilities(label_image, num_labels, true_label_probability)
            if make_probabilities
            else None
        ),
    )


def look_at(p_WCamera, p_WTarget, up_W=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Returns the 4x4 ``X_WC`` of a camera at ``p_WCamera`` looking at ``p_WTarget``.

    The camera's +z points at the target and its +y (image down) points away from ``up_W``.
    """
    p_WCamera = np.asarray(p_WCamera, dtype=np.float64)
    forward = np.asarray(p_WTarget, dtype=np.float64) - p_WCamera
    norm = np.linalg.norm(forward)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"look_at needs distinct finite points, got {p_WCamera} -> {p_WTarget}")
    z_axis = forward / norm
    x_axis = np.cross(z_axis, np.asarray(up_W, dtype=np.float64))
    if np.linalg.norm(x_axis) < 1e-9:
        raise ValueError(f"look_at: viewing direction {z_axis} is parallel to up {up_W}")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    X_WC = np.eye(4)
    X_WC[:3, 0] = x_axis
    X_WC[:3, 1] = y_axis
    X_WC[:3, 2] = z_axis
    X_WC[:3, 3] = p_WCamera
    return X_WC
