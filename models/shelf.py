"""The Kiva pod shelf of the Amazon Picking Challenge 2016: geometry tables, bins, checkerboard.

This module is the single source of truth for the shelf. ``models/generate_models.py`` writes
``models/shelf/shelf.sdf`` from :func:`shelf_boxes` and :data:`CHECKERBOARDS`; the bin boxes the
perception and planning code clip against come from the same numbers.

Shelf frame ``shelf`` (the pose of the model's only body, ``shelf_body``):

* z up, z = 0 at the bottom of the feet;
* the picking face looks toward **+x**; the bins' front plane (where each bin's free inside
  ends) is x = ``BIN_FRONT_X_M`` = 0.436, the front trim (lips, fascias, flanges, dividers'
  front edges, the base front with the checkerboard) stands in front of it, up to
  x = ``FRONT_FACE_X_M`` = 0.446;
* bin columns are centered at y = -0.2915, 0, +0.2915 with bins A/D/G/J at **-y**. A viewer
  standing in front of the shelf (at +x, looking along -x, z up) has -y on their LEFT and +y on
  their right, so A/D/G/J are on the viewer's left, as on the real pod.

Numbers are the APC 2016 Kiva pod's (sliced official Gazebo mesh): inner widths 0.272 (side
bins) and 0.299 (middle), depth 0.414, rear floor and ceiling heights per row. Each bin floor is
modeled flat at the row's rear floor height; the front trim rises to the row's lip height so items
don't roll out, and a fascia hangs 13 mm below each board's front, which reproduces the real front
opening heights (0.184-0.229 m). On the real pod the boards between rows are thin sheets: the next
row's rear floor is only 1 mm above the ceiling of the row below, so the boards are 1 mm thick here
too (rigid point contact keeps items on them; see ``POINT_CONTACT_STIFFNESS_N_PER_M``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from shelfpick.models.parsing import make_parser, package_uri

SHELF_URL = package_uri("shelf/shelf.sdf")
SHELF_MODEL_NAME = "shelf"
SHELF_BODY_NAME = "shelf_body"

BIN_NAMES: tuple[str, ...] = tuple(f"bin_{letter}" for letter in "ABCDEFGHIJKL")

# Overall pod (one face).
SHELF_WIDTH_M = 0.880
SHELF_HEIGHT_M = 2.367
SHELF_MASS_KG = 76.26
SHELF_FRICTION_MU = 0.8
FEET_HEIGHT_M = 0.05

# Bins (APC 2016 Kiva pod).
BIN_WIDTH_SIDE_M = 0.272
BIN_WIDTH_MIDDLE_M = 0.299
BIN_DEPTH_M = 0.414
WALL_THICKNESS_M = 0.006  # dividers, side walls and back panel
BIN_FRONT_X_M = 0.436
BIN_BACK_X_M = BIN_FRONT_X_M - BIN_DEPTH_M  # the back panel's front surface
FRONT_TRIM_DEPTH_M = 0.010  # lips, fascias, flanges stand in front of the bins' front plane
FRONT_FACE_X_M = BIN_FRONT_X_M + FRONT_TRIM_DEPTH_M
FASCIA_DROP_M = 0.013  # a fascia hangs this far below each board's front
SIDE_FLANGE_WIDTH_M = 0.023  # narrows the side bins' front opening from 0.272 to 0.249
ROOF_THICKNESS_M = 0.020

# Rows top to bottom: (bin names, rear floor z, lip top z, ceiling z), from the yaml facts.
ROWS: tuple[tuple[tuple[str, str, str], float, float, float], ...] = (
    (("bin_A", "bin_B", "bin_C"), 1.524, 1.554, 1.789),
    (("bin_D", "bin_E", "bin_F"), 1.295, 1.325, 1.523),
    (("bin_G", "bin_H", "bin_I"), 1.067, 1.096, 1.294),
    (("bin_J", "bin_K", "bin_L"), 0.800, 0.830, 1.066),
)

_MIDDLE_HALF_WIDTH_M = BIN_WIDTH_MIDDLE_M / 2
_DIVIDER_OUTER_Y_M = _MIDDLE_HALF_WIDTH_M + WALL_THICKNESS_M
_SIDE_WALL_INNER_Y_M = _DIVIDER_OUTER_Y_M + BIN_WIDTH_SIDE_M
_SIDE_WALL_OUTER_Y_M = _SIDE_WALL_INNER_Y_M + WALL_THICKNESS_M
# Columns left to right as seen from the front: (y_min, y_max) of each bin's free inside.
COLUMN_Y_RANGES_M: tuple[tuple[float, float], ...] = (
    (-_SIDE_WALL_INNER_Y_M, -_DIVIDER_OUTER_Y_M),
    (-_MIDDLE_HALF_WIDTH_M, _MIDDLE_HALF_WIDTH_M),
    (_DIVIDER_OUTER_Y_M, _SIDE_WALL_INNER_Y_M),
)

# Rigid-ish point contact: the boards are 1 mm thick, so penetrations must stay well below that.
POINT_CONTACT_STIFFNESS_N_PER_M = 1.0e6

SHELF_RGBA = (0.84, 0.84, 0.81, 1.0)
SHELF_TRIM_RGBA = (0.90, 0.90, 0.88, 1.0)
SHELF_REAR_RGBA = (0.70, 0.70, 0.68, 1.0)
BOARD_WHITE_RGBA = (1.0, 1.0, 1.0, 1.0)
BOARD_BLACK_RGBA = (0.02, 0.02, 0.02, 1.0)


@dataclasses.dataclass(frozen=True)
class BinBox:
    """The free inside of one bin: an axis-aligned box in the shelf (or world) frame.

    Attributes:
        name: ``bin_A`` .. ``bin_L``.
        X_ShelfBin: Pose of the bin frame (at the box center, axes parallel to the shelf's:
            x = depth toward the picking face, y = width, z = up) in the parent frame named by
            ``expressed_in``. For :func:`bin_inner_box_W` the parent is the world, so this is
            ``X_WBin``.
        size_m: (3,) full size: x = depth, y = width, z = height.
        expressed_in: ``"shelf"`` or ``"world"``.
    """

    name: str
    X_ShelfBin: RigidTransform
    size_m: np.ndarray
    expressed_in: str = "shelf"

    @property
    def half_size_m(self) -> np.ndarray:
        return np.asarray(self.size_m) / 2

    def contains(self, points_P: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Returns which points (N, 3) in the parent frame lie inside the box shrunk by margin."""
        points_P = np.atleast_2d(np.asarray(points_P, dtype=float))
        if points_P.shape[-1] != 3:
            raise ValueError(f"points_P must be (N, 3), got shape {points_P.shape}")
        points_Bin = self.X_ShelfBin.inverse().multiply(points_P.T).T
        return np.all(np.abs(points_Bin) <= self.half_size_m - margin_m, axis=1)


