"""``sitl-stub``: run one or several simulated vehicles until SIGINT or SIGTERM.

Example::

    sitl-stub --autopilot px4 --connect udpout:127.0.0.1:14540 --home 35.7275,-78.6960,0 \\
        --speedup 20 --count 2      # sysids 1 and 2 on ports 14540 and 14541
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from collections.abc import Sequence

from .clock import MAX_SPEEDUP, MIN_SPEEDUP
from .identity import PROFILES
from .kinematics import GeoPoint, LocalFrame
from .link import Endpoint, LinkFaults
from .sensors import BatteryConfig, GpsConfig
from .signing import read_key
from .state import VehicleConfig
from .stub import SitlStub, StubConfig
from .telemetry import STREAM_RATES

logger = logging.getLogger("sitl_stub")

HOME_SPACING_M = 10.0  # vehicle i of --count starts i * this many metres east of --home


def _home(text: str) -> GeoPoint:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"--home must be LAT,LON,ALT_AMSL_M, got {text!r}") from e
    return GeoPoint(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt)


def _window(text: str) -> tuple[float, float]:
    try:
        start, duration = (float(v) for v in text.split(","))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected START_S,DURATION_S, got {text!r}") from e
    return start, duration


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(prog="sitl-stub", description=__doc__.splitlines()[0])
    p.add_argument("--autopilot", choices=sorted(PROFILES), default="px4")
    p.add_argument(
        "--connect", default="udpout:127.0.0.1:14540", help="udpout:HOST:PORT or udpin:HOST:PORT"
    )
    p.add_argument(
        "--home", type=_home, default=GeoPoint(lat_deg=35.7275, lon_deg=-78.6960, alt_amsl_m=0.0)
    )
    p.add_argument("--speedup", type=float, default=1.0, help=f"{MIN_SPEEDUP:g} to {MAX_SPEEDUP:g}")
    p.add_argument("--sysid", type=int, default=1, help="system id of the first vehicle")
    p.add_argument("--count", type=int, default=1, help="vehicles: sysid+i on port+i")
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter at boot"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the fault and noise generators")
    p.add_argument(
        "--mission-check-s",
        type=float,
        default=0.0,
        help="after an upload, refuse the mission mode this many simulated s (as PX4 may)",
    )
    streams = p.add_mutually_exclusive_group()
    streams.add_argument(
        "--stream-rates",
        choices=sorted(STREAM_RATES),
        default="lite",
        help="lite: a few streams, each at most 250/s of wall time; px4: PX4's onboard-link "
        "rates on simulated time, uncapped (about 100 messages per simulated s); quiet: "
        "HEARTBEAT only until a client sets message intervals (as ArduPilot)",
    )
    streams.add_argument(
        "--quiet-streams",
        action="store_const",
        const="quiet",
        dest="stream_rates",
        help="the same as --stream-rates quiet",
    )
    signing = p.add_argument_group("MAVLink 2 signing (docs/security.md)")
    signing.add_argument(
        "--signing-key", metavar="KEYFILE", help="sign with this 32-byte key, check what comes in"
    )
    signing.add_argument(
        "--require-signed",
        action="store_true",
        help="drop unsigned frames while a key is active (but RADIO_STATUS, as ArduPilot)",
    )
    faults = p.add_argument_group("link faults (each direction)")
    faults.add_argument("--loss-pct", type=float, default=0.0)
    faults.add_argument("--latency-ms", type=float, default=0.0)
    faults.add_argument("--jitter-ms", type=float, default=0.0)
    faults.add_argument("--duplicate-pct", type=float, default=0.0)
    faults.add_argument(
        "--outage", type=_window, metavar="START_S,DURATION_S", help="simulated seconds"
    )
    faults.add_argument(
        "--abandon-uploads", type=int, default=0, metavar="N",
        help="the vehicle gives up the first N mission uploads, as after a silent link")
    sensors = p.add_argument_group("sensor and battery faults")
    sensors.add_argument(
        "--gps-warmup-s",
        type=float,
        help="simulated s to the 3D fix (default: the autopilot's, px4 5, ardupilot 3)",
    )
    sensors.add_argument("--gps-noise-m", type=float, default=0.0, help="1-sigma horizontal error")
    sensors.add_argument("--gps-glitch", type=_window, metavar="START_S,DURATION_S")
    sensors.add_argument(
        "--gps-glitch-offset-m", type=float, default=50.0, help="jump to the north"
    )
    sensors.add_argument("--battery-drain-pct-per-min", type=float, default=1.0)
    sensors.add_argument("--battery-start-pct", type=float, default=100.0)
    sensors.add_argument(
        "--battery-low-pct", type=float, default=20.0, help="RTL failsafe threshold"
    )
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def configs_from_args(args: argparse.Namespace) -> list[StubConfig]:
    """One StubConfig per vehicle described by the parsed arguments."""
    endpoint = Endpoint.parse(args.connect)
    params = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--param must be NAME=VALUE, got {item!r}")
        params[name] = float(value)
    outage_start, outage_duration = args.outage or (None, 0.0)
    glitch_start, glitch_duration = args.gps_glitch or (None, 0.0)
    faults = LinkFaults(
        loss_pct=args.loss_pct,
        latency_ms=args.latency_ms,
        jitter_ms=args.jitter_ms,
        duplicate_pct=args.duplicate_pct,
        outage_start_s=outage_start,
        outage_duration_s=outage_duration,
    )
    gps = GpsConfig(
        warmup_s=args.gps_warmup_s,
        noise_m=args.gps_noise_m,
        glitch_start_s=glitch_start,
        glitch_duration_s=glitch_duration,
        glitch_north_m=args.gps_glitch_offset_m,
    )
    battery = BatteryConfig(
        start_pct=args.battery_start_pct,
        drain_pct_per_min=args.battery_drain_pct_per_min,
        low_pct=args.battery_low_pct,
    )
    profile = PROFILES[args.autopilot]
    key = read_key(args.signing_key) if args.signing_key else None
    configs = []
    for i in range(args.count):
        home = args.home
        if i:
            home = LocalFrame(args.home).to_geo(i * HOME_SPACING_M, 0.0, 0.0)
        vehicle = VehicleConfig(
            profile=profile,
            home=home,
            system_id=args.sysid + i,
            gps=gps,
            battery=battery,
            param_overrides=params or None,
            seed=args.seed + i,
            streams=STREAM_RATES[args.stream_rates],
            mission_check_s=args.mission_check_s,
            abandon_uploads=args.abandon_uploads,
        )
        connect = str(Endpoint(mode=endpoint.mode, host=endpoint.host, port=endpoint.port + i))
        configs.append(
            StubConfig(
                vehicle=vehicle,
                connect=connect,
                speedup=args.speedup,
                faults=faults,
                signing_key=key,
                require_signed=args.require_signed,
            )
        )
    return configs


async def serve(configs: Sequence[StubConfig]) -> None:
    """Run every vehicle until SIGINT or SIGTERM."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    stubs = [SitlStub(c) for c in configs]
    try:
        for stub in stubs:
            await stub.start()
            logger.info(
                "%s vehicle sysid %d on %s at %gx, signing %s",
                stub.config.vehicle.profile.name,
                stub.config.vehicle.system_id,
                stub.config.connect,
                stub.config.speedup,
                "on" if stub.config.signing_key else "off",
            )
        await stop.wait()
        logger.info("shutting down")
    finally:
        for stub in stubs:
            await stub.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sitl-stub`` and ``python -m sitl_stub``; returns the exit code."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    try:
        configs = configs_from_args(args)
        asyncio.run(serve(configs))
    except (ValueError, KeyError, OSError) as e:
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
