"""End to end (slow): the active look-around on the hidden-target scenario, where no view sees the
target until the item in front of it is moved aside within the bin (a declutter move)."""

import json
from pathlib import Path

import numpy as np
import pytest

from shelfpick.models.catalog import item_by_name
from shelfpick.scenarios.pick_runner import PickOptions, run
from shelfpick.scenarios.schema import load_scenario

SCENARIOS = Path(__file__).parents[1] / "scenarios"


@pytest.mark.slow
def test_a_hidden_target_is_picked_after_a_declutter_move(tmp_path):
    scenario = load_scenario(SCENARIOS / "hidden_target.yaml")
    assert scenario.look_around.mode == "active"
    options = PickOptions(output_dir=tmp_path, use_meshcat=False, show_progress=False)
    run(scenario=scenario, options=options)
    result = json.loads((tmp_path / "result.json").read_text())
    look = result["look_around"]
    # The first look-around saw nothing of the target, then one move of the tissue box.
    first_round = [d for d in look["decisions"] if d["round"] == 0]
    assert all(d["target_estimate_W"] is None for d in first_round)
    assert first_round[-1]["stop"] == "view_budget"
    (move,) = look["declutter_moves"]
    assert move["outcome"] == "moved"
    assert move["label"] == item_by_name("kleenex_tissue_box").label
    assert move["why"] == "occluder"
    assert np.linalg.norm(move["offset_W_m"]) >= 0.08
    assert move["finger_gap_m"] > 0.09  # the fingers closed on the 0.115 m box
    # The tissue box stayed in its bin (a move, never into the tote) and the target was picked.
    assert result["outcome"]["items_left_shelf"] == [], result["outcome"]
    assert result["success"], (result["failure_reason"], result["failure_detail"])
    modes = [entry for _, entry in result["controller_log"] if entry.isupper()]
    assert modes.index("DECLUTTER") < modes.index("PLAN_REACH") < modes.index("DONE")
