"""The camera source: its config and the one factory that adds it (sim sensor, LCM driver, replay).

As manipulation's ``MakeHardwareStation(..., hardware=)`` swaps the simulated station for the
drivers behind the same ports, :func:`add_camera_source` adds the source that
:class:`CameraSourceConfig` ``.kind`` names and returns the same ports for all three
(:class:`~shelfpick.systems.perception_diagram.CameraSourcePorts`: ``color_image``
ImageRgba8U, ``depth_image`` ImageDepth32F in meters, ``X_WC``, ``V_WC``), so perception and the
controller are wired once for every command:

* ``sim``: the station's ``RgbdSensor``; ``V_WC`` from the station plant's state;
* ``lcm``: Drake's hardware convention, an ``LcmInterfaceSystem`` pumping a ``DrakeLcm``, with
  ``LcmSubscriberSystem``\\ s holding the latest ``lcmt_image_array`` and joint state
  (``lcm_camera_driver``, ``lcm_robot_state``), ``X_WC`` and ``V_WC`` rebuilt by
  :class:`~shelfpick.systems.camera_kinematics.CameraKinematics`;
* ``replay``: the ``lcm`` source on an in-process ``memq://`` bus fed by
  :class:`~shelfpick.systems.lcm_log.LcmLogPlayer`.
"""

# No ``from __future__ import annotations``: yaml_load_typed reads CameraSourceConfig's
# annotations at run time.

import dataclasses
from typing import TYPE_CHECKING

from pydrake.lcm import DrakeLcm
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.sensors import CameraConfig

from shelfpick.models.humanoid import CAMERA_FRAME
from shelfpick.models.scene_config import RobotStance
from shelfpick.systems.camera_kinematics import CameraKinematics
from shelfpick.systems.lcm_camera_driver import LcmImageArrayDecoder, add_lcm_image_ports
from shelfpick.systems.lcm_log import LcmLogPlayer
from shelfpick.systems.lcm_robot_state import (
    LcmRobotStateReceiver,
    add_lcm_robot_state,
    make_humanoid_kinematics_plant,
)
from shelfpick.systems.perception_diagram import CameraSourcePorts

if TYPE_CHECKING:
    from shelfpick.systems.station import Station

CAMERA_SOURCE_KINDS = ("sim", "lcm", "replay")
LCM_URL_SCHEMES = ("udpm", "memq", "file", "tcpq")


@dataclasses.dataclass
class CameraSourceConfig:
    """Where the head camera's frames come from (``docs/real_camera.md``).

    Attributes:
        kind: ``sim`` (the simulated RgbdSensor), ``lcm`` (a driver's ``lcmt_image_array`` on an
            LCM bus, with the humanoid's joint state) or ``replay`` (a recorded LCM log).
        lcm_url: The bus of ``lcm`` (e.g. ``udpm://239.255.76.67:7667?ttl=0``; ``memq://``).
        log_file: The log of ``replay`` (``shelfpick run --record-lcm`` writes one).
        image_channel: ``lcmt_image_array``: one color and one depth image.
        state_channel: ``lcmt_drake_signal``: the humanoid's joint positions by joint name.
        velocity_channel: ``lcmt_drake_signal``: its joint velocities by joint name.
        rendered_images: The images were rendered by Drake's VTK (a sim recording): their
            principal point carries the renderer's half-pixel shift. False for a real camera,
            whose calibrated intrinsics are the ``camera`` block's.
        sensor_timing_model: Apply the simulated sensor's RGB/depth timing model to the frames
            (as the ``sim`` source does; a sim recording holds the renderer's synchronized
            frames). False for a real driver, whose frames have real timing.
    """

    kind: str = "sim"
    lcm_url: str = "memq://"
    log_file: str = ""
    image_channel: str = "HEAD_CAMERA_IMAGES"
    state_channel: str = "HUMANOID_STATE"
    velocity_channel: str = "HUMANOID_VELOCITY"
    rendered_images: bool = True
    sensor_timing_model: bool = True

    def validate(self, prefix: str = "camera_source") -> None:
        """Raises ValueError naming the first bad field (``{prefix}.field``) and its value."""
        if self.kind not in CAMERA_SOURCE_KINDS:
            raise ValueError(
                f"{prefix}.kind must be one of {', '.join(CAMERA_SOURCE_KINDS)}, got "
                f"{self.kind!r}"
            )
        scheme = self.lcm_url.split("://")[0] if "://" in self.lcm_url else ""
        if self.kind == "lcm" and scheme not in LCM_URL_SCHEMES:
            raise ValueError(
                f"{prefix}.lcm_url must be an LCM URL (udpm://, memq://, file://, tcpq://), got "
                f"{self.lcm_url!r}"
            )
        if self.kind == "replay" and not self.log_file:
            raise ValueError(
                f"{prefix}.log_file must name the LCM log for kind 'replay', got "
                f"{self.log_file!r}"
            )
        channels = self.channels()
        for field, channel in channels.items():
            if not isinstance(channel, str) or not channel:
                raise ValueError(f"{prefix}.{field} must be a non-empty string, got {channel!r}")
        seen: dict[str, str] = {}
        for field, channel in channels.items():
            if channel in seen:
                raise ValueError(
                    f"{prefix}.{field} must differ from {prefix}.{seen[channel]}, got "
                    f"{channel!r} for both"
                )
            seen[channel] = field

    def channels(self) -> dict[str, str]:
        """``{"image_channel": ..., "state_channel": ..., "velocity_channel": ...}``."""
        return {
            "image_channel": self.image_channel,
            "state_channel": self.state_channel,
            "velocity_channel": self.velocity_channel,
        }


