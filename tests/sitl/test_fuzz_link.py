"""Hostile and broken MAVLink input during real flights (issue 14): a man in the middle on the
link (tests/sitl/udp_mitm.py) injects random bytes, truncated frames, frames with a broken CRC,
MAVLink 1 and 2 frames of unknown message ids, valid frames with out-of-range fields and a flood
(tests/sitl/fuzz_frames.py) toward the stub and toward the signing relay, from their real
peer's address, while MAVSDK flies a survey through it. The stub and the relay must stay up with
bounded memory, log no traceback, and the flight must reach every waypoint.

SEED fixes every injected byte: a failure reproduces with the same seed (the timing of the
injections against the flight is the machine's).
"""

from __future__ import annotations

import asyncio
import random
import socket
from pathlib import Path

import pytest
from fuzz_frames import (
    HOSTILE_COMPONENT,
    HOSTILE_SYSTEM,
    VEHICLE,
    bad_crc,
    encoder,
    pack,
    random_bytes,
    toward_vehicle,
    truncated,
    unknown_v1,
    unknown_v2,
)
from fuzz_injector import Injector, PeakRss
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import (
    REPO_ROOT,
    closest_m,
    fly_and_track,
    free_udp_port,
    lawnmower,
    mavsdk_autopilot,
    mission_plan,
    stub_process,
    wait_healthy,
)
from udp_mitm import UdpMitm

from companion.config import load_mission, with_overrides
from companion.fieldlog import read_field_log
from companion.flight.options import FlightOptions
from companion.flight.runner import fly
from companion.link.key_file import generate_key, write_key_file
from companion.link.process import SigningRelay

pytestmark = pytest.mark.sitl

SEED = 14
SURVEY_M = 120.0  # 5 x 5 waypoints at 30 m: a short survey keeps the file under two minutes
SPEEDUP = "20"
MAX_RSS_GROWTH_MIB = 25.0
FLIGHT_TIMEOUT_S = 60.0
CRASH_MARKERS = ("Traceback", "Exception in callback", "Error:")


def assert_no_crash(log_path: Path) -> None:
    """The process said nothing that marks an unhandled exception."""
    text = log_path.read_text(errors="replace")
    for marker in CRASH_MARKERS:
        assert marker not in text, f"{marker!r} in {log_path.name}:\n{text[-3000:]}"


async def test_stub_flies_on_through_hostile_ground_station_frames(tmp_path: Path) -> None:
    """The stub (a real process) flies the survey with MAVSDK while the MITM injects toward it
    from MAVSDK's own address: ~200 datagrams/s of every category and a 3,000-datagram flood."""
    waypoints = lawnmower(width_m=SURVEY_M, height_m=SURVEY_M)
    mavsdk_port = free_udp_port()
    log_path = tmp_path / "stub.log"
    hostile = encoder(HOSTILE_SYSTEM, HOSTILE_COMPONENT)
    with UdpMitm(b=("127.0.0.1", mavsdk_port)) as mitm, stub_process(
            log_path, "--connect", f"udpout:127.0.0.1:{mitm.a_port}", "--speedup", SPEEDUP,
            "--log-level", "WARNING") as proc:
        async with mavsdk_autopilot(mavsdk_port) as system:
            mission, telemetry = MissionAsync(system), TelemetryAsync(system)
            await wait_healthy(telemetry)
            await mission.set_return_to_launch_after_mission(False)
            mitm.wait_peer("a")
            with PeakRss(proc.pid) as rss, Injector(mitm, "a", toward_vehicle(hostile),
                                                    seed=SEED) as fuzz:
                async with asyncio.timeout(30):
                    await mission.upload_mission(mission_plan(waypoints))

                async def start() -> None:
                    await ActionAsync(system).arm()
                    await mission.start_mission()
                    fuzz.flood()

                positions, reached = await fly_and_track(start, mission, telemetry,
                                                         len(waypoints), FLIGHT_TIMEOUT_S)
                assert fuzz.flooded.is_set()
        assert proc.poll() is None, "the stub died"
    assert [current for current, _ in reached][-1] == len(waypoints)
    for i, wp in enumerate(waypoints):
        assert closest_m(wp, positions) < 3.0, f"waypoint {i} never reached"
    categories = {name for name in fuzz.counts if not name.startswith("flood:")}
    assert categories == set(toward_vehicle(hostile)), fuzz.counts
    assert sum(fuzz.counts.values()) > 3000
    assert rss.growth_mib < MAX_RSS_GROWTH_MIB, f"stub RSS grew {rss.growth_mib:.1f} MiB"
    assert_no_crash(log_path)


def spoofed_vehicle_frames(rng: random.Random, key: bytes,
                           captured: list[bytes]) -> dict[str, object]:
    """Frames toward the relay as if from the vehicle: unsigned, wrongly signed, replayed,
    damaged, unknown ids; each must be dropped (none reaches MAVSDK)."""
    unsigned = encoder(*VEHICLE)
    forger = encoder(*VEHICLE, key=generate_key())

    def lies(mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
        return rng.choice([
            mav.statustext_encode(mavlink.MAV_SEVERITY_EMERGENCY, b"spoofed: battery failsafe",
                                  0, 0),
            mav.heartbeat_encode(2, 12, 0, 0x05040000, 4, 3),  # "landed, in RTL"
            mav.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 0),
            mav.mission_current_encode(9999),
        ])

    def replay(_rng: random.Random) -> bytes:
        return rng.choice(captured) if captured else random_bytes(rng)

    def damaged(_rng: random.Random) -> bytes:
        frame = rng.choice(captured) if captured else pack(unsigned, lies(unsigned))
        return truncated(rng, frame) if rng.random() < 0.5 else bad_crc(rng, frame)

    return {
        "random_bytes": random_bytes,
        "damaged": damaged,
        "unknown_v1": lambda r: unknown_v1(r, VEHICLE),
        "unknown_v2": lambda r: unknown_v2(r, VEHICLE),
        "unsigned": lambda r: pack(unsigned, lies(unsigned)),
        "bad_signature": lambda r: pack(forger, lies(forger)),
        "replay": replay,
    }


