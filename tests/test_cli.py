"""Tests of the ``shelfpick`` command line."""

import json
import subprocess

import numpy as np
import pytest

from shelfpick.models.catalog import item_by_label, label_palette_rgb
from shelfpick.scenarios.cli import SUBCOMMANDS, main
from shelfpick.scenarios.schema import default_scenario_path


def test_help_lists_every_subcommand(shelfpick_argv):
    completed = subprocess.run(
        [*shelfpick_argv, "--help"], capture_output=True, text=True, timeout=60
    )
    assert completed.returncode == 0, completed.stderr
    assert "run" in [subcommand.name for subcommand in SUBCOMMANDS]
    for subcommand in SUBCOMMANDS:
        assert subcommand.name in completed.stdout
        assert subcommand.help.split()[0] in completed.stdout


def test_run_help_shows_its_options(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "--help"])
    assert info.value.code == 0
    help_text = capsys.readouterr().out
    for option in ("SCENARIO.yaml", "--out", "--no-meshcat"):
        assert option in help_text


def test_bad_scenario_exits_2_with_one_line_and_no_traceback(tmp_path, shelfpick_argv):
    text = default_scenario_path().read_text().replace("  voxel_size_m: 0.005", "  voxel_size_m: 0")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    completed = subprocess.run(
        [*shelfpick_argv, "run", str(bad), "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert completed.returncode == 2
    assert "Traceback" not in completed.stderr
    lines = completed.stderr.strip().splitlines()
    message = "map.voxel_size_m must be in [0.001, 0.01] m, got 0.0"
    assert lines == [f"shelfpick: error: {bad}: {message}"]
    assert not (tmp_path / "out").exists()


def test_missing_scenario_file_exits_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.yaml")]) == 2
    error = capsys.readouterr().err
    assert error.startswith("shelfpick: error: cannot read scenario")
    assert "nope.yaml" in error


def test_label_palette_is_fixed_and_distinct():
    palette = label_palette_rgb(40)
    assert palette.shape == (40, 3) and palette.dtype == np.uint8
    np.testing.assert_array_equal(palette, label_palette_rgb(40))
    np.testing.assert_array_equal(palette[0], [128, 128, 128])  # the background
    # An item's label has the item's main color.
    np.testing.assert_array_equal(
        palette[1], np.round(np.asarray(item_by_label(1).colors[0]) * 255).astype(np.uint8)
    )
    assert len({tuple(color) for color in palette}) == 40


def test_run_writes_meshcat_views_and_result(small_run):
    completed = small_run["completed"]
    assert completed.returncode == 0, completed.stderr[-3000:]
    out = small_run["out"]
    for name in ("meshcat.html", "views.png", "result.json"):
        assert (out / name).is_file(), name
    assert (out / "views.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = (out / "meshcat.html").read_text()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:2000].lower()
    assert len(html) > 100_000  # the scene's meshes and the recorded animation are inlined

    result = json.loads((out / "result.json").read_text())
    assert result["scenario"] == "default"
    assert result["target_item"] == "cherokee_easy_tee_shirt"
    assert result["target_bin"] == "bin_H"
    assert result["random_seed"] == 7
    assert result["image_size"] == [320, 240]
    assert result["all_items_in_bins"] is True, result["items"]
    assert result["target_label"] == 2
    assert result["target_pixel_count"] > 100
    assert set(result["files"]) == {"meshcat.html", "views.png", "result.json"}
    X_WC = np.array(result["X_WC"]["matrix"])
    assert X_WC.shape == (4, 4)
    assert 1.1 < X_WC[2, 3] < 1.6  # the head camera is at head height
    for key in ("build_station", "settle_simulation", "render", "total"):
        assert result["timings_s"][key] >= 0
    assert "shelfpick look: default" in completed.stdout


def test_look_without_meshcat_writes_views_and_result(tmp_path, capsys):
    text = default_scenario_path().read_text()
    for old, new in (
        ("  width: 640", "  width: 160"),
        ("  height: 480", "  height: 120"),
        ("settle_time_s: 1.0", "settle_time_s: 0.1"),
    ):
        text = text.replace(old, new, 1)
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    assert main(["look", str(scenario), "--out", str(out), "--no-meshcat"]) == 0
    assert sorted(path.name for path in out.iterdir()) == ["result.json", "views.png"]
    result = json.loads((out / "result.json").read_text())
    assert result["files"] == ["views.png", "result.json"]
    assert result["image_size"] == [160, 120]
    assert "meshcat_html" not in result["timings_s"]
    assert f"-> {out}" in capsys.readouterr().out