def _bin_row_col(bin_name: str) -> tuple[int, int]:
    if bin_name not in BIN_NAMES:
        raise KeyError(f"unknown bin {bin_name!r}: the shelf has bins {', '.join(BIN_NAMES)}")
    index = BIN_NAMES.index(bin_name)
    return index // 3, index % 3


def bin_inner_box(bin_name: str) -> BinBox:
    """Returns the free inside of ``bin_name`` in the shelf frame.

    The box spans floor top to ceiling, wall to wall (or divider), back panel to the bins' front
    plane x = ``BIN_FRONT_X_M``.

    Raises:
        KeyError: naming the unknown bin.
    """
    row, col = _bin_row_col(bin_name)
    _, floor_z, _, ceiling_z = ROWS[row]
    y_min, y_max = COLUMN_Y_RANGES_M[col]
    lower = np.array([BIN_BACK_X_M, y_min, floor_z])
    upper = np.array([BIN_FRONT_X_M, y_max, ceiling_z])
    return BinBox(
        name=bin_name,
        X_ShelfBin=RigidTransform((lower + upper) / 2),
        size_m=upper - lower,
    )


def bin_opening_y_range_Bin(bin_name: str) -> tuple[float, float]:
    """The ``(y_min, y_max)`` of the bin's front opening in its bin frame: the inner width, less
    the side flange that stands in front of an outer column's outer wall."""
    _, col = _bin_row_col(bin_name)
    y_min, y_max = COLUMN_Y_RANGES_M[col]
    center = (y_min + y_max) / 2
    edge = _SIDE_WALL_INNER_Y_M - SIDE_FLANGE_WIDTH_M
    return max(y_min, -edge) - center, min(y_max, edge) - center


