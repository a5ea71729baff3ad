"""The look at a vehicle link before an unsigned flight (companion.link.probe), over real
sockets on 127.0.0.1: who the first autopilot heartbeat is from and whether it is signed."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.errors import NeedsOptionError
from companion.flight.stub_process import free_udp_port
from companion.link.key_file import generate_key
from companion.link.probe import Heard, first_heartbeat, refuse_signed_link
from companion.link.signing import timestamp_now

SEND_INTERVAL_S = 0.05


def vehicle_frames(signed: bool) -> bytes:
    """What a vehicle's link carries: a radio's unsigned RADIO_STATUS, another ground
    station's heartbeat, then the autopilot's (system 7) heartbeat, signed or not."""
    radio = mavlink.MAVLink(None, srcSystem=51, srcComponent=68)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    autopilot = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    if signed:
        autopilot.signing.secret_key = generate_key()
        autopilot.signing.sign_outgoing = True
        autopilot.signing.timestamp = timestamp_now()
    return (radio.radio_status_encode(200, 190, 100, 50, 40, 0, 0).pack(radio)
            + gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                   0).pack(gcs)
            + autopilot.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                         mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                         mavlink.MAV_STATE_STANDBY).pack(autopilot))


@contextmanager
def sending_to(port: int, data: bytes) -> Iterator[None]:
    """A vehicle that sends ``data`` to 127.0.0.1:``port`` (udpout) until the block ends."""
    stop = threading.Event()

    def send() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            while not stop.wait(SEND_INTERVAL_S):
                sock.sendto(data, ("127.0.0.1", port))

    thread = threading.Thread(target=send)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


@pytest.mark.parametrize("signed", [True, False])
def test_udpin_hears_the_autopilot_past_radios_and_other_ground_stations(signed: bool) -> None:
    port = free_udp_port()
    with sending_to(port, vehicle_frames(signed)):
        assert first_heartbeat(f"udpin://127.0.0.1:{port}", 5.0) == Heard(7, 1, signed)


def test_a_signing_vehicle_is_refused_naming_the_option() -> None:
    port = free_udp_port()
    with sending_to(port, vehicle_frames(signed=True)), \
            pytest.raises(NeedsOptionError, match=r"^the vehicle on udpin://127\.0\.0\.1:\d+ "
                                                  r"signs its link \(system 7's heartbeat .*"
                                                  r"--signing-key KEYFILE"):
        refuse_signed_link(f"udpin://127.0.0.1:{port}", 5.0)


def test_an_unsigned_vehicle_passes_at_its_first_heartbeat() -> None:
    port = free_udp_port()
    started_s = time.monotonic()
    with sending_to(port, vehicle_frames(signed=False)):
        refuse_signed_link(f"udpin://127.0.0.1:{port}", 5.0)
    assert time.monotonic() - started_s < 4.0


def test_udpout_speaks_first_to_a_vehicle_that_answers_whoever_speaks() -> None:
    """A vehicle listening (udpin on its side) answers the look's ground station heartbeat."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(5.0)

        def answer() -> None:
            _, peer = vehicle.recvfrom(65535)
            vehicle.sendto(vehicle_frames(signed=True), peer)

        thread = threading.Thread(target=answer)
        thread.start()
        heard = first_heartbeat(f"udpout://127.0.0.1:{vehicle.getsockname()[1]}", 5.0)
        thread.join()
    assert heard == Heard(7, 1, True)


def test_tcpout_reads_the_stream() -> None:
    with socket.create_server(("127.0.0.1", 0)) as server:
        def serve() -> None:
            conn, _ = server.accept()
            with conn:
                conn.settimeout(5.0)
                data = vehicle_frames(signed=True)
                conn.sendall(data[:9])  # a frame split across reads
                time.sleep(SEND_INTERVAL_S)
                conn.sendall(data[9:])
                conn.recv(65535)  # until the look closes

        thread = threading.Thread(target=serve)
        thread.start()
        heard = first_heartbeat(f"tcpout://127.0.0.1:{server.getsockname()[1]}", 5.0)
        thread.join()
    assert heard == Heard(7, 1, True)


@pytest.mark.parametrize("url", [
    "tcpout://127.0.0.1:{port}",  # refused: MAVSDK says so itself
    "tcpin://0.0.0.0:{port}",  # a form the transports do not take
    "serialflow:///dev/ttyUSB0:57600",
])
def test_no_verdict_at_once_where_the_look_cannot_open_the_link(url: str) -> None:
    started_s = time.monotonic()
    assert first_heartbeat(url.format(port=free_udp_port()), 5.0) is None
    assert time.monotonic() - started_s < 1.0


def test_no_verdict_after_the_window_when_nothing_is_heard() -> None:
    started_s = time.monotonic()
    assert first_heartbeat(f"udpin://127.0.0.1:{free_udp_port()}", 0.3) is None
    assert 0.3 <= time.monotonic() - started_s < 2.0
