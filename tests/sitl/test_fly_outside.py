"""An emitter outside the survey, flown for real: `companion fly --sitl-stub` (MAVSDK over
loopback UDP to a sitl_stub child process) with ML-CH primary and the active search. The
survey's readings make ML-CH find the emitter outside, the search re-plans there within the
geofence instead of being held inside the survey, and the pattern ends near the emitter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.cli import main
from companion.config import load_mission, with_overrides
from companion.fieldlog import read_field_log

pytestmark = pytest.mark.sitl

REPO = Path(__file__).resolve().parents[2]
TARGET = (150.0, -110.0, 0.0)  # 110 m south of the 300 x 300 m survey


def test_active_search_goes_to_an_emitter_outside_the_survey(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mission = with_overrides(load_mission(REPO / "missions" / "realistic.yaml"), {
        "radio.simulated_target_enu_m": TARGET, "radio.shadowing_sigma_db": 1.0,
        "radio.shadowing_decorrelation_m": 0.0,
        "radio.truth": {"exponent": 3.0, "pl0_db": 20.0}, "radio.sample_rate_hz": 10.0,
        "search.mode": "active", "search.trigger_error_m": 10.0,
        "flight.max_distance_from_home_m": 450.0})
    mission_path = tmp_path / "outside.yaml"
    mission_path.write_text(yaml.safe_dump(mission.model_dump(mode="json")))
    log_path = tmp_path / "flight.jsonl"
    assert main(["fly", str(mission_path), "--sitl-stub", "--speedup", "20",
                 "--log", str(log_path)]) == 0
    out = capsys.readouterr().out
    log = read_field_log(log_path)
    (replanned,) = [e for e in log.events if e.name == "search_replanned"]
    assert replanned.detail["outside"] == "S"
    assert replanned.detail["predicted_by"] == "fit"
    assert "outside the survey, towards S" in out
    pattern = np.array(replanned.detail["waypoints_enu_m"])
    home = np.zeros(2)  # the stub starts at the mission origin
    # centred south of the survey and reaching well beyond its edge: not clipped into it
    assert replanned.detail["estimate_enu_m"][1] < 0.0
    assert pattern[:, 1].min() < -50.0
    assert np.linalg.norm(pattern[:, :2] - home, axis=1).max() <= 450.0 + 1e-6
    (complete,) = [e for e in log.events if e.name == "survey_complete"]
    assert complete.detail["search"] == "pattern"  # no fall back to the lawnmower
    final = [e for e in log.estimates if e.primary][-1]
    assert (final.strategy, final.east_m is not None) == ("ML-CH", True)
    assert np.hypot(final.east_m - TARGET[0], final.north_m - TARGET[1]) < 10.0
