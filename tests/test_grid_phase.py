"""bench/grid_phase.py: the grid moved under the localizer's bin box, and its tables."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.systems import shelf_localizer

SCRIPT = Path(__file__).parents[1] / "bench" / "grid_phase.py"
spec = importlib.util.spec_from_file_location("grid_phase", SCRIPT)
grid_phase = importlib.util.module_from_spec(spec)
spec.loader.exec_module(grid_phase)


def test_the_bin_box_moves_along_the_shelf_frame_and_only_inside_the_context():
    X_WShelf = RigidTransform(RollPitchYaw(0.0, 0.0, np.radians(30.0)), [0.9, 0.1, 0.0])
    before = bin_inner_box_W("bin_E", X_WShelf)
    offset_Shelf = np.array([0.002, 0.0, 0.003])
    with grid_phase.grid_moved(offset_Shelf):
        moved = shelf_localizer.bin_inner_box_W("bin_E", X_WShelf)
    after = shelf_localizer.bin_inner_box_W("bin_E", X_WShelf)

    np.testing.assert_allclose(
        moved.X_ShelfBin.translation() - before.X_ShelfBin.translation(),
        X_WShelf.rotation().multiply(offset_Shelf), atol=1e-12,
    )
    np.testing.assert_allclose(
        moved.X_ShelfBin.rotation().matrix(), before.X_ShelfBin.rotation().matrix())
    np.testing.assert_array_equal(moved.size_m, before.size_m)
    np.testing.assert_array_equal(after.X_ShelfBin.GetAsMatrix4(), before.X_ShelfBin.GetAsMatrix4())


def test_the_tables_give_each_offset_and_the_spread_over_them():
    rows = [
        {"scenario": "a", "offset_mm": 0.0, "success": True, "failure_reason": "",
         "box_iou": 0.80, "volume_iou": 0.79, "centroid_error_mm": 8.4,
         "model_fit_position_error_mm": 1.9},
        {"scenario": "a", "offset_mm": 1.0, "success": False, "failure_reason": "dropped",
         "box_iou": 0.91, "volume_iou": 0.90, "centroid_error_mm": 6.0,
         "model_fit_position_error_mm": None},
        {"scenario": "a", "offset_mm": 2.0, "error": "RuntimeError: boom"},
    ]
    spread = grid_phase.spreads(rows)
    assert spread["a"]["box_iou"] == [0.80, 0.91]
    assert spread["a"]["centroid_error_mm"] == [6.0, 8.4]
    assert spread["a"]["model_fit_position_error_mm"] == [1.9, 1.9]
    assert (spread["a"]["successes"], spread["a"]["picks"]) == (1, 2)

    text = grid_phase.markdown(rows, spread, "z")
    assert "| a | +1.00 | 0.910 | 0.900 | 6.0 | - | dropped |" in text
    assert "RuntimeError: boom" in text
    assert "| a | 0.800 to 0.910 | 6.0 to 8.4 | 1/2 |" in text


@pytest.mark.parametrize("argv, message", [
    (["--offsets-mm", "nan"], "--offsets-mm must be finite"),
    (["--offsets-mm", "80"], "within 50 mm, got 80.0"),
    (["--jobs", "0"], "--jobs must be >= 1, got 0"),
])
def test_bad_arguments_are_named(argv, message, capsys, tmp_path):
    scenario = tmp_path / "s.yaml"
    scenario.write_text("name: s\n")
    with pytest.raises(SystemExit):
        grid_phase.parse_args([str(scenario), *argv])
    assert message in capsys.readouterr().err


def test_a_missing_scenario_file_is_named(capsys, tmp_path):
    with pytest.raises(SystemExit):
        grid_phase.parse_args([str(tmp_path / "nope.yaml")])
    assert "nope.yaml" in capsys.readouterr().err
