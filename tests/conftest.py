"""Shared fixtures: one small ``shelfpick look`` whose outputs several test files inspect."""

import subprocess
import sys
from pathlib import Path

import pytest

from shelfpick.scenarios.schema import default_scenario_path


def _shelfpick_command() -> list[str]:
    """Returns the argv prefix that runs the ``shelfpick`` console script of this interpreter."""
    script = Path(sys.executable).with_name("shelfpick")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "shelfpick.scenarios.cli"]


def small_scenario_text(settle_time_s: float = 0.4, width: int = 320, height: int = 240) -> str:
    """Returns the default scenario with a small camera and a short settle."""
    text = default_scenario_path().read_text()
    replacements = {
        "  width: 640": f"  width: {width}",
        "  height: 480": f"  height: {height}",
        "settle_time_s: 1.0": f"settle_time_s: {settle_time_s}",
    }
    for old, new in replacements.items():
        assert old in text, f"the default scenario no longer contains {old!r}"
        text = text.replace(old, new, 1)
    return text


@pytest.fixture(scope="session")
def shelfpick_argv() -> list[str]:
    """The argv prefix that runs the ``shelfpick`` console script of this interpreter."""
    return _shelfpick_command()


@pytest.fixture(scope="session")
def small_run(tmp_path_factory) -> dict:
    """Runs ``shelfpick look`` once on a small copy of the default scenario.

    Returns:
        ``{"out": output dir, "scenario": scenario path, "completed": CompletedProcess}``.
    """
    directory = tmp_path_factory.mktemp("small_run")
    scenario_path = directory / "small.yaml"
    scenario_path.write_text(small_scenario_text())
    out = directory / "out"
    completed = subprocess.run(
        [*_shelfpick_command(), "look", str(scenario_path), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    return {"out": out, "scenario": scenario_path, "completed": completed}