def random_sources(rng: random.Random) -> bytes:
    """An unsigned frame of an unknown id from a random system/component (a flood of them
    makes a new (reason, source, message) for every frame)."""
    return unknown_v2(rng, (rng.randint(0, 255), rng.randint(0, 255)))


async def test_signed_flight_flies_on_through_hostile_frames_at_the_relay(
        tmp_path: Path) -> None:
    """A signed stub (``--require-signed``) behind the relay; one MITM between MAVSDK and the
    relay injects toward the relay as MAVSDK (the relay signs what parses, so the stub must
    refuse it), one between the relay and the stub injects toward the relay as the vehicle
    (unsigned, forged, replayed, damaged; dropped by the relay), and a foreign sender writes to
    the relay's loopback port. The companion's survey completes, the relay counts the garbage."""
    key_file = write_key_file(tmp_path / "uav.key", generate_key())
    key = key_file.read_bytes()
    vehicle_port = free_udp_port()
    stub_log, log_path = tmp_path / "stub.log", tmp_path / "f.jsonl"
    mission = with_overrides(load_mission(REPO_ROOT / "missions" / "paper.yaml"),
                             {"survey.width_m": SURVEY_M, "survey.height_m": SURVEY_M,
                              "simulation.seed": 7})
    o = mission.origin
    captured: list[bytes] = []

    def capture(side: str, data: bytes) -> None:
        if side == "b" and len(captured) < 200:  # the stub's signed frames
            captured.append(data)

    rng = random.Random(SEED)
    hostile = encoder(HOSTILE_SYSTEM, HOSTILE_COMPONENT)
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign.bind(("127.0.0.1", 0))
    with stub_process(stub_log, "--connect", f"udpin:127.0.0.1:{vehicle_port}", "--home",
                      f"{o.lat_deg},{o.lon_deg},{o.alt_m}", "--speedup", SPEEDUP,
                      "--signing-key", str(key_file), "--require-signed",
                      "--log-level", "ERROR") as stub, \
            UdpMitm(b=("127.0.0.1", vehicle_port), tap=capture) as vehicle_side:
        async with SigningRelay(f"udpout://127.0.0.1:{vehicle_side.a_port}", key_file,
                                require_signed=True) as relay:
            relay_pid = relay._proc.pid if relay._proc else 0
            with UdpMitm(b=("127.0.0.1", relay.ready["gcs_side_port"])) as gcs_side:
                options = FlightOptions(url=f"udpout://127.0.0.1:{gcs_side.a_port}",
                                        log_path=log_path, strategy="CUM", reference="DRL",
                                        mission_timeout_s=FLIGHT_TIMEOUT_S,
                                        link_events=relay.report)
                flight = asyncio.create_task(fly(mission, options, lambda _: None))
                while vehicle_side.peer("a") is None:
                    assert not flight.done(), flight.result()
                    await asyncio.sleep(0.05)
                as_vehicle = spoofed_vehicle_frames(rng, key, captured)
                with PeakRss(relay_pid) as relay_rss, PeakRss(stub.pid) as stub_rss, \
                        Injector(gcs_side, "b", toward_vehicle(hostile), seed=SEED,
                                 rate_hz=100) as from_gcs, \
                        Injector(vehicle_side, "a", as_vehicle, seed=SEED + 2, rate_hz=100,
                                 flood_generators={"random_sources": random_sources}
                                 ) as from_vehicle, \
                        Injector(lambda d: foreign.sendto(d, ("127.0.0.1",
                                                          relay.ready["gcs_side_port"])),
                                 "b", {"random_bytes": random_bytes}, seed=SEED + 4,
                                 rate_hz=20) as from_foreign:
                    while not log_path.exists() or b'"armed"' not in log_path.read_bytes():
                        assert not flight.done(), flight.result()
                        await asyncio.sleep(0.1)
                    from_gcs.flood()
                    from_vehicle.flood()
                    summary = await flight
                assert relay._proc is not None
                assert relay._proc.returncode is None, "the relay died"
        assert stub.poll() is None, "the stub died"
    foreign.close()
    log = read_field_log(log_path)
    assert summary.measurements == len(log.measurements) == 25
    stats = relay.stopped
    assert stats is not None
    assert stats["foreign"] >= from_foreign.counts["random_bytes"] // 2
    assert stats["bad_frames"] > 0
    assert stats["unsignable"] > 0
    assert {"unsigned", "bad_signature", "replay"} <= set(stats["rejected"]), stats
    # the steady stream arrives whole; of the flood, what the relay's socket buffer held
    steady = sum(from_vehicle.counts[name] for name in ("unsigned", "bad_signature", "replay"))
    assert sum(stats["rejected"].values()) >= steady
    for name, rss in (("relay", relay_rss), ("stub", stub_rss)):
        assert rss.growth_mib < MAX_RSS_GROWTH_MIB, f"{name} RSS grew {rss.growth_mib:.1f} MiB"
    rejected = [e for e in log.events if e.name == "link_rejected"]
    assert 0 < len(rejected) < 2000, len(rejected)
    assert any(e.detail["message"] == "*" for e in rejected)  # the flood passed the key cap
    assert_no_crash(stub_log)

