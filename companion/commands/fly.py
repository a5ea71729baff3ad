"""``companion fly``: plan, upload, fly the survey, measure RSSI and localize live."""

from __future__ import annotations

import argparse
import asyncio
import time
from pathlib import Path
from typing import TYPE_CHECKING

from companion.console_legend import LEGEND
from companion.errors import ConfigError
from companion.flight.connection_url import check_connection_url
from companion.flight.stub_process import (
    DEFAULT_SPEEDUP,
    MAX_SPEEDUP,
    MIN_SPEEDUP,
    stub_speedup,
)

if TYPE_CHECKING:
    from companion.config import Link, Mission
    from companion.radio import RadioDriver

NAME = "fly"
HELP = "fly the survey, measure RSSI at each waypoint and localize live"
EPILOG = LEGEND

DEFAULT_STUB_HOME = (35.7275, -78.6960, 0.0)
"""Where --sitl-stub puts the vehicle when the mission's origin is its home (NC State, Raleigh)."""
DEFAULT_CONNECT = "udpin://0.0.0.0:14540"
"""--connect when not given: where PX4 SITL's offboard link sends."""


def add_arguments(fly: argparse.ArgumentParser) -> None:
    fly.add_argument("mission", help="mission YAML file, e.g. missions/paper.yaml")
    fly.add_argument("--connect", metavar="URL",
                     help=f"MAVSDK connection URL (default {DEFAULT_CONNECT}, PX4 SITL's; "
                          "not with --sitl-stub)")
    fly.add_argument("--sitl-stub", action="store_true",
                     help="start sitl_stub at the mission origin and fly it")
    fly.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                     help="seconds to wait for an autopilot on --connect (default 30)")
    fly.add_argument("--speedup", type=float,
                     help=f"simulated time factor of --sitl-stub ({MIN_SPEEDUP:g} to "
                          f"{MAX_SPEEDUP:g}, default {DEFAULT_SPEEDUP:g})")
    fly.add_argument("--strategy", help="primary strategy (default: the mission's)")
    fly.add_argument("--reference", help="SRL or DRL (default: the mission's)")
    fly.add_argument("--radio", help="radio driver (default: the mission's)")
    fly.add_argument("--log", help="field log path (default out/flights/NAME-TIME.jsonl)")
    fly.add_argument("--record-iq", metavar="DIR",
                     help="store each reading's IQ as SigMF in DIR (SDR and sigmf drivers)")
    fly.add_argument("--control", choices=["mission", "guided", "observe"], default="mission",
                     help="mission: upload and start the survey; guided: goto each waypoint; "
                          "observe: never command, measure as the pilot flies")
    fly.add_argument("--take-over", action="store_true",
                     help="fly a vehicle that is already armed, in the air or in a mission "
                          "(another flight's): without it such a vehicle is refused before "
                          "anything is sent")
    fly.add_argument("--signing-key", metavar="KEYFILE",
                     help="sign the vehicle link with this key (companion keygen) through the "
                          "signing relay (default: the mission's link.signing_key_file; "
                          "docs/security.md)")
    fly.add_argument("--require-signed", action="store_true",
                     help="with a key: drop unsigned frames from the vehicle (logged as "
                          "link_rejected)")
    fly.add_argument("--search", choices=["lawnmower", "active"],
                     help="lawnmower: fly the whole survey; active: re-plan to a pattern "
                          "around the estimate once it is good enough (default: the "
                          "mission's search.mode; docs/search.md)")
    fly.add_argument("--serve", nargs="?", const="127.0.0.1:8765", metavar="[HOST:]PORT",
                     help="serve the live web page of the flight (default 127.0.0.1:8765 "
                          "when given without a value; docs/view.md)")
    fly.add_argument("--tiles", metavar="URL",
                     help="with --serve: draw map tiles under the page's map from this tile "
                          "URL template, e.g. http://127.0.0.1:8080/{z}/{x}/{y}.png (a local "
                          "tile server in the field); never required")
    fly.add_argument("--cot", metavar="URL",
                     help="send the vehicle and the estimate as Cursor-on-Target to TAK: "
                          "udp://239.2.3.1:6969 (multicast), udp://HOST:PORT or "
                          "tcp://HOST:PORT")


def _speedup(args: argparse.Namespace) -> float:
    """The stub's simulated time factor; one line, before anything starts, when it is out of
    range or given without --sitl-stub (a real vehicle's time is its own)."""
    if args.speedup is None:
        return stub_speedup(DEFAULT_SPEEDUP)
    if not args.sitl_stub:
        raise ConfigError("--speedup", "only with --sitl-stub (a real vehicle or SITL keeps "
                                       "its own time: set PX4_SIM_SPEED_FACTOR or SITL's "
                                       "--speedup there)")
    if not MIN_SPEEDUP <= args.speedup <= MAX_SPEEDUP:
        raise ConfigError("--speedup", f"must be {MIN_SPEEDUP:g} to {MAX_SPEEDUP:g}, got "
                                       f"{args.speedup:g}")
    return stub_speedup(float(args.speedup))


def _vehicle_url(args: argparse.Namespace) -> str | None:
    """The vehicle's URL, checked; None with --sitl-stub, which starts its own vehicle (an
    explicit --connect beside it is refused rather than ignored)."""
    if args.sitl_stub:
        if args.connect is not None:
            raise ConfigError("--connect", f"not with --sitl-stub, which flies a stub of its own "
                                           f"on a free port: drop --connect {args.connect} to "
                                           "rehearse, or drop --sitl-stub to fly that vehicle")
        return None
    return check_connection_url(args.connect or DEFAULT_CONNECT)