def bin_inner_box_W(bin_name: str, X_WShelf: RigidTransform) -> BinBox:
    """Returns the free inside of ``bin_name`` with its pose in world, ``X_WBin``."""
    box = bin_inner_box(bin_name)
    return BinBox(
        name=box.name,
        X_ShelfBin=X_WShelf @ box.X_ShelfBin,
        size_m=box.size_m,
        expressed_in="world",
    )


@dataclasses.dataclass(frozen=True)
class ShelfBox:
    """One box of the shelf model, axis-aligned in the shelf frame.

    Attributes:
        name: Unique geometry name.
        lower_m: (3,) minimum corner in the shelf frame.
        upper_m: (3,) maximum corner in the shelf frame.
        rgba: Visual color.
        collision: Whether the box also gets collision geometry.
    """

    name: str
    lower_m: tuple[float, float, float]
    upper_m: tuple[float, float, float]
    rgba: tuple[float, float, float, float] = SHELF_RGBA
    collision: bool = True

    @property
    def center_m(self) -> np.ndarray:
        return (np.asarray(self.lower_m) + np.asarray(self.upper_m)) / 2

    @property
    def size_m(self) -> np.ndarray:
        return np.asarray(self.upper_m) - np.asarray(self.lower_m)


def shelf_boxes() -> list[ShelfBox]:
    """Returns every box of the shelf structure (not the checkerboard), in the shelf frame."""
    boxes = _body_boxes()
    for sign, side in ((-1.0, "left"), (1.0, "right")):
        boxes += _side_boxes(sign, side)
    boxes.append(
        ShelfBox(
            "top_bar",
            (FRONT_FACE_X_M - 0.03, -SHELF_WIDTH_M / 2, SHELF_HEIGHT_M - 0.03),
            (FRONT_FACE_X_M, SHELF_WIDTH_M / 2, SHELF_HEIGHT_M),
            SHELF_TRIM_RGBA,
        )
    )
    return boxes + _row_boxes() + _feet_boxes()


def _body_boxes() -> list[ShelfBox]:
    """The pod's rear block, base, back panel, roof and roof fascia."""
    half_w = SHELF_WIDTH_M / 2
    rear_x = BIN_BACK_X_M - WALL_THICKNESS_M
    bins_bottom_z = ROWS[-1][1]
    bins_top_z = ROWS[0][3]
    roof_top_z = bins_top_z + ROOF_THICKNESS_M
    return [
        # The pod's other half (its other faces) behind the back panel.
        ShelfBox(
            "rear_block",
            (-BIN_FRONT_X_M, -half_w, FEET_HEIGHT_M),
            (rear_x, half_w, SHELF_HEIGHT_M),
            SHELF_REAR_RGBA,
        ),
        # Solid base below row J-L; its front face carries the checkerboard.
        ShelfBox("base", (rear_x, -half_w, FEET_HEIGHT_M), (FRONT_FACE_X_M, half_w, bins_bottom_z)),
        ShelfBox(
            "back_panel",
            (rear_x, -_SIDE_WALL_OUTER_Y_M, bins_bottom_z),
            (BIN_BACK_X_M, _SIDE_WALL_OUTER_Y_M, bins_top_z),
        ),
        ShelfBox(
            "roof",
            (rear_x, -half_w, bins_top_z),
            (BIN_FRONT_X_M, half_w, roof_top_z),
        ),
        ShelfBox(
            "roof_fascia",
            (BIN_FRONT_X_M, -half_w, bins_top_z - FASCIA_DROP_M),
            (FRONT_FACE_X_M, half_w, roof_top_z),
            SHELF_TRIM_RGBA,
        ),
    ]