@dataclasses.dataclass
class CameraSource:
    """What :func:`add_camera_source` added.

    Attributes:
        kind: The config's kind.
        ports: The source's ports (the same names for every kind).
        kinematics: The :class:`CameraKinematics` giving ``V_WC`` (and ``X_WC`` but for ``sim``
            and ``lcm`` with a station, whose ``X_WC`` is the sensor's own).
        kinematics_plant: The plant ``kinematics`` computes with (the station's, or a plant of
            the humanoid alone).
        lcm: The bus of ``lcm`` and ``replay`` (None for ``sim``).
        decoder: The image decoder of ``lcm`` and ``replay`` (None for ``sim``).
        state_receiver: The joint-state receiver when the robot state comes over LCM.
        player: The log player of ``replay``: call ``player.publish_through(t)`` before
            ``simulator.AdvanceTo(t)`` at each camera tick (``lcm_log`` says why).
    """

    kind: str
    ports: CameraSourcePorts
    kinematics: CameraKinematics
    kinematics_plant: MultibodyPlant
    lcm: DrakeLcm | None = None
    decoder: LcmImageArrayDecoder | None = None
    state_receiver: LcmRobotStateReceiver | None = None
    player: LcmLogPlayer | None = None

    @property
    def message_stats(self) -> OutputPort | None:
        """The decoder's ``message_stats`` port (CameraMessageStats), None for ``sim``."""
        return None if self.decoder is None else self.decoder.GetOutputPort("message_stats")

    @property
    def robot_state_stats(self) -> OutputPort | None:
        """The receiver's ``robot_state_stats`` port (RobotStateStats), when there is one."""
        if self.state_receiver is None:
            return None
        return self.state_receiver.GetOutputPort("robot_state_stats")


def add_camera_source(
    builder: DiagramBuilder,
    config: CameraSourceConfig,
    camera: CameraConfig,
    *,
    station: "Station | None" = None,
    lcm: DrakeLcm | None = None,
    robot: RobotStance | None = None,
    with_label_image: bool = False,
    prefix: str = "camera_source",
) -> CameraSource:
    """Adds the camera source ``config.kind`` names and returns its ports.

    Every kind returns ``ports.color_image`` (ImageRgba8U), ``ports.depth_image``
    (ImageDepth32F, m), ``ports.X_WC`` (RigidTransform) and ``ports.V_WC`` (6-vector
    ``[w; v]``), each an output port of that name; ``ports.label_image`` (the station's
    ``catalog_label_image``) only for ``sim`` with ``with_label_image``; ``ports.plant_state``
    is None (``V_WC`` is already there).

    * ``sim``: ``station`` (already added to ``builder``) gives ``color_image``,
      ``depth_image`` and ``X_WC`` (its ``RgbdSensor``'s); a :class:`CameraKinematics` named
      ``camera_kinematics`` computes ``V_WC`` from its ``plant_state``.
    * ``lcm``: images from ``config.image_channel`` on ``lcm`` (default
      ``DrakeLcm(config.lcm_url)``), through an ``LcmInterfaceSystem`` (``lcm_interface``), a
      subscriber and an ``LcmImageArrayDecoder`` (``lcm_image_decoder``). With a ``station``
      (a pick: a simulated robot) ``X_WC`` and ``V_WC`` are the ``sim`` source's; without, the
      joint state on ``config.state_channel`` / ``velocity_channel`` drives a
      :class:`CameraKinematics` of a humanoid-only plant standing at ``robot``, with the
      sensor offset ``camera.X_PB``.
    * ``replay``: the ``lcm`` source without a station on ``lcm`` (default a new
      ``DrakeLcm("memq://")``: nothing leaves the process), fed by ``player``, an
      :class:`LcmLogPlayer` of ``config.log_file``.

    Args:
        builder: The builder.
        config: The source.
        camera: The head camera's config (``width``, ``height``, ``X_PB``), the one the station
            was built with.
        station: The station (``.diagram`` in ``builder``, ``.plant``, ``.humanoid``); needed
            for ``sim``, optional for ``lcm``, refused for ``replay``.
        lcm: The bus for ``lcm`` and ``replay``.
        robot: Where the humanoid stands: the base joints' values when the driver does not
            publish them (None: at the world origin, facing +x).
        with_label_image: Also return the renderer's catalog labels (``sim`` only; ground truth
            for measurement and the oracle segmenter).
        prefix: The config's name in error messages.

    Returns:
        The ports and the systems added (:class:`CameraSource`).

    Raises:
        ValueError: a bad config, or a source the arguments cannot build (naming which).
        FileNotFoundError: ``replay`` of a missing log file.
    """
    _check_arguments(builder, config, station, with_label_image, prefix)
    if config.kind == "sim":
        return _add_sim_source(builder, camera, station, with_label_image)
    if config.kind == "replay":
        lcm = lcm if lcm is not None else DrakeLcm("memq://")
        player = LcmLogPlayer(config.log_file, lcm, config)
        source = _add_lcm_source(builder, config, camera, lcm, None, robot)
        return dataclasses.replace(source, kind="replay", player=player)
    lcm = lcm if lcm is not None else DrakeLcm(config.lcm_url)
    return _add_lcm_source(builder, config, camera, lcm, station, robot)


