"""What `companion analyze FLIGHT.csv` (no mission) says about the emitter, on the logs of the
issue that brought the bounded region (issue 23): inside the survey a bounded radius that
holds the truth; 130 m beyond its north edge "outside, towards N" and no radius (it printed a
172 km radius and "converging"); readings that do not fall off with distance, one line that
says the emitter may lie far outside."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.analysis.importers import import_log
from companion.analysis.replay import Replay, replay_log
from companion.analysis.summary import replay_result
from companion.analysis.synthetic import SyntheticFlight, write_flight_csv
from companion.errors import FieldLogError
from companion.geo import GeoOrigin, enu_to_wgs84, wgs84_to_enu
from companion.result import Result

SYNTHETIC_ORIGIN = GeoOrigin(lat_deg=35.7275, lon_deg=-78.696, alt_m=100.0)


def _result(path: Path) -> tuple[Replay, Result]:
    replay = replay_log(import_log(path, None, None), strategies=("ML-CH",))
    return replay, replay_result(replay)


def test_an_emitter_inside_gets_a_bounded_radius_that_holds_it(tmp_path: Path) -> None:
    flight = write_flight_csv(tmp_path / "inside.csv", exponent=4.0, sigma_db=7.0,
                              decorrelation_m=30.0)
    replay, result = _result(flight.path)
    assert result.state in ("converging", "held")
    truth = _truth_enu_m(flight, replay)
    error = float(np.hypot(result.east_m - truth[0], result.north_m - truth[1]))
    assert result.radius_95_m is not None
    assert error <= result.radius_95_m <= 200.0


def test_an_emitter_beyond_the_north_edge_is_outside_towards_north(tmp_path: Path) -> None:
    flight = write_flight_csv(tmp_path / "far.csv", target_enu_m=(200.0, 530.0, 0.0), seed=3)
    _, result = _result(flight.path)
    assert (result.state, result.towards) == ("outside", "N")
    assert (result.radius_95_m, result.ellipse_95) == (None, None)
    assert "95 %: not bounded, outside the survey" in result.record()["text"]


def test_readings_that_do_not_fall_off_say_the_emitter_may_be_far(tmp_path: Path) -> None:
    flight = write_flight_csv(tmp_path / "flat.csv", exponent=0.0, sigma_db=6.0)
    with pytest.raises(FieldLogError, match="the emitter may lie far outside it"):
        _result(flight.path)


def _truth_enu_m(flight: SyntheticFlight, replay: Replay) -> np.ndarray:
    """The synthetic emitter (ENU about the synthetic flight's origin, write_flight_csv's
    default) in the replay's frame (the track's own origin)."""
    lat, lon, alt = enu_to_wgs84(np.asarray(flight.target_enu_m), SYNTHETIC_ORIGIN)
    return wgs84_to_enu(lat, lon, alt, replay.origin)