def _side_boxes(sign: float, side: str) -> list[ShelfBox]:
    """One side's wall, flange, divider and upper post (``sign`` -1 left, +1 right)."""
    half_w = SHELF_WIDTH_M / 2
    rear_x = BIN_BACK_X_M - WALL_THICKNESS_M
    bins_bottom_z = ROWS[-1][1]
    bins_top_z = ROWS[0][3]
    roof_top_z = bins_top_z + ROOF_THICKNESS_M
    y_pair = sorted((sign * _SIDE_WALL_INNER_Y_M, sign * _SIDE_WALL_OUTER_Y_M))
    flange_y = sorted((sign * (_SIDE_WALL_INNER_Y_M - SIDE_FLANGE_WIDTH_M), sign * half_w))
    divider_y = sorted((sign * _MIDDLE_HALF_WIDTH_M, sign * _DIVIDER_OUTER_Y_M))
    post_y = sorted((sign * (half_w - 0.03), sign * half_w))
    return [
        ShelfBox(
            f"{side}_wall",
            (rear_x, y_pair[0], bins_bottom_z),
            (FRONT_FACE_X_M, y_pair[1], roof_top_z),
        ),
        ShelfBox(
            f"{side}_flange",
            (BIN_FRONT_X_M, flange_y[0], bins_bottom_z),
            (FRONT_FACE_X_M, flange_y[1], roof_top_z),
            SHELF_TRIM_RGBA,
        ),
        ShelfBox(
            f"{side}_divider",
            (BIN_BACK_X_M, divider_y[0], bins_bottom_z),
            (FRONT_FACE_X_M, divider_y[1], bins_top_z),
        ),
        # Slender posts and a top bar frame the pod's upper part.
        ShelfBox(
            f"{side}_upper_post",
            (FRONT_FACE_X_M - 0.03, post_y[0], roof_top_z),
            (FRONT_FACE_X_M, post_y[1], SHELF_HEIGHT_M),
            SHELF_TRIM_RGBA,
        ),
    ]


def _row_boxes() -> list[ShelfBox]:
    """Each row's board (under the rows above the lowest) and its lip strip."""
    half_w = SHELF_WIDTH_M / 2
    rear_x = BIN_BACK_X_M - WALL_THICKNESS_M
    boxes = []
    for row, (bins, floor_z, lip_top_z, _) in enumerate(ROWS):
        row_tag = "".join(name[-1] for name in bins)
        if row + 1 < len(ROWS):
            below_ceiling_z = ROWS[row + 1][3]
            boxes.append(
                ShelfBox(
                    f"board_{row_tag}",
                    (rear_x, -_SIDE_WALL_OUTER_Y_M, below_ceiling_z),
                    (BIN_FRONT_X_M, _SIDE_WALL_OUTER_Y_M, floor_z),
                )
            )
            strip_bottom_z = below_ceiling_z - FASCIA_DROP_M
        else:
            strip_bottom_z = floor_z  # the base's front face is below
        # Lip of this row and fascia of the row below, one strip in front of the board.
        boxes.append(
            ShelfBox(
                f"lip_{row_tag}",
                (BIN_FRONT_X_M, -half_w, strip_bottom_z),
                (FRONT_FACE_X_M, half_w, lip_top_z),
                SHELF_TRIM_RGBA,
            )
        )
    return boxes


