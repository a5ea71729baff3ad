"""The parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET -> PARAM_VALUE)."""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .identity import AutopilotProfile

logger = logging.getLogger(__name__)

_INT_TYPES = frozenset(
    {
        mavlink.MAV_PARAM_TYPE_UINT8,
        mavlink.MAV_PARAM_TYPE_INT8,
        mavlink.MAV_PARAM_TYPE_UINT16,
        mavlink.MAV_PARAM_TYPE_INT16,
        mavlink.MAV_PARAM_TYPE_UINT32,
        mavlink.MAV_PARAM_TYPE_INT32,
    }
)


class ParamServer:
    """The vehicle's parameters, with PX4's bytewise or ArduPilot's C-cast integer encoding.

    ``on_changed`` is called after every accepted PARAM_SET so the vehicle can re-read limits.
    """

    def __init__(
        self,
        *,
        profile: AutopilotProfile,
        mav: mavlink.MAVLink,
        send: Callable[[mavlink.MAVLink_message], None],
        on_changed: Callable[[], None],
        overrides: dict[str, float] | None = None,
    ) -> None:
        self._bytewise = bool(
            profile.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        )
        self._types = {spec.name: spec.param_type for spec in profile.params}
        self._values = {spec.name: float(spec.default) for spec in profile.params}
        for name, value in (overrides or {}).items():
            if name not in self._values:
                raise KeyError(f"unknown {profile.name} parameter {name!r}")
            self._values[name] = float(value)
        self._names = list(self._values)
        self._mav = mav
        self._send = send
        self._on_changed = on_changed
        self._handlers: dict[int, Callable[[mavlink.MAVLink_message], None]] = {
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_request_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_request_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._on_set,
        }

    @property
    def message_ids(self) -> frozenset[int]:
        """MAVLink message ids this server handles."""
        return frozenset(self._handlers)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        """Process one parameter-protocol message."""
        self._handlers[msg.get_msgId()](msg)

    def _encode(self, name: str) -> float:
        value = self._values[name]
        if self._bytewise and self._types[name] in _INT_TYPES:
            return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
        return value

    def _decode(self, name: str, wire_value: float) -> float:
        if self._bytewise and self._types[name] in _INT_TYPES:
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return float(wire_value)

    def _send_value(self, name: str) -> None:
        index = self._names.index(name)
        self._send(
            self._mav.param_value_encode(
                name.encode(), self._encode(name), self._types[name], len(self._names), index
            )
        )

    def _on_request_list(self, _msg: mavlink.MAVLink_message) -> None:
        for name in self._names:
            self._send_value(name)

    def _on_request_read(self, msg: mavlink.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index < len(self._names):
                self._send_value(self._names[msg.param_index])
            return
        if name in self._values:
            self._send_value(name)
        else:
            logger.info("PARAM_REQUEST_READ for unknown parameter %r", name)

    def _on_set(self, msg: mavlink.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        if name not in self._values:
            logger.info("PARAM_SET for unknown parameter %r ignored", name)
            return
        self._values[name] = self._decode(name, msg.param_value)
        logger.info("parameter %s = %g", name, self._values[name])
        self._send_value(name)
        self._on_changed()


def _param_name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", errors="replace")
    return param_id.rstrip("\x00")
