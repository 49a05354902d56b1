"""The stage timer: exclusive times of nested stages, inclusive stages, no cost when idle."""

import pytest

from shelfpick import stage_timer
from shelfpick.stage_timer import recording, stage


class _Clock:
    """A perf_counter stand-in that moves only when told (no timing in the assertions)."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch):
    fake = _Clock()
    monkeypatch.setattr(stage_timer.time, "perf_counter", fake)
    return fake


def test_a_nested_stage_pauses_the_outer_one(clock):
    with recording() as times:
        with stage("fusion"):
            clock.now += 2.0
            with stage("fcn"):
                clock.now += 5.0
            clock.now += 2.0
        clock.now += 7.0  # outside every stage: not counted
        with stage("fcn"):
            clock.now += 1.0
    assert times.calls == {"fusion": 1, "fcn": 2}
    assert times.seconds == {"fusion": pytest.approx(4.0), "fcn": pytest.approx(6.0)}
    assert times.total_s() == pytest.approx(10.0)


def test_an_inclusive_stage_keeps_what_runs_inside_it(clock):
    with recording() as times:
        with stage("output_writing", inclusive=True):
            clock.now += 2.0
            with stage("visualization"):
                clock.now += 3.0
        with stage("visualization"):
            clock.now += 1.0
    assert times.calls == {"output_writing": 1, "visualization": 1}
    assert times.seconds == {"output_writing": pytest.approx(5.0),
                             "visualization": pytest.approx(1.0)}


def test_without_a_recording_stages_are_free_and_recordings_do_not_nest():
    assert stage("fcn") is stage("fusion")  # the shared do-nothing context
    with recording():
        with pytest.raises(RuntimeError, match="already running"):
            with recording():
                pass
    assert stage_timer._ACTIVE is None