def _feet_boxes() -> list[ShelfBox]:
    """The four feet at the pod's corners."""
    half_w = SHELF_WIDTH_M / 2
    boxes = []
    for sign_x, sign_y, corner in ((1, 1, "fr"), (1, -1, "fl"), (-1, 1, "br"), (-1, -1, "bl")):
        x_edge = FRONT_FACE_X_M if sign_x > 0 else -BIN_FRONT_X_M
        x_pair = sorted((x_edge, x_edge - sign_x * 0.10))
        y_pair = sorted((sign_y * half_w, sign_y * (half_w - 0.10)))
        boxes.append(
            ShelfBox(
                f"foot_{corner}",
                (x_pair[0], y_pair[0], 0.0),
                (x_pair[1], y_pair[1], FEET_HEIGHT_M),
                SHELF_REAR_RGBA,
            )
        )
    return boxes


@dataclasses.dataclass(frozen=True)
class CheckerboardSpec:
    """A checkerboard calibration target flush on the shelf's front face.

    Attributes:
        inner_corners: (columns, rows) of inner corners, the ``patternSize`` for OpenCV's
            ``findChessboardCorners``. Every board on the shelf has a distinct pair, so a
            detection names its board.
        square_size_m: Edge length of one square.
        X_ShelfBoard: Pose of the board frame in the shelf frame. Board frame (OpenCV object
            point convention): origin at the first inner corner, x to the right along a row, y
            down along a column, z into the board; corner (i, j) sits at (i s, j s, 0).
        name: Unique name (the prefix of its geometry names).
        margin_m: (along a row, along a column) white plate beyond the outer squares.
    """

    inner_corners: tuple[int, int]
    square_size_m: float
    X_ShelfBoard: RigidTransform
    name: str = "checkerboard"
    margin_m: tuple[float, float] = (0.03, 0.03)

    @property
    def squares(self) -> tuple[int, int]:
        """(columns, rows) of squares."""
        return self.inner_corners[0] + 1, self.inner_corners[1] + 1

    @property
    def board_size_m(self) -> tuple[float, float]:
        """(width, height) of the squared area."""
        return self.squares[0] * self.square_size_m, self.squares[1] * self.square_size_m

    def corners_Board(self) -> np.ndarray:
        """(N, 3) inner corners in the board frame, OpenCV order (row by row, x fastest)."""
        cols, rows = self.inner_corners
        s = self.square_size_m
        jj, ii = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        return np.stack([ii.ravel() * s, jj.ravel() * s, np.zeros(cols * rows)], axis=1)

    def corners_Shelf(self) -> np.ndarray:
        """(N, 3) inner corners in the shelf frame, OpenCV order."""
        return self.X_ShelfBoard.multiply(self.corners_Board().T).T


# The squares stand this far proud of the white plate (no depth fighting in VTK); the corners lie
# on the squares' front face. With 0.5 mm the strip boards' 9 mm squares rendered too blotchy for
# OpenCV in one of the 48 look-around views (bin_I, lowered 50 mm, pitch -15 deg).
CHECKERBOARD_PLATE_THICKNESS_M = 0.002
CHECKERBOARD_SQUARE_RELIEF_M = 0.0001
CHECKERBOARD_MARGIN_M = 0.03
CHECKERBOARD_CENTER_Z_M = 0.52
_BOARD_FACE_X_M = FRONT_FACE_X_M + CHECKERBOARD_PLATE_THICKNESS_M + CHECKERBOARD_SQUARE_RELIEF_M
# Seen from the front, "right" is +y and "down" is -z; z = x cross y points into the board (-x).
_R_SHELF_BOARD = RotationMatrix(np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]))


