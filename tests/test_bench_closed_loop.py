"""The closed-loop benchmark's bookkeeping: exclusive part times and the paths it compares."""
from __future__ import annotations

import pytest

from benchmarks import bench_closed_loop as bench


def test_part_timer_counts_a_nested_part_only_in_the_inner_one(monkeypatch):
    clock = iter([0.0, 1.0, 4.0, 10.0])  # reset starts at 0, camera runs 1..4 inside it, reset ends at 10
    monkeypatch.setattr(bench.time, "process_time", lambda: next(clock))
    timer = bench.PartTimer()
    camera = timer.wrap("camera", lambda: "image")
    reset = timer.wrap("reset", lambda: camera())
    assert reset() == "image"
    assert timer.seconds["camera"] == pytest.approx(3.0) and timer.seconds["reset"] == pytest.approx(7.0)
    assert sum(timer.seconds.values()) == pytest.approx(10.0)  # nothing counted twice
    timer.reset()
    assert not any(timer.seconds.values())


def test_paths_compare_the_loop_before_with_on_demand_and_lockstep():
    p = bench.paths((5, 10))
    assert list(p) == ["before", "on_demand", "lockstep5", "lockstep10"]
    assert p["before"] == {"camera": "recorded", "lockstep": 1}
    assert p["on_demand"] == {"lockstep": 1} and p["lockstep10"] == {"lockstep": 10}
    assert "before" not in bench.paths((10,), before=False)