def _check_arguments(builder: DiagramBuilder, config: CameraSourceConfig,
                     station: "Station | None", with_label_image: bool, prefix: str) -> None:
    config.validate(prefix)
    if with_label_image and config.kind != "sim":
        raise ValueError(
            f"label_image is the simulated camera's ground truth: {prefix}.kind must be 'sim' "
            f"for it, got {config.kind!r}"
        )
    if station is not None and station.diagram not in builder.GetSystems():
        raise ValueError("add_camera_source: add station.diagram to the builder first")
    if config.kind == "sim" and station is None:
        raise ValueError(f"{prefix}.kind 'sim' needs the station (station=...)")
    if config.kind == "replay" and station is not None:
        raise ValueError(
            f"{prefix}.kind 'replay' is for `shelfpick perceive --lcm-log` (the log's "
            "recorded robot state), not a simulated station: use 'sim' or 'lcm'"
        )


def _add_station_kinematics(builder: DiagramBuilder, camera: CameraConfig,
                            station: "Station") -> CameraKinematics:
    plant = station.plant
    # The whole station plant's state and its camera frame: the sim pick's V_WC as before.
    kinematics = builder.AddNamedSystem(
        "camera_kinematics",
        CameraKinematics(plant, plant.GetFrameByName(CAMERA_FRAME, station.humanoid),
                         X_CameraSensor=camera.X_PB.GetDeterministicValue()),
    )
    builder.Connect(station.diagram.GetOutputPort("plant_state"), kinematics.get_input_port())
    return kinematics


def _add_sim_source(builder: DiagramBuilder, camera: CameraConfig, station: "Station",
                    with_label_image: bool) -> CameraSource:
    kinematics = _add_station_kinematics(builder, camera, station)
    port = station.diagram.GetOutputPort
    ports = CameraSourcePorts(
        color_image=port("color_image"),
        depth_image=port("depth_image"),
        X_WC=port("X_WC"),
        V_WC=kinematics.GetOutputPort("V_WC"),
        label_image=port("catalog_label_image") if with_label_image else None,
    )
    return CameraSource("sim", ports, kinematics, station.plant)


def _add_lcm_source(
    builder: DiagramBuilder,
    config: CameraSourceConfig,
    camera: CameraConfig,
    lcm: DrakeLcm,
    station: "Station | None",
    robot: RobotStance | None,
) -> CameraSource:
    decoder = add_lcm_image_ports(builder, lcm, config.image_channel, camera.width, camera.height)
    receiver = None
    if station is not None:
        # A simulated robot with a driver's images: the pose is the simulated sensor's.
        kinematics = _add_station_kinematics(builder, camera, station)
        plant = station.plant
        X_WC = station.diagram.GetOutputPort("X_WC")
    else:
        stance = robot.base_xy_yaw() if robot is not None else (0.0, 0.0, 0.0)
        plant, humanoid = make_humanoid_kinematics_plant(stance)
        kinematics = builder.AddNamedSystem(
            "camera_kinematics",
            CameraKinematics(plant, plant.GetFrameByName(CAMERA_FRAME, humanoid), humanoid,
                             camera.X_PB.GetDeterministicValue()),
        )
        receiver = add_lcm_robot_state(builder, lcm, config, plant, humanoid)
        builder.Connect(receiver.GetOutputPort("humanoid_state"), kinematics.get_input_port())
        X_WC = kinematics.GetOutputPort("X_WC")
    ports = CameraSourcePorts(
        color_image=decoder.GetOutputPort("color_image"),
        depth_image=decoder.GetOutputPort("depth_image"),
        X_WC=X_WC,
        V_WC=kinematics.GetOutputPort("V_WC"),
    )
    return CameraSource("lcm", ports, kinematics, plant, lcm=lcm, decoder=decoder,
                        state_receiver=receiver)


__all__ = [
    "CAMERA_SOURCE_KINDS",
    "LCM_URL_SCHEMES",
    "CameraSource",
    "CameraSourceConfig",
    "add_camera_source",
]
