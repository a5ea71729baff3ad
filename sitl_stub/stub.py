"""One simulated vehicle on one UDP link, run on the asyncio loop: the Python API.

Example::

    home = GeoPoint(lat_deg=35.7275, lon_deg=-78.696, alt_amsl_m=0.0)
    vehicle = VehicleConfig(profile=PX4, home=home)
    config = StubConfig(vehicle=vehicle, connect="udpout:127.0.0.1:14540", speedup=20)
    async with SitlStub(config) as stub:
        ...  # fly it with MAVSDK; stub.vehicle.snapshot() is the ground truth
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .clock import SimClock
from .link import Endpoint, LinkFaults, MavlinkLink
from .state import VehicleConfig
from .vehicle import Vehicle

logger = logging.getLogger(__name__)

TICK_WALL_S = 0.005  # how often the loop wakes to advance simulated time
PHYSICS_DT_S = 0.05  # simulated seconds per physics step


@dataclass(frozen=True, kw_only=True)
class StubConfig:
    """A vehicle, where it talks (``udpout:HOST:PORT`` or ``udpin:HOST:PORT``), how fast
    simulated time runs (1 to 100 times the wall clock), the link faults, and MAVLink 2 signing:
    the 32-byte key (None: unsigned until a SETUP_SIGNING) and whether unsigned frames are
    dropped while a key is active (sitl_stub.signing)."""

    vehicle: VehicleConfig
    connect: str = "udpout:127.0.0.1:14540"
    speedup: float = 1.0
    faults: LinkFaults = field(default_factory=LinkFaults)
    signing_key: bytes | None = None
    require_signed: bool = False


class SitlStub:
    """Runs one vehicle: ``start()``/``stop()`` or ``async with``; ``run()`` in a TaskGroup."""

    def __init__(self, config: StubConfig) -> None:
        self.config = config
        self.clock = SimClock(config.speedup)
        vcfg = config.vehicle
        self.link = MavlinkLink(
            endpoint=Endpoint.parse(config.connect),
            system_id=vcfg.system_id,
            component_id=vcfg.component_id,
            on_message=self._on_message,
            t_sim_s=self.clock.t_sim_s,
            faults=config.faults,
            seed=vcfg.seed,
            signing_key=config.signing_key,
            require_signed=config.require_signed,
        )
        self.vehicle = Vehicle(
            vcfg,
            mav=self.link.mav,
            send=self.link.send,
            time_unix_usec=self.clock.time_unix_usec,
            speedup=config.speedup,
        )
        self._task: asyncio.Task[None] | None = None
        self._opened = asyncio.Event()

    def _on_message(self, msg: mavlink.MAVLink_message) -> None:
        self.vehicle.handle(msg)

    def set_link_faults(self, faults: LinkFaults) -> None:
        """Replace the link faults while running."""
        self.link.faults = faults

    async def run(self) -> None:
        """Open the link and simulate until cancelled."""
        await self.link.open()
        self.clock.reset()
        self._opened.set()
        try:
            while True:
                self._advance()
                await asyncio.sleep(TICK_WALL_S)
        finally:
            self.link.close()
            logger.info("sys %d stopped", self.config.vehicle.system_id)

    def _advance(self) -> None:
        target_s = self.clock.t_sim_s()
        vehicle = self.vehicle
        while vehicle.t_sim_s + PHYSICS_DT_S <= target_s:
            vehicle.step(PHYSICS_DT_S)
        vehicle.mission.poll()

    async def start(self) -> None:
        """Start simulating in a background task (stopped by ``stop()``)."""
        if self._task is not None:
            raise RuntimeError("stub already started")
        self._task = asyncio.create_task(self.run(), name=f"sitl-stub-{self.config.connect}")
        opened = asyncio.ensure_future(self._opened.wait())
        done, _ = await asyncio.wait({opened, self._task}, return_when=asyncio.FIRST_COMPLETED)
        if self._task in done:
            opened.cancel()
            await self._task  # re-raises why the link did not open

    async def stop(self) -> None:
        """Stop the background task and close the link."""
        task, self._task = self._task, None
        if task is None:
            return
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            if not task.cancelled():
                raise

    async def __aenter__(self) -> SitlStub:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.stop()
