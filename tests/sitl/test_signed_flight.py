"""MAVLink 2 signing end to end: the real MAVSDK library flying sitl_stub over loopback UDP
through the signing relay, with unsigned, replayed, wrongly signed and spoofed frames from
other senders on the same link (docs/security.md)."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_helpers import REPO_ROOT, free_udp_port, messages_within, stub_process

from companion.config import load_mission, with_overrides
from companion.fieldlog import read_field_log
from companion.flight.options import FlightOptions
from companion.flight.runner import fly
from companion.link.key_file import generate_key, write_key_file
from companion.link.process import SigningRelay
from companion.link.setup import install_key
from companion.link.signing import timestamp_now
from sitl_stub import PX4, SitlStub

pytestmark = pytest.mark.sitl

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE


@pytest.fixture
def key() -> bytes:
    return generate_key()


@pytest.fixture
def key_file(tmp_path: Path, key: bytes) -> Path:
    return write_key_file(tmp_path / "uav.key", key)


class Sender:
    """A ground station on its own UDP socket (pymavlink, signed with ``key`` or unsigned)
    that sends to a fixed address and keeps every frame it sent (what a sniffer would see)."""

    def __init__(self, to: tuple[str, int], key: bytes | None = None) -> None:
        self.to = to
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = timestamp_now()
        self.sent: list[bytes] = []

    def send(self, msg: mavlink.MAVLink_message) -> bytes:
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(frame, self.to)
        self.sent.append(frame)
        return frame

    def command(self, command: int, *params: float) -> bytes:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        return self.send(self.mav.command_long_encode(1, 1, command, 0, *p))

    def replies(self, timeout_s: float) -> list[mavlink.MAVLink_message]:
        """Every message that comes back within ``timeout_s``."""
        return messages_within(self.sock, self.mav, timeout_s)

    def close(self) -> None:
        self.sock.close()


def acks(messages: list[mavlink.MAVLink_message], command: int) -> list[int]:
    return [m.result for m in messages
            if isinstance(m, mavlink.MAVLink_command_ack_message) and m.command == command]


def stub_port(stub: SitlStub) -> int:
    """The UDP port an in-process stub (udpout) receives on."""
    transport = stub.link._transport
    assert transport is not None
    return int(transport.get_extra_info("sockname")[1])


async def in_thread(fn: Callable[..., object], *args: object) -> object:
    return await asyncio.to_thread(fn, *args)


async def test_signed_commands_are_acted_on_and_others_refused(start_stub, port: int,
                                                               key: bytes) -> None:
    stub = await start_stub(port, profile=PX4, signing_key=key, require_signed=True)
    to = ("127.0.0.1", stub_port(stub))
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the stub's udpout target
    listener.bind(("127.0.0.1", port))
    signed, unsigned, wrong = Sender(to, key), Sender(to), Sender(to, generate_key())
    try:
        signed.command(REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        replay = signed.sent[-1]
        unsigned.command(REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        wrong.command(REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        unsigned.sock.sendto(replay, to)  # a sniffed signed command, sent again
        await asyncio.sleep(0.5)
        assert stub.link.signing.stats.rejected == {"unsigned": 1, "bad_signature": 1,
                                                    "replay": 1}
        assert stub.link.signing.stats.accepted_signed == 1
        # the stub answers where it sends (udpout): one ACK, for the one signed command
        got = []
        listener.settimeout(0.2)
        parser = mavlink.MAVLink(None)
        while True:
            try:
                got += parser.parse_buffer(listener.recvfrom(65535)[0]) or []
            except TimeoutError:
                break
        assert acks(got, REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED]
        texts = [m.text for m in got if isinstance(m, mavlink.MAVLink_statustext_message)]
        assert any(t.startswith("signing: unsigned COMMAND_LONG 255/190") for t in texts)
        assert any(t.startswith("signing: replay COMMAND_LONG 255/190") for t in texts)
        assert all(m._signed for m in mavlink_signed(got, key))
    finally:
        for s in (signed, unsigned, wrong):
            s.close()
        listener.close()


def mavlink_signed(messages: list[mavlink.MAVLink_message],
                   key: bytes) -> list[mavlink.MAVLink_message]:
    """The messages again, parsed by a pymavlink checker holding ``key``."""
    checker = mavlink.MAVLink(None)
    checker.signing.secret_key = key
    return [m2 for m in messages for m2 in checker.parse_buffer(bytes(m.get_msgbuf())) or []]


async def test_signing_setup_installs_the_key(start_stub, port: int, key: bytes) -> None:
    """SETUP_SIGNING over the (trusted) link: afterwards the stub signs with the key and
    refuses unsigned commands."""
    stub = await start_stub(port, profile=PX4, require_signed=True)
    assert not stub.link.signing.active
    installed = await in_thread(install_key, f"udpin://127.0.0.1:{port}", key)
    assert installed.system_id == 1
    assert stub.link.signing.key == key
    rogue = Sender(("127.0.0.1", stub_port(stub)))
    try:
        rogue.command(ARM, 1)
        await asyncio.sleep(0.3)
        assert stub.link.signing.stats.rejected == {"unsigned": 1}
    finally:
        rogue.close()


def test_signing_setup_refuses_without_usb_confirmation(key_file: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "companion.cli", "signing", "setup", "--connect",
         "udpin://127.0.0.1:14550", str(key_file)],
        capture_output=True, text=True, cwd=REPO_ROOT, env={**os.environ,
                                                            "PYTHONPATH": str(REPO_ROOT)})
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "ConfigError: --i-am-on-usb: SETUP_SIGNING sends the key in the clear; run it only "
        "over a USB cable and say so with --i-am-on-usb"]


def test_fly_sitl_stub_signed(tmp_path: Path, key_file: Path) -> None:
    """`companion fly --sitl-stub --signing-key K`: the stub holds the key and refuses unsigned
    frames, so the flight works only if everything MAVSDK sends is signed by the relay."""
    log_path = tmp_path / "f.jsonl"
    result = subprocess.run(
        [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml", "--sitl-stub",
         "--speedup", "50", "--signing-key", str(key_file), "--log", str(log_path)],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)})
    assert result.returncode == 0, result.stderr
    log = read_field_log(log_path)
    assert len(log.measurements) == 121
    names = [e.name for e in log.events]
    assert "link_signed" in names
    assert "link_rejected" not in names
    assert "signing: " not in result.stderr  # the stub refused nothing
    # the console names the stub's URL, not the relay's loopback port, and says it is signed
    signed, connecting = result.stdout.splitlines()[:2]
    url = re.fullmatch(rf"link to (udpin://127\.0\.0\.1:\d+) signed \(MAVLink 2\) with the key "
                       rf"in {re.escape(str(key_file))}, link id 0; unsigned frames from the "
                       rf"vehicle accepted \(--require-signed refuses them\)", signed)
    assert url is not None, signed
    assert connecting == f"connecting to {url[1]} (up to 30 s)"
    assert "udpout://" not in result.stdout


@contextmanager
def signing_stub(tmp_path: Path, key_file: Path) -> Iterator[int]:
    """A stub holding ``key_file`` that refuses unsigned frames and sends (udpout) to the
    yielded port on 127.0.0.1, once it is sending there."""
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        sock.settimeout(60)
        with stub_process(tmp_path / "stub.log", "--connect", f"udpout:127.0.0.1:{port}",
                          "--home", "35.7275,-78.696,0", "--speedup", "10",
                          "--signing-key", str(key_file), "--require-signed",
                          "--log-level", "WARNING"):
            sock.recvfrom(65535)  # it is up
            sock.close()
            yield port


def companion_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO_ROOT)}


def test_fly_with_a_key_names_the_vehicle_and_says_the_link_is_signed(
        tmp_path: Path, key_file: Path) -> None:
    """`fly --connect URL --signing-key K --require-signed` against a signing vehicle: the
    console says the link is signed, with which key and how strictly, and names the vehicle's
    URL throughout (not the relay's udpout://127.0.0.1 port); so does the field log."""
    log_path, out_path = tmp_path / "f.jsonl", tmp_path / "stdout"
    with signing_stub(tmp_path, key_file) as port, out_path.open("w") as out, \
            subprocess.Popen(
                [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml",
                 "--connect", f"udpin://127.0.0.1:{port}", "--signing-key", str(key_file),
                 "--require-signed", "--log", str(log_path)],
                cwd=REPO_ROOT, env=companion_env(), stdout=out, stderr=subprocess.PIPE,
                text=True) as proc:
        deadline = time.monotonic() + 120
        while "armed" not in out_path.read_text():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, out_path.read_text()
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    assert stderr.splitlines() == ["interrupted"]
    url = f"udpin://127.0.0.1:{port}"
    assert out_path.read_text().splitlines()[:3] == [
        f"link to {url} signed (MAVLink 2) with the key in {key_file}, link id 0; unsigned "
        "frames from the vehicle refused (--require-signed)",
        f"connecting to {url} (up to 30 s)",
        f"autopilot found: px4 on {url}"]
    assert "udpout://" not in out_path.read_text()
    log = read_field_log(log_path)
    assert [e.detail["url"] for e in log.events if e.name == "connected"] == [url]


def test_fly_without_a_key_refuses_a_vehicle_that_signs_at_once(tmp_path: Path,
                                                               key_file: Path) -> None:
    """Without a key, a vehicle whose frames are signed would ignore every command MAVSDK
    sends while MAVSDK still reads its telemetry: the flight would hang on its stream requests
    until killed. `fly` looks at the vehicle's first heartbeat first and stops in one line,
    in seconds (not the connect timeout), with nothing started, sent or logged."""
    log_path = tmp_path / "f.jsonl"
    with signing_stub(tmp_path, key_file) as port:
        started_s = time.monotonic()
        result = subprocess.run(
            [sys.executable, "-m", "companion.cli", "fly", "missions/paper.yaml",
             "--connect", f"udpin://127.0.0.1:{port}", "--connect-timeout", "60",
             "--log", str(log_path)],
            capture_output=True, text=True, cwd=REPO_ROOT, timeout=120, env=companion_env())
        took_s = time.monotonic() - started_s
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        f"NeedsOptionError: the vehicle on udpin://127.0.0.1:{port} signs its link (system "
        "1's heartbeat is MAVLink 2 signed) and ignores unsigned commands: fly it with "
        "--signing-key KEYFILE, the key installed on it (docs/security.md)"]
    assert result.stdout == ""
    assert took_s < 30, took_s  # the look, not the 60 s connect timeout
    assert not log_path.exists()
    assert "rejected" not in (tmp_path / "stub.log").read_text()


