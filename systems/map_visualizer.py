"""MapVisualizer: draws the label occupancy map in Meshcat, live and in the saved recording.

Ports: ``map`` (the ``LabelOccupancyMap`` or None), ``last_frame_points_W`` ((M, 3) float32) and
``map_revision`` (1-vector) from :class:`shelfpick.systems.label_map_fusion.LabelMapFusion`;
``target_points_W`` ((N, 3) float32) and ``centroid_W`` (3-vector, NaN when empty) from
:class:`shelfpick.systems.target_segment.TargetSegmentSystem`, the segment the controller reaches
to.

What is drawn, under ``prefix`` (default ``/perception``):

* ``{prefix}/map/revision_{k}/target``: the target's segment (its occupied shell and the solid
  under it);
* ``{prefix}/map/revision_{k}/others``: every other label's occupied voxels, catalog colors;
* ``{prefix}/map/revision_{k}/last_frame``: the points of the frame that made revision k;
* ``{prefix}/centroid``: a sphere at the segment's centroid.

Recording. Meshcat's animations record ``SetTransform`` and ``SetProperty`` but not ``SetObject``
(the Meshcat documentation of ``StartRecording`` says so: objects are always sent immediately and
never animated). So every map revision gets its own path, all revisions stay in the scene tree
(``StaticHtml()`` saves the tree as it is at the end), and only their ``visible`` property is
animated: revision k is hidden at t = 0, shown from the time it was drawn and hidden again when
revision k + 1 appears; the centroid's ``SetTransform`` is recorded too. Without a recording only
the newest revision is visible (older ones stay, hidden).

A periodic publish event (``publish_period_s``) checks the map revision and draws only when it
changed (``ForcedPublish`` too, to flush the newest map before saving); like Drake's
``MeshcatVisualizer`` it keeps what it has sent to Meshcat as member data
(a visualizer's side effect, not simulation state).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import Context, LeafSystem

from shelfpick.models.catalog import label_palette_rgb
from shelfpick.perception.label_map import NO_LABEL
from shelfpick.stage_timer import stage

_LAST_FRAME_RGB = (40, 200, 220)
_TARGET_RGB = (255, 60, 20)
_MAX_LAST_FRAME_POINTS = 5000


def _point_cloud(positions_W: np.ndarray, colors_rgb: np.ndarray) -> PointCloud:
    """A PointCloud of (N, 3) positions and (N, 3) uint8 colors."""
    cloud = PointCloud(len(positions_W), Fields(BaseField.kXYZs | BaseField.kRGBs))
    if len(positions_W):
        cloud.mutable_xyzs()[:] = np.asarray(positions_W, dtype=np.float32).T
        cloud.mutable_rgbs()[:] = np.asarray(colors_rgb, dtype=np.uint8).T
    return cloud


class MapVisualizer(LeafSystem):
    """Publishes the fused map to Meshcat whenever its revision changes.

    Args:
        meshcat: The Meshcat to draw into.
        target_label: The target's label (its voxels are drawn from ``target_points_W``).
        prefix: Meshcat path prefix.
        publish_period_s: How often the revision is checked.
        voxel_point_size_m: Point size of the voxel clouds (about the voxel size).
    """

    def __init__(
        self,
        meshcat: Meshcat,
        target_label: int,
        prefix: str = "/perception",
        publish_period_s: float = 1.0 / 10.0,
        voxel_point_size_m: float = 0.005,
    ):
        super().__init__()
        if not (np.isfinite(publish_period_s) and publish_period_s > 0):
            raise ValueError(f"publish_period_s must be > 0, got {publish_period_s}")
        if not (np.isfinite(voxel_point_size_m) and voxel_point_size_m > 0):
            raise ValueError(f"voxel_point_size_m must be > 0, got {voxel_point_size_m}")
        self._meshcat = meshcat
        self._target_label = int(target_label)
        self._prefix = prefix.rstrip("/")
        self._point_size_m = float(voxel_point_size_m)
        self._map_port = self.DeclareAbstractInputPort("map", Value[object](None))
        self._target_points_port = self.DeclareAbstractInputPort(
            "target_points_W", Value[object](np.zeros((0, 3), np.float32))
        )
        self._centroid_port = self.DeclareVectorInputPort("centroid_W", 3)
        self._frame_points_port = self.DeclareAbstractInputPort(
            "last_frame_points_W", Value[object](np.zeros((0, 3), np.float32))
        )
        self._revision_port = self.DeclareVectorInputPort("map_revision", 1)
        self.DeclarePeriodicPublishEvent(publish_period_s, 0.0, self._publish)
        # ForcedPublish (e.g. at the end of a run, before StaticHtml) draws the newest map.
        self.DeclareForcedPublishEvent(self._publish)
        self.DeclareInitializationPublishEvent(self._initialize)
        self._drawn_revision = 0
        self._drawn_paths: list[str] = []

    @property
    def drawn_revision(self) -> int:
        """The map revision last sent to Meshcat."""
        return self._drawn_revision

    def revision_path(self, revision: int) -> str:
        """The Meshcat path of map revision ``revision``."""
        return f"{self._prefix}/map/revision_{revision}"

    @property
    def centroid_path(self) -> str:
        return f"{self._prefix}/centroid"

    def _initialize(self, context: Context) -> None:
        self._meshcat.Delete(self._prefix)
        self._drawn_revision = 0
        self._drawn_paths = []
        self._meshcat.SetObject(self.centroid_path, Sphere(0.012), Rgba(1.0, 0.85, 0.0, 1.0))
        self._meshcat.SetProperty(self.centroid_path, "visible", False, context.get_time())

    def _publish(self, context: Context) -> None:
        revision = int(self._revision_port.Eval(context)[0])
        if revision == self._drawn_revision:
            return
        label_map = self._map_port.Eval(context)
        if label_map is None:
            return
        time_s = context.get_time()
        path = self.revision_path(revision)
        target_points_W = self._target_points_port.Eval(context)
        with stage("visualization"):
            self._draw_map(path, label_map, target_points_W, self._frame_points_port.Eval(context))
        # Times only matter while recording (Meshcat ignores them otherwise): hidden from the
        # animation's start until now, and the older revisions hidden from now on.
        self._meshcat.SetProperty(path, "visible", False, 0.0)
        self._meshcat.SetProperty(path, "visible", True, time_s)
        for old_path in self._drawn_paths:
            self._meshcat.SetProperty(old_path, "visible", False, time_s)
        self._drawn_paths.append(path)
        centroid_W = np.asarray(self._centroid_port.Eval(context), dtype=float)
        if np.all(np.isfinite(centroid_W)):
            self._meshcat.SetTransform(self.centroid_path, RigidTransform(centroid_W), time_s)
            self._meshcat.SetProperty(self.centroid_path, "visible", True, time_s)
        else:
            self._meshcat.SetProperty(self.centroid_path, "visible", False, time_s)
        self._drawn_revision = revision

    def _draw_map(
        self, path: str, label_map, target_points_W: np.ndarray, frame_points_W: np.ndarray
    ) -> None:
        target_points_W = np.asarray(target_points_W, dtype=np.float32).reshape(-1, 3)
        self._meshcat.SetObject(
            f"{path}/target",
            _point_cloud(target_points_W, np.tile(_TARGET_RGB, (len(target_points_W), 1))),
            self._point_size_m,
        )
        labels = label_map.label_flat()
        others = np.flatnonzero((labels != NO_LABEL) & (labels != self._target_label))
        palette = label_palette_rgb(label_map.config.num_labels)
        self._meshcat.SetObject(
            f"{path}/others",
            _point_cloud(label_map.grid.centers_W(others), palette[labels[others]]),
            self._point_size_m,
        )
        frame_points_W = np.asarray(frame_points_W, dtype=np.float32).reshape(-1, 3)
        if len(frame_points_W) > _MAX_LAST_FRAME_POINTS:
            frame_points_W = frame_points_W[:: len(frame_points_W) // _MAX_LAST_FRAME_POINTS + 1]
        self._meshcat.SetObject(
            f"{path}/last_frame",
            _point_cloud(frame_points_W, np.tile(_LAST_FRAME_RGB, (len(frame_points_W), 1))),
            0.5 * self._point_size_m,
        )
