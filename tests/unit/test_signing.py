"""MAVLink 2 signing (companion.link.signing) against pymavlink's own signer and checker as the
oracle, and the key files on a real file system."""

from __future__ import annotations

import itertools
import os
import stat
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.cli import main
from companion.config import parse_mission
from companion.errors import ConfigError
from companion.link.key_file import KEY_BYTES, generate_key, read_key_file, write_key_file
from companion.link.relay import MAX_REPORT_KEYS, RejectionReport
from companion.link.signing import (
    NEW_STREAM_WINDOW_S,
    TICKS_PER_S,
    SigningClock,
    Verifier,
    sign_frame,
    signature_of,
    timestamp_now,
)
from companion.link.transport import LinkUrl, open_transport

KEY = bytes(range(32))


def heartbeat(mav: mavlink.MAVLink) -> bytes:
    return mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)


def command(mav: mavlink.MAVLink, arm: float = 1.0) -> bytes:
    return mav.command_long_encode(1, 1, 400, 0, arm, 0, 0, 0, 0, 0, 0).pack(mav)


def pymavlink_signer(key: bytes, link_id: int = 3, timestamp: int = 10**12) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return mav


def pymavlink_checker(key: bytes) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None)
    mav.signing.secret_key = key
    mav.robust_parsing = True
    return mav


def test_our_signature_is_pymavlinks() -> None:
    """The same frame, link id and timestamp signed by pymavlink and by sign_frame from the
    unsigned form: byte for byte the same."""
    signed_by_pymavlink = command(pymavlink_signer(KEY, link_id=3, timestamp=123_456_789))
    unsigned = command(mavlink.MAVLink(None, srcSystem=245, srcComponent=190))
    assert sign_frame(unsigned, KEY, 3, 123_456_789) == signed_by_pymavlink


def test_pymavlink_accepts_our_signed_frames_and_rejects_another_key() -> None:
    unsigned = heartbeat(mavlink.MAVLink(None, srcSystem=7, srcComponent=1))
    ts = timestamp_now()
    frame = sign_frame(unsigned, KEY, 0, ts)
    assert frame is not None
    msgs = pymavlink_checker(KEY).parse_buffer(frame)
    assert [type(m) for m in msgs] == [mavlink.MAVLink_heartbeat_message]
    assert msgs[0]._signed
    other = pymavlink_checker(bytes(32 * [9])).parse_buffer(frame)
    assert all(isinstance(m, mavlink.MAVLink_bad_data) for m in other)


def test_a_mavlink1_frame_is_signed_as_mavlink2() -> None:
    v1 = mavlink.MAVLink(None, srcSystem=3, srcComponent=4)
    frame = v1.heartbeat_encode(6, 8, 0, 0, 4).pack(v1, force_mavlink1=True)
    signed = sign_frame(frame, KEY, 1, timestamp_now())
    assert signed is not None
    (msg,) = pymavlink_checker(KEY).parse_buffer(signed)
    assert isinstance(msg, mavlink.MAVLink_heartbeat_message)
    assert (msg.get_srcSystem(), msg.get_srcComponent(), msg.type) == (3, 4, 6)


def test_verifier_accepts_pymavlinks_frames_and_names_each_rejection() -> None:
    clock = SigningClock()
    signer = pymavlink_signer(KEY, timestamp=clock.last)
    verifier = Verifier(KEY, clock)
    first, second = command(signer), command(signer)
    assert verifier.check(first) == "ok"
    assert verifier.check(second) == "ok"
    assert verifier.check(first) == "replay"  # captured and sent again
    assert verifier.check(second) == "replay"
    assert verifier.check(command(mavlink.MAVLink(None, 245, 190))) == "unsigned"
    assert verifier.check(command(pymavlink_signer(bytes(32)))) == "bad_signature"
    tampered = bytearray(command(signer))
    tampered[14] ^= 0x01  # one payload bit: the CRC would catch it, the signature must too
    assert verifier.check(bytes(tampered)) == "bad_signature"


def test_a_forged_frame_does_not_move_the_stream() -> None:
    """A frame with the right stream and a far-future timestamp but a wrong signature must not
    lock the stream out (pymavlink's own checker moves the timestamp before checking)."""
    clock = SigningClock()
    verifier = Verifier(KEY, clock)
    future = command(pymavlink_signer(b"\x01" * 32, timestamp=clock.last + 10**9))
    assert verifier.check(future) == "bad_signature"
    assert verifier.check(command(pymavlink_signer(KEY, timestamp=clock.last + 1))) == "ok"


def test_a_new_stream_may_start_up_to_a_minute_behind() -> None:
    clock = SigningClock()
    verifier = Verifier(KEY, clock)
    window = int(NEW_STREAM_WINDOW_S * TICKS_PER_S)
    stale = command(pymavlink_signer(KEY, link_id=1, timestamp=clock.last - window - 100))
    recent = command(pymavlink_signer(KEY, link_id=2, timestamp=clock.last - window + 100))
    assert verifier.check(stale) == "old_stream"
    assert verifier.check(recent) == "ok"
    assert signature_of(recent).stream == (2, 245, 190)