def _front_board(
    name: str,
    inner_corners: tuple[int, int],
    square_size_m: float,
    center_y_m: float,
    center_z_m: float,
    margin_m: tuple[float, float],
) -> CheckerboardSpec:
    """A board on the front face whose squared area is centered at (y, z) in the shelf frame."""
    cols, rows = inner_corners
    return CheckerboardSpec(
        inner_corners=inner_corners,
        square_size_m=square_size_m,
        X_ShelfBoard=RigidTransform(
            _R_SHELF_BOARD,
            np.array(
                [
                    _BOARD_FACE_X_M,
                    center_y_m - (cols - 1) * square_size_m / 2,
                    center_z_m + (rows - 1) * square_size_m / 2,
                ]
            ),
        ),
        name=name,
        margin_m=margin_m,
    )


# The original board on the base below row J-L: 9 x 6 squares of 6 cm, odd x even, so it has no
# 180-degree symmetry. Only the look-around views that pitch down the most into row J-L see it.
CHECKERBOARD = _front_board(
    "checkerboard", (8, 5), 0.06, 0.0, CHECKERBOARD_CENTER_Z_M,
    (CHECKERBOARD_MARGIN_M, CHECKERBOARD_MARGIN_M),
)

# Strip boards on the front strips (row lip + fascia of the board above the row below) of rows
# D-F and G-I, which every look-around view into rows G-I and J-L sees at least one of (checked
# by rendering the 48 views of bins G, H, I, K): 4 x (N + 1) squares of 1 cm, N even so the
# board has no 180-degree symmetry, and N >= 10 so no strip pattern fits inside the 8 x 5 board.
# The plates stay inside the strips' height (nothing narrows a bin opening) and the margins along
# a row are 2 squares, so a detection can check that the board ends where its pattern does.
STRIP_BOARD_SQUARE_M = 0.009
STRIP_BOARD_MARGIN_M = (0.020, 0.0033)
STRIP_BOARD_CENTER_Y_M = 0.15  # left boards at -y, right boards at +y (seen from the front)


def _strip_center_z_m(row: int) -> float:
    """The height of the middle of the front strip below ``ROWS[row]``'s bins."""
    _, _, lip_top_z, _ = ROWS[row]
    strip_bottom_z = ROWS[row + 1][3] - FASCIA_DROP_M
    return (strip_bottom_z + lip_top_z) / 2


STRIP_BOARDS: tuple[CheckerboardSpec, ...] = (
    _front_board("strip_def_left", (16, 3), STRIP_BOARD_SQUARE_M, -STRIP_BOARD_CENTER_Y_M,
                 _strip_center_z_m(1), STRIP_BOARD_MARGIN_M),
    _front_board("strip_def_right", (14, 3), STRIP_BOARD_SQUARE_M, STRIP_BOARD_CENTER_Y_M,
                 _strip_center_z_m(1), STRIP_BOARD_MARGIN_M),
    _front_board("strip_ghi_left", (12, 3), STRIP_BOARD_SQUARE_M, -STRIP_BOARD_CENTER_Y_M,
                 _strip_center_z_m(2), STRIP_BOARD_MARGIN_M),
    _front_board("strip_ghi_right", (10, 3), STRIP_BOARD_SQUARE_M, STRIP_BOARD_CENTER_Y_M,
                 _strip_center_z_m(2), STRIP_BOARD_MARGIN_M),
)

# Two more on the base's top band, between the original board's plate and row J-L's lip top:
# the views that pitch down from rows G-I see them beside the G-I strip boards. 5 x (N + 1)
# squares of 16 mm, N odd (no 180-degree symmetry) and > 8 (no fit inside the 8 x 5 board).
BASE_TOP_BOARD_SQUARE_M = 0.016
BASE_TOP_BOARD_MARGIN_M = (0.016, 0.0045)
BASE_TOP_BOARD_CENTER_Y_M = 0.20
_BASE_TOP_BAND_M = (
    CHECKERBOARD_CENTER_Z_M + CHECKERBOARD.board_size_m[1] / 2 + CHECKERBOARD_MARGIN_M,
    ROWS[-1][2],
)
_BASE_TOP_CENTER_Z_M = sum(_BASE_TOP_BAND_M) / 2
BASE_TOP_BOARDS: tuple[CheckerboardSpec, ...] = (
    _front_board("base_top_left", (11, 4), BASE_TOP_BOARD_SQUARE_M, -BASE_TOP_BOARD_CENTER_Y_M,
                 _BASE_TOP_CENTER_Z_M, BASE_TOP_BOARD_MARGIN_M),
    _front_board("base_top_right", (9, 4), BASE_TOP_BOARD_SQUARE_M, BASE_TOP_BOARD_CENTER_Y_M,
                 _BASE_TOP_CENTER_Z_M, BASE_TOP_BOARD_MARGIN_M),
)

