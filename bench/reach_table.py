"""Which bins the robot can see into and reach: a table over rows D to L (prints figures, asserts
nothing).

Usage:
    python bench/reach_table.py [--scenario SCENARIO.yaml] [--item NAME] [--json FILE]
        [--bins bin_D,bin_E,...]

For each bin: the look-around's views into it (how many aim at the bin's middle without a head
joint at its limit, and see it inside the image), and the reach: a test item lying on the bin's
floor at five places (the middle, and the four corners a few centimeters from the walls) is
planned for with the pick's own planner (``plan_pick``: the grasp candidates on its box, through
the reach IK with the shelf in collision), from the posture the look-around ends in. The shelf
stands where the scenario puts it (known exactly here: this measures the robot, not the
localization).
"""

import argparse
import json
import time

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from shelfpick.models.catalog import item_by_name
from shelfpick.models.humanoid import (
    CAMERA_FRAME,
    add_humanoid,
    nominal_positions,
    positions_from_joint_values,
)
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.camera_model import project_points_W
from shelfpick.planning.grasp_candidates import TargetBox
from shelfpick.planning.look_around import bin_aim_point_W, look_around_viewpoints
from shelfpick.planning.pick_plan import plan_pick, planned_candidate_name
from shelfpick.planning.reach import ReachPlanError
from shelfpick.scenarios.pipeline import camera_intrinsics_for
from shelfpick.scenarios.schema import load_scenario

ROWS_D_TO_L = ["bin_D", "bin_E", "bin_F", "bin_G", "bin_H", "bin_I", "bin_J", "bin_K", "bin_L"]
WALL_GAP_M = 0.03


def test_positions_Bin(half_m: np.ndarray, size_m: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """The middle and the four corners (a ``WALL_GAP_M`` gap to the walls) of the floor."""
    dx = half_m[0] - size_m[0] / 2 - WALL_GAP_M
    dy = half_m[1] - size_m[1] / 2 - WALL_GAP_M
    z = -half_m[2] + size_m[2] / 2
    places = [("middle", (0.0, 0.0))]
    for name_x, sx in (("front", 1.0), ("back", -1.0)):
        for name_y, sy in (("left", 1.0), ("right", -1.0)):
            places.append((f"{name_x} {name_y}", (sx * dx, sy * dy)))
    return [(name, np.array([x, y, z])) for name, (x, y) in places]


def views_into(plant, humanoid, q_standing, X_WShelf, bin_name, scenario) -> tuple[int, int]:
    """(views that see the bin's middle inside the image without a clamped head joint, views)."""
    views = look_around_viewpoints(plant, humanoid, q_standing, X_WShelf, bin_name,
                                   scenario.look_around)
    intrinsics = camera_intrinsics_for(scenario)
    context = plant.CreateDefaultContext()
    camera = plant.GetFrameByName(CAMERA_FRAME, humanoid)
    aim_W = bin_aim_point_W(X_WShelf, bin_name)
    seen = 0
    for view in views:
        q = positions_from_joint_values(plant, humanoid, view.joint_values(), q_standing)
        plant.SetPositions(context, humanoid, q)
        X_WC = camera.CalcPoseInWorld(context)
        uv, depth_m = project_points_W(aim_W[None, :], intrinsics, X_WC.GetAsMatrix4())
        u, v = uv[0]
        inside = bool(depth_m[0] > 0) and 0 <= u < intrinsics.width and 0 <= v < intrinsics.height
        seen += int(inside and not view.clamped)
    return seen, len(views)


def reach_bin(plant, humanoid, q_view, X_WShelf, bin_name, item, place) -> list[dict]:
    """Plans the pick of the test item at each test position of the bin."""
    box_W = bin_inner_box_W(bin_name, X_WShelf)
    size = np.sort(np.asarray(item.dims_m, dtype=float))[::-1]
    size = np.array([size[1], size[0], size[2]])  # lying across the bin: long side along y
    base_indices = [plant.GetJointByName(name, humanoid).position_start()
                    for name in ("base_x", "base_y", "base_yaw")]
    rows = []
    for name, p_Bin in test_positions_Bin(box_W.half_size_m, size):
        X_WItem = box_W.X_ShelfBin @ RigidTransform(p_Bin)
        start = time.perf_counter()
        try:
            box = TargetBox(X_WItem, size)
            plan = plan_pick(
                box.corners_W(), X_WItem.translation(), X_WShelf, bin_name, place, q_view,
                base_indices, target_box=box,
            )
            outcome, detail = "reached", planned_candidate_name(plan)
        except ReachPlanError as error:
            outcome, detail = "unreachable", error.detail
        rows.append({"position": name, "outcome": outcome, "detail": detail,
                     "plan_s": round(time.perf_counter() - start, 2)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/default.yaml")
    parser.add_argument("--item", default="expo_dry_erase_board_eraser")
    parser.add_argument("--bins", default=",".join(ROWS_D_TO_L))
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    item = item_by_name(args.item)
    bins = [name.strip() for name in args.bins.split(",") if name.strip()]
    plant = MultibodyPlant(0.0)
    humanoid = add_humanoid(plant)
    plant.Finalize()
    X_WShelf = scenario.X_WShelf_rigid()
    q_standing = nominal_positions(plant, humanoid, scenario.robot.base_xy_yaw())
    place: OrderedPlace = scenario.ordered_place
    table = []
    print("| bin | views that see it | reached (of 5 places) | unreachable places |")
    print("| --- | --- | --- | --- |")
    for bin_name in bins:
        seen, total = views_into(plant, humanoid, q_standing, X_WShelf, bin_name, scenario)
        views = look_around_viewpoints(plant, humanoid, q_standing, X_WShelf, bin_name,
                                       scenario.look_around)
        q_view = positions_from_joint_values(plant, humanoid, views[-1].joint_values(),
                                             q_standing)
        rows = reach_bin(plant, humanoid, q_view, X_WShelf, bin_name, item, place)
        reached = sum(row["outcome"] == "reached" for row in rows)
        missing = ", ".join(row["position"] for row in rows if row["outcome"] != "reached")
        print(f"| {bin_name} | {seen}/{total} | {reached}/5 | {missing or '-'} |", flush=True)
        table.append({"bin": bin_name, "views_seeing": seen, "views": total,
                      "reached": reached, "places": rows})
    if args.json:
        with open(args.json, "w") as file:
            json.dump({"command": "python bench/reach_table.py " + " ".join(
                f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v),
                "item": item.name, "bins": table}, file, indent=1)


if __name__ == "__main__":
    main()