def signing_options(args: argparse.Namespace, mission: Mission) -> Link:
    """The link section with the command line's --signing-key and --require-signed over the
    mission's; the key file is read here, so a bad one is refused before anything starts."""
    from companion.link.key_file import read_key_file

    key_file = args.signing_key or mission.link.signing_key_file
    if args.require_signed and key_file is None:
        raise ConfigError("--require-signed", "needs a key: --signing-key KEYFILE or the "
                                              "mission's link.signing_key_file")
    if key_file is not None:
        read_key_file(key_file, "--signing-key" if args.signing_key else "link.signing_key_file")
    return mission.link.model_copy(update={
        "signing_key_file": key_file,
        "require_signed": args.require_signed or mission.link.require_signed})


def _radio(args: argparse.Namespace, mission: Mission, log_path: Path) -> RadioDriver:
    """The mission's radio driver, built (a receiver opened), wrapped in the IQ recorder with
    --record-iq."""
    from companion.flight.runner import radio_for

    radio = radio_for(mission)
    if args.record_iq:
        from companion.radio.recorder import IqRecorder

        return IqRecorder(radio, args.record_iq, log_path.stem)
    return radio


def run(args: argparse.Namespace) -> int:
    from companion.choices import one_name
    from companion.config import load_mission, with_overrides
    from companion.cot import parse_cot_url
    from companion.flight.options import FlightOptions
    from companion.flight.runner import fly
    from companion.flight.stub_process import StubProcess
    from companion.flight.summary import (
        FlightSummary,
        format_flight_summary,
        format_interrupted_summary,
    )
    from companion.link.probe import LOOK_TIMEOUT_S, refuse_signed_link
    from companion.link.process import SigningRelay
    from companion.live_views import live_views
    from companion.localization import REFERENCES, STRATEGIES
    from companion.view.server import parse_serve, parse_tiles

    speedup = _speedup(args)
    if not args.connect_timeout > 0:
        raise ConfigError("--connect-timeout", f"must be > 0 seconds, got "
                                               f"{args.connect_timeout:g}")
    serve_at = parse_serve(args.serve) if args.serve else None
    if args.tiles and serve_at is None:
        raise ConfigError("--tiles", "only with --serve (the tiles are drawn on the page)")
    tiles = parse_tiles(args.tiles) if args.tiles else None
    cot = parse_cot_url(args.cot) if args.cot else None
    vehicle_url = _vehicle_url(args)
    mission = load_mission(args.mission)
    loc = mission.localization
    strategy = one_name(args.strategy or loc.strategy, list(STRATEGIES), "--strategy")
    reference = one_name(args.reference or loc.reference, REFERENCES, "--reference")
    if args.radio:
        mission = with_overrides(mission, {"radio.driver": args.radio})
    if args.search:
        mission = with_overrides(mission, {"search.mode": args.search})
    log_path = Path(args.log) if args.log else Path("out") / "flights" / (
        f"{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    if log_path.exists():
        raise ConfigError("--log", f"{log_path} exists and a field log is never overwritten: "
                                   "name a new file")
    link = signing_options(args, mission)
    flights: list[FlightSummary] = []
    """The flight's summary once its field log is open (filled in as it flies)."""
    handed: list[RadioDriver] = []
    """The radio once fly() has it (fly() closes it)."""

    def options(url: str, relay: SigningRelay | None) -> FlightOptions:
        # the stub's vehicle lives --speedup times faster: continuous sampling keeps pace
        return FlightOptions(url=url, log_path=log_path, strategy=strategy,
                             reference="SRL" if reference == "SRL" else "DRL",
                             control=args.control,
                             time_scale=speedup if args.sitl_stub else 1.0,
                             connect_timeout_s=args.connect_timeout,
                             take_over=args.take_over,
                             link_events=relay.report if relay else None,
                             vehicle_url=relay.vehicle_url if relay else None,
                             on_summary=flights.append)

    async def fly_via(url: str, radio: RadioDriver) -> FlightSummary:
        if link.signing_key_file is None:
            handed.append(radio)
            return await fly(mission, options(url, None), print, radio)
        async with SigningRelay(url, link.signing_key_file, require_signed=link.require_signed,
                                link_id=link.link_id) as relay:
            print(relay.describe())
            handed.append(radio)
            return await fly(mission, options(relay.url, relay), print, radio)

    async def main(radio: RadioDriver) -> int:
        async with live_views(log_path, serve_at=serve_at, cot=cot, uid=mission.name,
                              tiles=tiles):
            if vehicle_url is not None:
                summary = await fly_via(vehicle_url, radio)
            else:
                o = mission.origin
                home = (DEFAULT_STUB_HOME if o.lat_deg is None or o.lon_deg is None
                        else (o.lat_deg, o.lon_deg, o.alt_m))
                # a signed link's stub holds the key and, as a vehicle on a radio link,
                # refuses unsigned frames
                signing = (() if link.signing_key_file is None
                           else ("--signing-key", link.signing_key_file, "--require-signed"))
                with StubProcess(*home, speedup=speedup, extra_args=signing) as stub:
                    summary = await fly_via(stub.url, radio)
        print(format_flight_summary(summary))
        return 0

    try:
        # the receiver opens before any look at the link, stub or relay: one that cannot open
        # here is its one line, with nothing to stop
        radio = _radio(args, mission, log_path)
        try:
            if vehicle_url is not None and link.signing_key_file is None:
                refuse_signed_link(vehicle_url, min(LOOK_TIMEOUT_S, args.connect_timeout))
            return asyncio.run(main(radio))
        finally:
            if not handed:
                asyncio.run(radio.close())
    except KeyboardInterrupt:
        print(format_interrupted_summary(flights[-1] if flights else None))
        raise