# Every calibration target on the shelf, the original board first. All lie in one plane (the
# squares' front face), so they form one planar target for PnP.
CHECKERBOARDS: tuple[CheckerboardSpec, ...] = (CHECKERBOARD, *STRIP_BOARDS, *BASE_TOP_BOARDS)


def checkerboard_by_name(name: str) -> CheckerboardSpec:
    """Returns the board called ``name``.

    Raises:
        KeyError: naming the unknown board and the known ones.
    """
    for board in CHECKERBOARDS:
        if board.name == name:
            return board
    raise KeyError(
        f"unknown checkerboard {name!r}: the shelf has {', '.join(b.name for b in CHECKERBOARDS)}"
    )


def checkerboard_corners_Shelf(board: CheckerboardSpec = CHECKERBOARD) -> np.ndarray:
    """Returns the (N, 3) inner corners of ``board`` in the shelf frame, in OpenCV order.

    Row by row, every row left to right as seen from the front (increasing y), rows top to
    bottom (decreasing z): the first corner is the top-left inner corner (most negative y,
    highest z). The square at the top-left of every board is black and every board has an odd
    number of squares in one direction and an even number in the other, so it has no 180-degree
    symmetry and OpenCV's ordering is unambiguous. All corners lie on the plane
    x = ``board.X_ShelfBoard.translation()[0]`` (the squares' front face).
    """
    return board.corners_Shelf()


def _board_boxes(board: CheckerboardSpec) -> list[ShelfBox]:
    cols, rows = board.squares
    s = board.square_size_m
    p_ShelfOrigin = board.X_ShelfBoard.translation()
    # The squared area's top-left corner is one square up-left of the first inner corner.
    y_left = p_ShelfOrigin[1] - s
    z_top = p_ShelfOrigin[2] + s
    width_m, height_m = board.board_size_m
    plate_front_x = FRONT_FACE_X_M + CHECKERBOARD_PLATE_THICKNESS_M
    margin_row, margin_column = board.margin_m
    boxes = [
        ShelfBox(
            f"{board.name}_plate",
            (FRONT_FACE_X_M, y_left - margin_row, z_top - height_m - margin_column),
            (plate_front_x, y_left + width_m + margin_row, z_top + margin_column),
            BOARD_WHITE_RGBA,
            collision=False,
        )
    ]
    for j in range(rows):
        for i in range(cols):
            if (i + j) % 2:
                continue
            boxes.append(
                ShelfBox(
                    f"{board.name}_{j}_{i}",
                    (plate_front_x, y_left + i * s, z_top - (j + 1) * s),
                    (_BOARD_FACE_X_M, y_left + (i + 1) * s, z_top - j * s),
                    BOARD_BLACK_RGBA,
                    collision=False,
                )
            )
    return boxes


def checkerboard_boxes() -> list[ShelfBox]:
    """Returns every board's white plate and black squares (visual only), in the shelf frame."""
    return [box for board in CHECKERBOARDS for box in _board_boxes(board)]


def add_shelf(plant: MultibodyPlant, X_WShelf: RigidTransform) -> ModelInstanceIndex:
    """Parses the shelf into ``plant`` and welds ``shelf_body`` to the world at ``X_WShelf``."""
    (instance,) = make_parser(plant).AddModels(url=SHELF_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(SHELF_BODY_NAME, instance), X_WShelf)
    return instance
