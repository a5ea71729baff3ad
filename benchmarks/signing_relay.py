"""Latency the signing relay adds (companion.link.relay): a vehicle's signed telemetry at 50 Hz
reaches a ground station through the relay and, in the same run, over a direct link; and the
ground station's commands at 10 Hz go out through the relay (signed there) and directly.

    python benchmarks/signing_relay.py [--seconds 60] [--smoke]

The relay is the real child process ``companion fly --signing-key`` starts; the "vehicle" and
the "ground station" are UDP sockets in this process on 127.0.0.1 (pymavlink frames: the
vehicle signs with the key, as an autopilot with signing does). One sender thread sends each
tick's frame on both paths back to back (their order alternating), one receiver thread per
socket stamps arrivals; latency = arrival - send on the same perf_counter clock, so it includes
this process's own socket and thread costs, which the direct path measures. Goal: relay p99
under 2 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link.key_file import generate_key, write_key_file
from companion.link.signing import timestamp_now

TELEMETRY_HZ = 50.0
COMMAND_HZ = 10.0
GOAL_P99_MS = 2.0
REPO = Path(__file__).resolve().parents[1]


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _port(s: socket.socket) -> int:
    return int(s.getsockname()[1])


class Receiver(threading.Thread):
    """Stamps the arrival of every frame on ``sock``, keyed by (msgid, its counter field)."""

    def __init__(self, sock: socket.socket) -> None:
        super().__init__(daemon=True)
        self.sock = sock
        self.arrivals: dict[int, float] = {}
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.sock.settimeout(0.2)
        self.running = True

    def run(self) -> None:
        while self.running:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            now = time.perf_counter()
            for msg in self.parser.parse_buffer(data) or []:
                if isinstance(msg, mavlink.MAVLink_global_position_int_message):
                    self.arrivals[msg.time_boot_ms] = now
                elif isinstance(msg, mavlink.MAVLink_command_long_message):
                    self.arrivals[int(msg.param1)] = now


def _percentiles(sent: dict[int, float], arrived: dict[int, float]) -> tuple[np.ndarray, int]:
    ms = np.array([1e3 * (arrived[k] - t) for k, t in sent.items() if k in arrived])
    return ms, len(sent) - len(ms)


def _row(name: str, ms: np.ndarray, lost: int) -> str:
    return (f"{name:28} {len(ms):6d} {lost:5d} {np.percentile(ms, 50):8.3f} "
            f"{np.percentile(ms, 99):8.3f} {ms.max():8.3f}")


def main(seconds: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        key = generate_key()
        key_file = write_key_file(Path(tmp) / "bench.key", key)
        vehicle_direct, vehicle_relayed = _socket(), _socket()
        gcs_direct, gcs_relayed = _socket(), _socket()
        relay = subprocess.Popen(
            [sys.executable, "-m", "companion.link.relay", "--vehicle",
             f"udpout://127.0.0.1:{_port(vehicle_relayed)}", "--key-file", str(key_file),
             "--require-signed"], stdout=subprocess.PIPE, cwd=REPO,
            env={**os.environ, "PYTHONPATH": str(REPO)})
        try:
            assert relay.stdout is not None
            ready = json.loads(relay.stdout.readline())
            relay_gcs = ("127.0.0.1", ready["gcs_side_port"])
            gcs_mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
            gcs_relayed.sendto(gcs_mav.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs_mav), relay_gcs)
            vehicle_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            vehicle_mav.signing.secret_key = key
            vehicle_mav.signing.sign_outgoing = True
            vehicle_mav.signing.timestamp = timestamp_now()
            # the relay answers the vehicle's side once it has sent there; wait for the
            # ground station's heartbeat to come through, signed
            vehicle_relayed.settimeout(5.0)
            vehicle_relayed.recv(65535)
            receivers = {name: Receiver(sock) for name, sock in (
                ("down_direct", gcs_direct), ("down_relay", gcs_relayed),
                ("up_direct", vehicle_direct), ("up_relay", vehicle_relayed))}
            for r in receivers.values():
                r.start()
            sent: dict[str, dict[int, float]] = {name: {} for name in receivers}
            relay_vehicle_side = ("127.0.0.1", ready["vehicle_side_port"])
            ticks = int(seconds * TELEMETRY_HZ)
            start = time.perf_counter()
            for i in range(1, ticks + 1):
                while (wait := start + i / TELEMETRY_HZ - time.perf_counter()) > 0:
                    time.sleep(min(wait, 0.005))
                frame = vehicle_mav.global_position_int_encode(i, 0, 0, 0, 0, 0, 0, 0, 0
                                                               ).pack(vehicle_mav)
                vehicle_mav.seq = (vehicle_mav.seq + 1) % 256
                paths = [("down_direct", vehicle_direct, ("127.0.0.1", _port(gcs_direct))),
                         ("down_relay", vehicle_relayed, relay_vehicle_side)]
                if i % int(TELEMETRY_HZ / COMMAND_HZ) == 0:
                    command = gcs_mav.command_long_encode(1, 1, 512, 0, i, 0, 0, 0, 0, 0, 0
                                                          ).pack(gcs_mav)
                    paths += [("up_direct", gcs_direct, ("127.0.0.1", _port(vehicle_direct))),
                              ("up_relay", gcs_relayed, relay_gcs)]
                    packets = {"up_direct": command, "up_relay": command}
                else:
                    packets = {}
                if i % 2:
                    paths.reverse()
                for name, sock, to in paths:
                    sent[name][i] = time.perf_counter()
                    sock.sendto(packets.get(name, frame), to)
            time.sleep(0.2)
            for r in receivers.values():
                r.running = False
                r.join()
        finally:
            relay.send_signal(2)
            relay.wait(timeout=5)
    print(f"{seconds:g} s: vehicle telemetry at {TELEMETRY_HZ:g} Hz, commands at "
          f"{COMMAND_HZ:g} Hz, each on both paths")
    print(f"{'path':28} {'frames':>6} {'lost':>5} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    figures = {}
    for name, label in (("down_direct", "vehicle -> GCS, direct"),
                        ("down_relay", "vehicle -> GCS, relay"),
                        ("up_direct", "GCS -> vehicle, direct"),
                        ("up_relay", "GCS -> vehicle, relay")):
        ms, lost = _percentiles(sent[name], receivers[name].arrivals)
        figures[name] = ms
        print(_row(label, ms, lost))
    p99 = max(float(np.percentile(figures[n], 99)) for n in ("down_relay", "up_relay"))
    added = float(np.percentile(figures["down_relay"], 99) - np.percentile(figures["down_direct"],
                                                                          99))
    print(f"relay p99 {p99:.3f} ms (goal < {GOAL_P99_MS:g} ms: "
          f"{'met' if p99 < GOAL_P99_MS else 'MISSED'}); telemetry p99 added over direct "
          f"{added:.3f} ms")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the run")
    ap.add_argument("--smoke", action="store_true", help="a 5 s run (checks the script runs)")
    args = ap.parse_args()
    main(5.0 if args.smoke else args.seconds)