async def test_unsigned_client_refused_while_the_signed_flight_goes_on(
        tmp_path: Path, key_file: Path) -> None:
    """A second, unsigned ground station on the vehicle's port tries to arm, disarm and upload
    a mission mid-flight, and spoofers send unsigned and wrongly signed 'vehicle' frames to the
    relay: the vehicle refuses the first, the relay drops the others (link_rejected in the
    field log), and the signed survey flies to its end."""
    vehicle_port = free_udp_port()
    stub_log = tmp_path / "stub.log"
    mission = with_overrides(load_mission(REPO_ROOT / "missions" / "paper.yaml"),
                             {"simulation.seed": 7})
    o = mission.origin
    log_path = tmp_path / "f.jsonl"
    with stub_process(stub_log, "--connect", f"udpin:127.0.0.1:{vehicle_port}", "--home",
                      f"{o.lat_deg},{o.lon_deg},{o.alt_m}", "--speedup", "50",
                      "--signing-key", str(key_file), "--require-signed",
                      "--log-level", "WARNING"):
        async with SigningRelay(f"udpout://127.0.0.1:{vehicle_port}", key_file,
                                require_signed=True) as relay:
            options = FlightOptions(url=relay.url, log_path=log_path, strategy="CUM",
                                    reference="DRL", mission_timeout_s=240.0,
                                    link_events=relay.report)
            flight = asyncio.create_task(fly(mission, options, lambda _: None))
            rogue = Sender(("127.0.0.1", vehicle_port))
            spoofer = Sender(("127.0.0.1", relay.ready["vehicle_side_port"]))
            forger = Sender(("127.0.0.1", relay.ready["vehicle_side_port"]), generate_key())
            for impostor in (spoofer, forger):  # pretend to be the vehicle
                impostor.mav.srcSystem, impostor.mav.srcComponent = 1, 1
            try:
                while not log_path.exists() or b'"armed"' not in log_path.read_bytes():
                    assert not flight.done(), flight.result()
                    await asyncio.sleep(0.2)
                rogue.command(ARM, 0, 21196)  # force disarm in the air
                rogue.send(rogue.mav.mission_count_encode(1, 1, 1, 0))
                rogue.command(ARM, 1)
                for impostor in (spoofer, forger):
                    impostor.send(impostor.mav.statustext_encode(
                        mavlink.MAV_SEVERITY_EMERGENCY, b"spoofed: battery failsafe", 0, 0))
                replies = await asyncio.to_thread(rogue.replies, 1.0)
                summary = await flight
            finally:
                for sender in (rogue, spoofer, forger):
                    sender.close()
    assert summary.measurements == 121
    assert replies == []  # the vehicle answers only whoever it accepted frames from
    stub_text = stub_log.read_text()
    assert "rejected unsigned COMMAND_LONG from 255/190" in stub_text
    assert "rejected unsigned MISSION_COUNT from 255/190" in stub_text
    log = read_field_log(log_path)
    rejected = [e.detail for e in log.events if e.name == "link_rejected"]
    assert rejected == [{"reason": reason, "src_system": 1, "src_component": 1,
                         "message": "STATUSTEXT", "count": 1, "total": total}
                        for total, reason in enumerate(("unsigned", "bad_signature"), start=1)]
