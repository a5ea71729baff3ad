"""$SITL_STUB_MAX_SPEEDUP: the loaded CI run's cap on the stub's speedup, the same in the stub's
clock and in the companion's StubProcess (so the companion's time scale is the stub's)."""

from __future__ import annotations

import pytest

from companion.flight.stub_process import SPEEDUP_CAP_ENV, stub_speedup
from sitl_stub.clock import CAP_ENV, SimClock


def test_the_cap_is_the_same_on_both_sides(monkeypatch: pytest.MonkeyPatch) -> None:
    assert CAP_ENV == SPEEDUP_CAP_ENV
    monkeypatch.delenv(CAP_ENV, raising=False)
    assert SimClock(50.0).speedup == stub_speedup(50.0) == 50.0
    monkeypatch.setenv(CAP_ENV, "20")
    assert SimClock(50.0).speedup == stub_speedup(50.0) == 20.0
    assert SimClock(10.0).speedup == stub_speedup(10.0) == 10.0  # slower ones run as asked


def test_the_capped_clock_runs_at_the_cap(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CAP_ENV, "20")
    wall = iter([0.0, 2.0])
    clock = SimClock(50.0, wall_s=lambda: next(wall))
    assert clock.t_sim_s() == 40.0  # 2 wall seconds at 20x
