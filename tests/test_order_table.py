"""bench/order_table.py: the README's table of work-order runs from their score.json files."""

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).parents[1] / "bench" / "order_table.py"
spec = importlib.util.spec_from_file_location("order_table", SCRIPT)
order_table = importlib.util.module_from_spec(spec)
spec.loader.exec_module(order_table)


def _try(index, bin_name, item, folder, retry_of=None):
    return {"order_index": index, "bin": bin_name, "item": item, "folder": folder,
            "retry_of": retry_of}


def test_the_table_counts_picks_tries_penalties_and_the_mean(tmp_path, capsys):
    score = {
        "total": 8, "sim_time_s": 300.0, "time_limit_s": 900.0, "output_matches_plant": True,
        "wrong_item_penalties": 0,
        "targets": [
            {"bin": "bin_H", "item": "a", "points": 15, "failure_reason": ""},
            {"bin": "bin_J", "item": "b", "points": 0, "failure_reason": "grasp_failed"},
            {"bin": "bin_A", "item": "c", "points": 0, "failure_reason": "not_tried"},
        ],
        "penalties": [{"item": "d", "start_bin": "bin_J", "points": -5, "reason": "dropped"},
                      {"item": "e", "start_bin": "bin_J", "points": -2, "reason": "test"}],
        "tries": [_try(1, "bin_H", "a", "01_bin_H_a"), _try(2, "bin_J", "b", "02_bin_J_b"),
                  _try(3, "bin_A", "c", ""), _try(4, "bin_J", "b", "04_bin_J_b", retry_of=2)],
    }
    path = tmp_path / "task_000" / "score.json"
    path.parent.mkdir()
    path.write_text(json.dumps(score))
    out = tmp_path / "table.json"
    assert order_table.main([str(path), str(path), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    # No result.json beside the score: the wall time is not known.
    assert "| task_000 | 1 / 3 (2) | 3 (1) | 15 | -7 | **8** | 300 | n/a | yes |" in printed
    assert "mean score 8.0 over 2 run(s); wrong-item penalties 0" in printed
    figures = json.loads(out.read_text())
    assert figures["outcomes"] == {"picked": 2, "grasp_failed": 2, "not_tried": 2}
    for k, folder in enumerate(["01_bin_H_a", "02_bin_J_b", "04_bin_J_b"]):
        (path.parent / folder).mkdir()
        (path.parent / folder / "result.json").write_text(
            json.dumps({"timings": {"total_wall_s": 100.0 + k}}))
    assert order_table.main([str(path)]) == 0
    assert "| 300 | 303 | yes |" in capsys.readouterr().out