def test_clock_increases_strictly_and_follows_what_it_sees() -> None:
    clock = SigningClock()
    stamps = [clock.next() for _ in range(1000)]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    clock.seen(stamps[-1] + 10**8)
    assert clock.next() == stamps[-1] + 10**8 + 1


def test_timestamp_units_and_epoch() -> None:
    assert timestamp_now(1_420_070_400.0) == 0
    assert timestamp_now(1_420_070_401.5) == 150_000


def test_key_file_round_trip_mode_and_no_overwrite(tmp_path: Path) -> None:
    key = generate_key()
    assert len(key) == KEY_BYTES
    assert generate_key() != key
    path = write_key_file(tmp_path / "k.key", key)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert read_key_file(path) == key
    with pytest.raises(ConfigError, match="never overwritten"):
        write_key_file(path, generate_key())
    assert read_key_file(path) == key


def test_key_file_refusals_name_the_field_and_the_fix(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^link.signing_key_file: cannot read .*keygen"):
        read_key_file(tmp_path / "missing.key", "link.signing_key_file")
    short = tmp_path / "short.key"
    short.write_bytes(b"x" * 16)
    os.chmod(short, 0o600)
    with pytest.raises(ConfigError, match="holds 16 bytes"):
        read_key_file(short)
    shared = tmp_path / "shared.key"
    shared.write_bytes(generate_key())
    os.chmod(shared, 0o644)
    with pytest.raises(ConfigError, match="chmod 600"):
        read_key_file(shared)


def test_keygen_command_writes_a_private_key_once(tmp_path: Path, capsys) -> None:
    path = tmp_path / "uav.key"
    assert main(["keygen", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(read_key_file(path)) == KEY_BYTES
    before = path.read_bytes()
    assert main(["keygen", str(path)]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert path.read_bytes() == before


@pytest.mark.parametrize(("link", "message"), [
    ({"require_signed": True}, "link.require_signed: needs link.signing_key_file"),
    ({"signing_key_file": " "}, "link.signing_key_file: must name a file"),
    ({"link_id": 256}, "link.link_id: must be <= 255, got 256"),
    ({"require_signed": "maybe"}, "link.require_signed: must be true or false"),
    ({"signing_key": "k"}, "link.signing_key: unknown key"),
])
def test_link_section_refusals_are_one_line(link: dict, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_mission({"origin": {"lat_deg": 35.0, "lon_deg": -78.0}, "link": link})
    assert str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_link_section_defaults_to_an_unsigned_link() -> None:
    mission = parse_mission({"origin": {"lat_deg": 35.0, "lon_deg": -78.0}})
    assert mission.link.signing_key_file is None
    assert not mission.link.require_signed


def test_serial_url_opens_a_pty_raw_and_carries_frames() -> None:
    """serial:///dev/pts/N:57600 through a real pseudo-terminal: bytes written on one side
    arrive unchanged on the other (raw mode: no newline or control-character translation)."""
    controller, device = os.openpty()
    transport = open_transport(LinkUrl.parse(f"serial://{os.ttyname(device)}:57600"))
    try:
        frame = heartbeat(mavlink.MAVLink(None, 1, 1)) + b"\n\r\x03\x11"
        transport.send(frame)
        assert os.read(controller, 1024) == frame
        os.write(controller, frame)
        assert transport.receive()[0] == frame
    finally:
        transport.close()
        os.close(controller)
        os.close(device)


@pytest.mark.parametrize("url", ["udp:127.0.0.1:14550", "tcpin://0.0.0.0:5760",
                                 "serial:///dev/ttyUSB0:12345", "udpin://0.0.0.0:port"])
def test_relay_urls_are_refused_with_the_forms_it_takes(url: str) -> None:
    with pytest.raises(ConfigError, match=r"^--connect: "):
        LinkUrl.parse(url)


def test_rejection_report_keys_are_capped_under_a_flood() -> None:
    """A flood of frames from every source and of every unknown id: the first MAX_REPORT_KEYS
    keys are reported one by one, the rest summed under OTHER, all counted."""
    records: list[dict] = []
    now = [0.0]
    report = RejectionReport(records.append, interval_s=1.0, clock=lambda: now[0])
    n = 10_000
    for i in range(n):
        report.add("unsigned", i % 256, i // 256, f"UNKNOWN_{i}")
    assert len(records) == MAX_REPORT_KEYS + 1
    assert records[-1] == {"kind": "link_rejected", "reason": "unsigned", "src_system": -1,
                           "src_component": -1, "message": "*", "count": 1,
                           "total": MAX_REPORT_KEYS + 1}
    now[0] = 1.0
    report.flush_due()
    assert records[-1]["count"] == n - MAX_REPORT_KEYS - 1
    assert sum(r["count"] for r in records) == report.total == n
