"""A stub flight replaying SigMF IQ made from the channel model gives the estimates of the same
flight with the simulated driver, and its IQ recorded on the way (``--record-iq``) replays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sigmf.sigmffile import SigMFFile
from test_companion_fly import fly_stub, paper_mission

from companion.fieldlog import read_field_log
from companion.radio import make_driver
from companion.radio.driver import RadioContext
from companion.radio.recorder import IqRecorder

pytestmark = pytest.mark.sitl

FS_HZ = 1.0e6
CAL_DB = -10.0
BLOCK = 16 * 1024


def write_tones(base: Path, powers_dbfs: list[float]) -> None:
    """One capture per reading: a 25 kHz tone of each power, with a floor 60 dB under it."""
    rng = np.random.default_rng(0)
    t = np.arange(BLOCK) / FS_HZ
    with base.with_suffix(".sigmf-data").open("wb") as f:
        for p in powers_dbfs:
            floor = 10 ** ((p - 60) / 20) * (rng.normal(size=BLOCK) + 1j * rng.normal(size=BLOCK))
            f.write((10 ** (p / 20) * np.exp(2j * np.pi * 25e3 * t) + floor).astype("<c8")
                    .tobytes())
    meta = SigMFFile(data_file=str(base.with_suffix(".sigmf-data")),
                     global_info={"core:datatype": "cf32_le", "core:sample_rate": FS_HZ})
    for i in range(len(powers_dbfs)):
        meta.add_capture(i * BLOCK, metadata={"core:frequency": 2.4e9})
    meta.tofile(str(base.with_suffix(".sigmf-meta")))


def final_estimates(log_path: Path) -> dict[tuple[str, str], np.ndarray]:
    log = read_field_log(log_path)
    last = max(e.measurement_index for e in log.estimates)
    return {(e.strategy, e.reference): np.array([e.east_m, e.north_m, e.up_m], dtype=float)
            for e in log.estimates if e.measurement_index == last and e.ok}


async def test_sigmf_replay_flight_matches_the_simulated_flight(tmp_path: Path) -> None:
    mission = paper_mission()
    await fly_stub(mission, tmp_path / "simulated.jsonl")
    simulated = read_field_log(tmp_path / "simulated.jsonl")
    assert len(simulated.measurements) == 121
    write_tones(tmp_path / "flight", [m.rssi_dbm - CAL_DB for m in simulated.measurements])

    radio = mission.radio
    context = RadioContext(channel=radio.channel(), target_enu_m=radio.simulated_target_enu_m,
                           seed=0)
    replay = make_driver("sigmf", {"path": str(tmp_path / "flight"), "bandwidth_hz": 200e3,
                                   "calibration_db": CAL_DB}, context)
    recorder = IqRecorder(replay, tmp_path / "iq", "replayed")  # what --record-iq does
    await fly_stub(mission, tmp_path / "replayed.jsonl", radio=recorder)
    replayed = read_field_log(tmp_path / "replayed.jsonl")
    np.testing.assert_allclose([m.range_m for m in replayed.measurements],
                               [m.range_m for m in simulated.measurements], atol=0.5)
    expected, got = final_estimates(tmp_path / "simulated.jsonl"), final_estimates(
        tmp_path / "replayed.jsonl")
    # the flight's IQ recording replays to the logged readings
    again = make_driver("sigmf", {"path": str(tmp_path / "iq" / "replayed")}, context)
    logged = [m.rssi_dbm for m in replayed.measurements]
    assert [(await again.read((0, 0, 0), 1, 0.0)).rssi_dbm for _ in logged] == pytest.approx(
        logged, abs=1e-6)
    # Two stub flights pass each waypoint up to ~2.5 m apart, which moves the estimators that
    # use a few anchors (FMLM, CHLM, CLS) by metres whatever the radio; CUM uses every reading.
    for key in (("CUM", "DRL"), ("CUM", "SRL")):
        assert np.linalg.norm(got[key] - expected[key]) < 0.5, key
