"""Wall time of a run split by stage (rendering, FCN, fusion, ...), for ``bench/pick_profile.py``.

The systems mark their work with ``with stage("fcn"):``. While no :class:`StageTimes` is
recording, :func:`stage` returns a shared do-nothing context manager, so the marks cost a function
call. While one records, each stage's time is *exclusive*: a stage entered inside another (the
FCN evaluated from the fusion's update, the target segment from the controller's) pauses the
outer one, so the stages add up to the marked time and nothing is counted twice. An
``inclusive`` stage (output writing) keeps everything evaluated inside it (a last publish of the
map visualizer) as its own. What is not inside any stage (the physics step, Drake's own event
dispatch and C++ systems) is what the caller's total leaves over.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time

_ACTIVE: StageTimes | None = None


@dataclasses.dataclass
class StageTimes:
    """Exclusive wall seconds and call counts per stage name."""

    seconds: dict[str, float] = dataclasses.field(default_factory=dict)
    calls: dict[str, int] = dataclasses.field(default_factory=dict)
    _stack: list[str] = dataclasses.field(default_factory=list)
    _inclusive: list[bool] = dataclasses.field(default_factory=list)
    _mark: float = 0.0

    def total_s(self) -> float:
        """The time spent inside any stage."""
        return sum(self.seconds.values())

    def _charge(self, now: float) -> None:
        if self._stack:
            name = self._stack[-1]
            self.seconds[name] = self.seconds.get(name, 0.0) + now - self._mark
        self._mark = now

    def enter(self, name: str, inclusive: bool = False) -> None:
        self._charge(time.perf_counter())
        if any(self._inclusive):
            name, inclusive = self._stack[-1], False  # charged to the enclosing inclusive stage
        else:
            self.calls[name] = self.calls.get(name, 0) + 1
        self._stack.append(name)
        self._inclusive.append(inclusive)

    def exit(self) -> None:
        self._charge(time.perf_counter())
        self._stack.pop()
        self._inclusive.pop()


class _Stage:
    __slots__ = ("_inclusive", "_name", "_times")

    def __init__(self, times: StageTimes, name: str, inclusive: bool):
        self._times, self._name, self._inclusive = times, name, inclusive

    def __enter__(self):
        self._times.enter(self._name, self._inclusive)
        return self

    def __exit__(self, *exc):
        self._times.exit()
        return False


_NO_STAGE = contextlib.nullcontext()


def stage(name: str, inclusive: bool = False):
    """A context manager charging the time inside it to ``name`` while a recording runs
    (``inclusive``: with the stages entered inside it)."""
    if _ACTIVE is None:
        return _NO_STAGE
    return _Stage(_ACTIVE, name, inclusive)


@contextlib.contextmanager
def recording():
    """Records the stages entered inside the ``with`` block; yields the :class:`StageTimes`.

    Raises:
        RuntimeError: when a recording is already running (they would share the marks).
    """
    global _ACTIVE
    if _ACTIVE is not None:
        raise RuntimeError("a stage recording is already running")
    _ACTIVE = StageTimes()
    try:
        yield _ACTIVE
    finally:
        _ACTIVE = None


__all__ = ["StageTimes", "recording", "stage"]
