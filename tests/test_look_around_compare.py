"""bench/look_around_compare.py: the fixed vs active table from two sweeps' result files."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parents[1] / "bench" / "look_around_compare.py"
spec = importlib.util.spec_from_file_location("look_around_compare", SCRIPT)
compare = importlib.util.module_from_spec(spec)
spec.loader.exec_module(compare)


def _result(mode, views, time_s, iou, error_m, success, reason="", moves=()):
    return {
        "success": success, "failure_reason": reason,
        "final": {"box_iou": iou, "centroid_error_m": error_m},
        "look_around": {"mode": mode, "views": views, "time_s": time_s,
                        "stop_reason": "converged" if mode == "active" else None,
                        "declutter_moves": list(moves)},
    }


def _sweep(folder: Path, results: dict) -> Path:
    for scene, result in results.items():
        (folder / "scenes" / scene).mkdir(parents=True)
        (folder / "scenes" / scene / "result.json").write_text(json.dumps(result))
    return folder


def test_the_table_compares_the_scenes_both_sweeps_hold(tmp_path, capsys):
    fixed = _sweep(tmp_path / "fixed", {
        "a": _result("fixed", 12, 25.0, 0.8, 0.004, True),
        "b": _result("fixed", 12, 25.0, None, None, False, "target_not_found"),
        "c": _result("fixed", 12, 25.0, 0.5, 0.010, True),
    })
    active = _sweep(tmp_path / "active", {
        "a": _result("active", 4, 9.0, 0.82, 0.005, True),
        "b": _result("active", 10, 30.0, 0.6, 0.02, True, moves=[{"outcome": "moved"}]),
    })
    out = tmp_path / "compare.json"
    assert compare.main([str(fixed), str(active), "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert figures["fixed"]["summary"]["scenes"] == 2  # c is in one sweep only
    assert figures["fixed"]["summary"]["target_found"] == 1
    assert figures["active"]["summary"]["target_found"] == 2
    assert figures["active"]["summary"]["declutter_moves"] == 1
    assert figures["active"]["summary"]["median_look_around_s"] == pytest.approx(19.5)
    assert figures["fixed"]["summary"]["median_box_iou"] == pytest.approx(0.8)
    table = capsys.readouterr().out
    assert "| fixed | 1/2 | 1/2 | 12.0 |" in table
    assert "| b | 12 / 10 |" in table and "+ declutter" in table


def test_a_folder_that_is_not_a_sweep_is_named(tmp_path, capsys):
    assert compare.main([str(tmp_path), str(tmp_path)]) == 2
    assert "holds no scenes/ folder" in capsys.readouterr().err
