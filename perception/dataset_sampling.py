"""The plain, seeded draws of a rendered segmentation dataset: scenes, camera views, color jitter.

:func:`shelfpick.scenarios.dataset_generation.generate_dataset` renders a dataset from them
(``rng = default_rng([seed, scene_index])`` per scene, so each scene depends only on the seed
and its index); this module holds no Drake world.

* Contents (:func:`sample_scene_contents`): ``bins_per_scene`` distinct bins, drawn mostly from
  the robot's rows G-L (waist/chest height) and some from D-F (``robot_row_probability``), each
  holding ``items_per_bin`` distinct items drawn from the 39 (no item twice in a scene). The shelf
  stands at ``X_WShelf`` = identity, picking face toward +x, unless the world draws below
  displace it.
* Drop poses (:func:`sample_scene`): non-overlapping, a few cm above the bin floor
  (``sample_drop_poses``); the renderer drops the items to rest from there.
* Views (:func:`sample_view_X_WC`): the head camera stands ``standoff_m`` (~0.7 m) in front of the
  picking face at a random standing y; its height is a standing head height of 1.40-1.45 m
  lowered by 0/50/100/150 mm (the look-around heights); it is yawed toward the bin's center and
  pitched to look into it, with one of 3 pitch offsets 15 deg apart (-15, 0, +15) around that
  gaze, plus jitter (a few cm of position, a few deg of yaw/pitch/roll).
* Color (:func:`jitter_color`): brightness, white balance and sensor noise; with the domain
  randomization of :func:`benchmark_like_config` also hue and saturation shifts and a defocus blur.
* The world (:func:`sample_scene_world`, only where the config asks for it): the shelf displaced
  from its nominal pose as the pick benchmark's scenes displace it, the color rendered at the
  stored size without supersampling (as the pick's 320x240 head camera renders it: aliased edges),
  and the pick's own lighting (the renderer's default headlight) instead of random lights.

The defaults draw none of the world's randomness and none of the extra color jitter, so a dataset
of an earlier seed renders bit for bit as before.

Images are stored at 320x240 (fov_y 45 deg, fov_x ~58 deg: an Xtion-like head camera; at 640x480
the same fov has twice the focal length), which keeps CPU training feasible. The segmenter runs a
640x480 frame at this scale (see :mod:`shelfpick.perception.segmenter`).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.catalog import item_names
from shelfpick.models.scene import sample_drop_poses
from shelfpick.models.shelf import BinBox, bin_inner_box_W

ROBOT_ROWS = ("G", "H", "I", "J", "K", "L")
UPPER_ROWS = ("D", "E", "F")
LOOK_AROUND_LOWERINGS_M = (0.0, 0.05, 0.10, 0.15)
PITCH_OFFSETS_DEG = (-15.0, 0.0, 15.0)
# Share of views that look into a robot-row bin when the scene has one.
ROBOT_ROW_VIEW_PROBABILITY = 0.8


@dataclasses.dataclass
class GenerationConfig:
    """Everything a generated dataset depends on (recorded in ``meta.json``).

    Attributes:
        num_images: Number of images (the last scene may have fewer views).
        seed: Generation seed.
        views_per_scene: Camera views rendered per settled scene.
        width, height: Stored image size in pixels.
        fov_y_deg: Vertical field of view.
        supersample: Color is rendered this many times larger and area-downsampled.
        bins_per_scene: (min, max) number of filled bins.
        items_per_bin: (min, max) items per filled bin.
        robot_row_probability: Probability that a filled bin is in rows G-L (else D-F).
        settle_time_s: Simulated time for the items to come to rest.
        time_step_s: Discrete plant step.
        standoff_m: Camera distance in front of the picking face.
        head_height_m: (min, max) standing camera height above the floor.
        standing_y_m: (min, max) of the camera's y (the robot's standing point across the shelf).
        position_jitter_m: Uniform jitter of the camera position per axis.
        angle_jitter_deg: Uniform jitter of yaw, pitch and roll.
        shelf_offset_m: The shelf is displaced uniformly within +- this in world x and y.
        shelf_yaw_deg: ...and turned uniformly within +- this about world z.
        native_color_probability: Share of scenes whose color is rendered at the stored size
            (no supersampling), as the pick's camera renders it.
        pick_lighting_probability: Share of scenes lit as the pick's world is (the renderer's
            default light, no random lights).
        hue_jitter_deg: Each image's hue is shifted uniformly within +- this.
        saturation_jitter: ...and its saturation scaled by a factor within 1 +- this.
        max_blur_sigma_px: Each image is blurred by a Gaussian of sigma uniform in [0, this]
            (defocus and motion a real camera adds; 0: none).
    """

    num_images: int = 100
    seed: int = 0
    views_per_scene: int = 8
    width: int = 320
    height: int = 240
    fov_y_deg: float = 45.0
    supersample: int = 2
    bins_per_scene: tuple[int, int] = (3, 5)
    items_per_bin: tuple[int, int] = (1, 8)
    robot_row_probability: float = 0.8
    settle_time_s: float = 0.6
    time_step_s: float = 2e-3
    standoff_m: float = 0.7
    head_height_m: tuple[float, float] = (1.40, 1.45)
    standing_y_m: tuple[float, float] = (-0.30, 0.30)
    position_jitter_m: float = 0.03
    angle_jitter_deg: float = 3.0
    shelf_offset_m: float = 0.0
    shelf_yaw_deg: float = 0.0
    native_color_probability: float = 0.0
    pick_lighting_probability: float = 0.0
    hue_jitter_deg: float = 0.0
    saturation_jitter: float = 0.0
    max_blur_sigma_px: float = 0.0

    def validate(self) -> None:
        """Raises ValueError naming the first bad field."""
        for name in ("num_images", "views_per_scene", "width", "height", "supersample"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.fov_y_deg < 180:
            raise ValueError(f"fov_y_deg must be in (0, 180), got {self.fov_y_deg}")
        low, high = self.items_per_bin
        if not 1 <= low <= high:
            raise ValueError(f"items_per_bin must be 1 <= min <= max, got {self.items_per_bin}")
        low, high = self.bins_per_scene
        if not 1 <= low <= high <= len(ROBOT_ROWS) + len(UPPER_ROWS):
            raise ValueError(f"bins_per_scene must be 1 <= min <= max <= 9, got "
                             f"{self.bins_per_scene}")
        if self.settle_time_s < 0 or self.time_step_s <= 0:
            raise ValueError(f"settle_time_s must be >= 0 and time_step_s > 0, got "
                             f"{self.settle_time_s}, {self.time_step_s}")
        for name in ("shelf_offset_m", "shelf_yaw_deg", "hue_jitter_deg", "max_blur_sigma_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        for name in ("native_color_probability", "pick_lighting_probability",
                     "robot_row_probability", "saturation_jitter"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 <= value <= 1):
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")

    def intrinsics(self) -> dict:
        """Returns fx, fy, cx, cy of the stored images (Drake's CameraInfo convention)."""
        fy = 0.5 * self.height / math.tan(0.5 * math.radians(self.fov_y_deg))
        return {"fx": fy, "fy": fy, "cx": self.width / 2 - 0.5, "cy": self.height / 2 - 0.5}


def benchmark_like_config(num_images: int, seed: int, **overrides) -> GenerationConfig:
    """The generation settings of scenes drawn the way the pick benchmark draws them, with the
    domain randomization a real camera would need.

    Every bin of rows D to L equally likely (``shelfpick scenes --bins bin_D ... bin_L``), 1 to 7
    items a bin (a target and up to 6 clutter), the shelf displaced by up to 5 cm and 5 degrees
    (``scenarios/scene_generator.py``), half the scenes' color rendered natively at the stored
    size as the pick's 320x240 camera renders it, a third lit as the pick's world, plus hue,
    saturation and blur jitter.

    Args:
        num_images: Number of images.
        seed: Generation seed.
        **overrides: Any other :class:`GenerationConfig` field.
    """
    settings = dict(
        num_images=num_images, seed=seed, items_per_bin=(1, 7),
        robot_row_probability=len(ROBOT_ROWS) / (len(ROBOT_ROWS) + len(UPPER_ROWS)),
        shelf_offset_m=0.05, shelf_yaw_deg=5.0, native_color_probability=0.5,
        pick_lighting_probability=1.0 / 3.0, hue_jitter_deg=6.0, saturation_jitter=0.2,
        max_blur_sigma_px=1.0,
    )
    settings.update(overrides)
    return GenerationConfig(**settings)


@dataclasses.dataclass(frozen=True)
class SceneWorld:
    """The world draws of one scene (:func:`sample_scene_world`).

    Attributes:
        X_WShelf: The shelf's pose.
        native_color: Color rendered at the stored size (no supersampling).
        pick_lighting: Lit by the renderer's default light, as the pick's world is.
    """

    X_WShelf: RigidTransform
    native_color: bool
    pick_lighting: bool

    def record(self) -> dict:
        """A JSON-ready dict."""
        return {"X_WShelf": self.X_WShelf.GetAsMatrix4().tolist(),
                "native_color": self.native_color, "pick_lighting": self.pick_lighting}


def sample_scene_world(rng: np.random.Generator, config: GenerationConfig) -> SceneWorld:
    """Draws the shelf's pose, the color's render size and the lighting of one scene; draws
    nothing for what the config leaves off (then earlier seeds render as before)."""
    X_WShelf = RigidTransform()
    if config.shelf_offset_m > 0 or config.shelf_yaw_deg > 0:
        x, y = rng.uniform(-config.shelf_offset_m, config.shelf_offset_m, size=2)
        yaw = math.radians(float(rng.uniform(-config.shelf_yaw_deg, config.shelf_yaw_deg)))
        X_WShelf = RigidTransform(RotationMatrix.MakeZRotation(yaw), [float(x), float(y), 0.0])
    native = bool(config.native_color_probability > 0
                  and rng.random() < config.native_color_probability)
    pick_lighting = bool(config.pick_lighting_probability > 0
                         and rng.random() < config.pick_lighting_probability)
    return SceneWorld(X_WShelf=X_WShelf, native_color=native, pick_lighting=pick_lighting)


def look_at_X_WC(p_WC: np.ndarray, p_WTarget: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """Returns the 4x4 pose of a camera optical frame at ``p_WC`` looking at ``p_WTarget``.

    Drake/OpenCV camera convention: +z along the gaze, +x right in the image, +y down, with the
    image upright w.r.t. world +z (then rolled by ``roll_rad`` about the gaze).
    """
    z_C = np.asarray(p_WTarget, float) - np.asarray(p_WC, float)
    norm = np.linalg.norm(z_C)
    if norm < 1e-9:
        raise ValueError("camera position and target coincide")
    z_C /= norm
    x_C = np.cross(z_C, [0.0, 0.0, 1.0])
    if np.linalg.norm(x_C) < 1e-6:
        raise ValueError("gaze is vertical; the image up direction is undefined")
    x_C /= np.linalg.norm(x_C)
    y_C = np.cross(z_C, x_C)
    cos_r, sin_r = math.cos(roll_rad), math.sin(roll_rad)
    x_rolled = cos_r * x_C + sin_r * y_C
    y_rolled = -sin_r * x_C + cos_r * y_C
    X_WC = np.eye(4)
    X_WC[:3, 0], X_WC[:3, 1], X_WC[:3, 2], X_WC[:3, 3] = x_rolled, y_rolled, z_C, p_WC
    return X_WC


def pitch_about_camera_x(X_WC: np.ndarray, pitch_rad: float, yaw_rad: float = 0.0) -> np.ndarray:
    """Returns X_WC tilted by ``pitch_rad`` (positive looks down) and panned by ``yaw_rad`` (about
    world z, positive turns left)."""
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    # Rotation about the camera's +x: positive turns +z toward +y, i.e. the gaze goes down.
    R_CC2 = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    R_yaw_W = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    out = X_WC.copy()
    out[:3, :3] = R_yaw_W @ X_WC[:3, :3] @ R_CC2
    return out


def sample_scene_contents(rng: np.random.Generator, config: GenerationConfig) -> dict[str, list]:
    """Returns ``{bin_name: [item names]}`` for one scene (no item twice)."""
    num_bins = int(rng.integers(config.bins_per_scene[0], config.bins_per_scene[1] + 1))
    robot_bins = [f"bin_{r}" for r in ROBOT_ROWS]
    upper_bins = [f"bin_{r}" for r in UPPER_ROWS]
    chosen: list[str] = []
    while len(chosen) < num_bins:
        pool = robot_bins if rng.random() < config.robot_row_probability else upper_bins
        pool = [b for b in pool if b not in chosen] or [
            b for b in robot_bins + upper_bins if b not in chosen]
        chosen.append(pool[int(rng.integers(len(pool)))])
    names = list(item_names())
    order = [names[i] for i in rng.permutation(len(names))]
    contents: dict[str, list] = {}
    for bin_name in sorted(chosen):
        count = int(rng.integers(config.items_per_bin[0], config.items_per_bin[1] + 1))
        count = min(count, len(order))
        contents[bin_name] = [order.pop() for _ in range(count)]
    return {k: v for k, v in contents.items() if v}


def sample_scene(rng: np.random.Generator, config: GenerationConfig
                 ) -> tuple[dict[str, list], dict[str, list]]:
    """Returns the scene's ``{bin: [item names]}`` and ``{bin: [initial X_WItem]}``.

    A bin too full for ``sample_drop_poses`` loses its last item until the rest fit.
    """
    contents = sample_scene_contents(rng, config)
    poses: dict[str, list] = {}
    for bin_name in list(contents):
        names = contents[bin_name]
        box = bin_inner_box_W(bin_name, RigidTransform())
        while True:
            try:
                poses[bin_name] = sample_drop_poses(rng, box, names)
                break
            except ValueError:
                if len(names) == 1:
                    raise
                names = names[:-1]
        contents[bin_name] = names
    return contents, poses


def sample_view_X_WC(rng: np.random.Generator, config: GenerationConfig, bin_box_W: BinBox,
                     face_x_W: float) -> tuple[np.ndarray, dict]:
    """Returns a random head-camera pose looking into ``bin_box_W`` and how it was drawn."""
    X_WBin = bin_box_W.X_ShelfBin.GetAsMatrix4()
    size = np.asarray(bin_box_W.size_m, float)
    p_WBinCenter = X_WBin[:3, 3]
    lowering = float(LOOK_AROUND_LOWERINGS_M[int(rng.integers(len(LOOK_AROUND_LOWERINGS_M)))])
    pitch_offset = float(PITCH_OFFSETS_DEG[int(rng.integers(len(PITCH_OFFSETS_DEG)))])
    jitter = config.position_jitter_m
    head_height = float(rng.uniform(*config.head_height_m))
    p_WC = np.array([
        face_x_W + config.standoff_m + rng.uniform(-jitter, jitter),
        rng.uniform(*config.standing_y_m),
        head_height - lowering + rng.uniform(-jitter, jitter) / 3,
    ])
    # Gaze at the bin's lower middle (items lie on the floor), a little jittered inside the bin.
    p_WGaze = p_WBinCenter + X_WBin[:3, :3] @ np.array([
        rng.uniform(-0.15, 0.15) * size[0], rng.uniform(-0.2, 0.2) * size[1],
        rng.uniform(-0.25, 0.05) * size[2]])
    angle_jitter = math.radians(config.angle_jitter_deg)
    X_WC = look_at_X_WC(p_WC, p_WGaze, roll_rad=rng.uniform(-angle_jitter, angle_jitter) / 2)
    X_WC = pitch_about_camera_x(
        X_WC, math.radians(pitch_offset) + rng.uniform(-angle_jitter, angle_jitter),
        yaw_rad=rng.uniform(-angle_jitter, angle_jitter))
    return X_WC, {"lowering_m": lowering, "pitch_offset_deg": pitch_offset,
                  "head_height_m": head_height}


def sample_view_bin(rng: np.random.Generator, contents: dict[str, list]) -> str:
    """Returns the filled bin a view looks into, mostly one of the robot's rows G-L."""
    filled_bins = sorted(contents)
    robot_bins = [b for b in filled_bins if b[-1] in ROBOT_ROWS]
    pool = robot_bins if robot_bins and rng.random() < ROBOT_ROW_VIEW_PROBABILITY else filled_bins
    return pool[int(rng.integers(len(pool)))]


def picking_face_x_W(X_WShelf: RigidTransform) -> float:
    """World x of the shelf's picking face: the front plane of the bins' inner boxes."""
    box = bin_inner_box_W("bin_H", X_WShelf)
    X_WBin = box.X_ShelfBin.GetAsMatrix4()
    # The inner box's x extent is the bin depth; its +x face is the front opening.
    return float(X_WBin[0, 3] + 0.5 * np.asarray(box.size_m)[0])


def jitter_color(rgb: np.ndarray, rng: np.random.Generator,
                 config: GenerationConfig | None = None) -> np.ndarray:
    """Returns ``rgb`` with random brightness, white balance and Gaussian sensor noise; with
    ``config``'s hue, saturation and blur jitter too (each drawn only when it is on)."""
    image = rgb.astype(np.float32)
    gains = rng.uniform(0.85, 1.15) * rng.uniform(0.95, 1.05, size=3)
    image = image * gains.astype(np.float32)
    if config is not None and (config.hue_jitter_deg > 0 or config.saturation_jitter > 0):
        image = _shift_hue_saturation(image, rng, config)
    if config is not None and config.max_blur_sigma_px > 0:
        sigma = float(rng.uniform(0.0, config.max_blur_sigma_px))
        if sigma > 0.05:
            image = cv2.GaussianBlur(image, (0, 0), sigmaX=sigma)
    noise_sigma = rng.uniform(0.0, 3.0)
    image += rng.normal(0.0, noise_sigma, size=image.shape).astype(np.float32)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def _shift_hue_saturation(image: np.ndarray, rng: np.random.Generator,
                          config: GenerationConfig) -> np.ndarray:
    """The float RGB image (0..255 scale) with its hue turned and its saturation scaled."""
    hue_shift = float(rng.uniform(-config.hue_jitter_deg, config.hue_jitter_deg))
    saturation = float(rng.uniform(1 - config.saturation_jitter, 1 + config.saturation_jitter))
    # OpenCV's float HSV: hue in degrees [0, 360), saturation and value in [0, 1].
    hsv = cv2.cvtColor(np.clip(image, 0, 255) / 255.0, cv2.COLOR_RGB2HSV)
    hsv[..., 0] = np.mod(hsv[..., 0] + hue_shift, 360.0)
    hsv[..., 1] = np.clip(hsv[..., 1] * saturation, 0.0, 1.0)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB) * 255.0


__all__ = [
    "GenerationConfig",
    "SceneWorld",
    "benchmark_like_config",
    "LOOK_AROUND_LOWERINGS_M",
    "PITCH_OFFSETS_DEG",
    "ROBOT_ROWS",
    "UPPER_ROWS",
    "jitter_color",
    "look_at_X_WC",
    "picking_face_x_W",
    "pitch_about_camera_x",
    "sample_scene",
    "sample_scene_contents",
    "sample_scene_world",
    "sample_view_X_WC",
    "sample_view_bin",
]
