"""Tests of the scenario schema: the default loads; bad scenarios fail with one clear error."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.sensors import CameraConfig

from shelfpick.models.catalog import item_by_name
from shelfpick.scenarios.schema import (
    MAX_ITEMS_PER_BIN,
    Scenario,
    ScenarioError,
    default_scenario_path,
    load_scenario,
    load_scenario_text,
    validate_scenario,
)

DEFAULT_TEXT = default_scenario_path().read_text()


def _write_variant(tmp_path, old: str, new: str):
    assert old in DEFAULT_TEXT, f"the default scenario no longer contains {old!r}"
    path = tmp_path / "bad.yaml"
    path.write_text(DEFAULT_TEXT.replace(old, new, 1))
    return path


def _load_error(tmp_path, old: str, new: str) -> str:
    path = _write_variant(tmp_path, old, new)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert "\n" not in message
    return message


def test_default_scenario_loads_and_validates():
    scenario = load_scenario(default_scenario_path())
    assert isinstance(scenario, Scenario)
    assert scenario.name == "default"
    assert scenario.target.item == "cherokee_easy_tee_shirt"
    assert scenario.target.bin == "bin_H"
    names_in_target_bin = [item.name for item in scenario.bin_contents["bin_H"]]
    assert scenario.target.item in names_in_target_bin
    assert 3 <= len(names_in_target_bin) <= 5
    # Drake config types came through with the file's values.
    assert isinstance(scenario.camera, CameraConfig)
    assert (scenario.camera.width, scenario.camera.height) == (640, 480)
    assert scenario.camera.renderer_class == "RenderEngineVtk"
    assert scenario.plant_config.time_step == pytest.approx(5e-3)
    assert scenario.plant_config.discrete_contact_approximation == "similar"
    # The robot stands in front of the picking face (x = 0.436) facing -x.
    assert 0.436 + 0.6 <= scenario.robot.base_x_m <= 0.436 + 0.8
    assert scenario.robot.base_yaw_deg == pytest.approx(180.0)
    assert scenario.look_around.standing_heights_lowered_m == [0.15, 0.10, 0.05, 0.0]
    offsets = np.diff(scenario.look_around.head_pitch_offsets_deg)
    np.testing.assert_allclose(offsets, [15.0, 15.0])
    # A given item pose came through as a Transform (90 deg yaw in the bin frame).
    book = scenario.bin_contents["bin_G"][0]
    X_BinBook = book.X_BinItem.GetDeterministicValue()
    np.testing.assert_allclose(X_BinBook.translation(), [0.0, 0.0, -0.108])
    np.testing.assert_allclose(X_BinBook.rotation().matrix()[:, 0], [0.0, 1.0, 0.0], atol=1e-12)
    validate_scenario(scenario)


def test_unknown_key_names_the_key_path_and_file(tmp_path):
    message = _load_error(tmp_path, "  base_x_m: 1.15", "  base_xm: 1.15")
    assert "unknown key 'robot.base_xm'" in message
    assert "did you mean 'base_x_m'" in message


def test_unknown_key_inside_a_drake_config(tmp_path):
    message = _load_error(tmp_path, "  width: 640", "  widht: 640")
    assert "unknown key 'camera.widht'" in message


def test_unknown_item_suggests_close_names(tmp_path):
    message = _load_error(tmp_path, "    - name: crayola_24_ct", "    - name: crayola_24")
    assert "bin_contents.bin_H[1].name" in message
    assert "'crayola_24'" in message
    assert "crayola_24_ct" in message.split("did you mean", 1)[1]


def test_unknown_bin(tmp_path):
    message = _load_error(tmp_path, "  bin_I:", "  bin_Z:")
    assert "bin_contents.bin_Z: unknown bin 'bin_Z'" in message


def test_unknown_target_bin(tmp_path):
    message = _load_error(tmp_path, "  bin: bin_H", "  bin: bin_h")
    assert "target.bin: unknown bin 'bin_h'" in message
    assert "did you mean 'bin_H'" in message


def test_negative_voxel_size(tmp_path):
    message = _load_error(tmp_path, "  voxel_size_m: 0.005", "  voxel_size_m: -0.005")
    assert "map.voxel_size_m must be in [0.001, 0.01] m, got -0.005" in message


def test_zero_camera_height(tmp_path):
    message = _load_error(tmp_path, "  height: 480", "  height: 0")
    assert "camera.height must be > 0, got 0" in message


def test_target_not_in_its_bin(tmp_path):
    message = _load_error(tmp_path, "  bin: bin_H", "  bin: bin_G")
    assert "target.item 'cherokee_easy_tee_shirt' is not in its bin" in message
    assert "bin_contents.bin_G holds ['i_am_a_bunny_book']" in message


def test_too_many_items_for_a_bin(tmp_path):
    many = "    - name: dove_beauty_bar\n" * (MAX_ITEMS_PER_BIN + 1)
    message = _load_error(tmp_path, "    - name: dove_beauty_bar\n", many)
    assert f"bin_contents.bin_I: too many items for a bin: {MAX_ITEMS_PER_BIN + 1}" in message


def test_items_too_large_for_the_floor_of_a_bin(tmp_path):
    # Socks (0.26 x 0.23) and a mailer (0.305 x 0.255) cover more than the side bin's floor allows.
    crowd = "    - name: hanes_tube_socks\n    - name: scotch_bubble_mailer\n"
    message = _load_error(tmp_path, "    - name: dove_beauty_bar\n", crowd)
    assert "bin_contents.bin_I: too many items for a bin: their footprints cover" in message


def test_item_pose_outside_its_bin(tmp_path):
    message = _load_error(
        tmp_path, "translation: [0.0, 0.0, -0.108]", "translation: [0.0, 0.0, -0.308]"
    )
    assert "bin_contents.bin_G[0].X_BinItem.translation [0.0, 0.0, -0.308] lies outside" in message


def test_wrong_scalar_type_names_the_field(tmp_path):
    message = _load_error(tmp_path, "  base_x_m: 1.15", "  base_x_m: far")
    assert "'robot.base_x_m' must be a number, got 'far'" in message


def test_a_scalar_where_a_mapping_belongs(tmp_path):
    message = _load_error(tmp_path, "robot:\n", "robot: 3\nstance:\n")
    assert "'robot' must be a mapping of base_x_m, base_y_m, base_yaw_deg; got 3" in message


def test_omitted_fields_take_their_defaults(tmp_path):
    path = _write_variant(tmp_path, "  voxel_size_m: 0.005\n", "")
    assert load_scenario(path).map.voxel_size_m == pytest.approx(0.005)


def test_gl_renderer_is_refused(tmp_path):
    message = _load_error(
        tmp_path, "  renderer_class: RenderEngineVtk", "  renderer_class: RenderEngineGl"
    )
    assert "camera.renderer_class must be 'RenderEngineVtk'" in message


def test_missing_file_and_invalid_yaml(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read scenario"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario_text("name: [unclosed", source="broken.yaml")
    with pytest.raises(ScenarioError, match="must be a YAML mapping"):
        load_scenario_text("- just\n- a list\n", source="list.yaml")


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_the_readme_scenario_example_loads():
    readme = Path(__file__).resolve().parents[1] / "README.md"
    if not readme.is_file():
        pytest.skip("README.md is not beside the tests (installed package)")
    section = readme.read_text().split("## The scenario format", 1)[1]
    example = section.split("```yaml\n", 1)[1].split("```", 1)[0]
    scenario = load_scenario_text(example, source="README.md")
    assert scenario.target.item == "cherokee_easy_tee_shirt"
    assert [item.name for item in scenario.bin_contents["bin_H"]] == [
        "cherokee_easy_tee_shirt",
        "crayola_24_ct",
    ]


def test_sensor_faults_load_and_default_to_off(tmp_path):
    assert not load_scenario(default_scenario_path()).faults.any_active()
    path = tmp_path / "faults.yaml"
    path.write_text(
        DEFAULT_TEXT
        + "\nfaults:\n  dropped_frame_probability: 0.3\n  depth_noise_k_per_m: 0.0016\n"
        "  calibration_rpy_deg: [0.0, 0.5, 0.0]\n"
    )
    faults = load_scenario(path).faults
    assert faults.dropped_frame_probability == 0.3 and faults.depth_noise_k_per_m == 0.0016
    assert faults.calibration_rpy_deg == [0.0, 0.5, 0.0] and faults.missing_depth_fraction == 0


def test_bad_sensor_fault_is_named(tmp_path):
    path = tmp_path / "faults.yaml"
    path.write_text(DEFAULT_TEXT + "\nfaults:\n  dropped_frame_probability: 1.5\n")
    with pytest.raises(ScenarioError, match=r"faults.dropped_frame_probability must be in \[0, 1"):
        load_scenario(path)
    path.write_text(DEFAULT_TEXT + "\nfaults:\n  drop_probability: 0.3\n")
    with pytest.raises(ScenarioError, match="unknown key 'faults.drop_probability'"):
        load_scenario(path)


def test_the_order_lists_the_target_bins_contents(tmp_path):
    scenario = load_scenario(default_scenario_path())
    expected = sorted(item_by_name(item.name).label for item in scenario.bin_contents["bin_H"])
    assert scenario.allowed_labels == expected
    assert scenario.target_label in scenario.allowed_labels
    unlisted = load_scenario(
        _write_variant(tmp_path, "  bin: bin_H\n", "  bin: bin_H\n  contents_listed: false\n")
    )
    assert unlisted.allowed_labels is None
