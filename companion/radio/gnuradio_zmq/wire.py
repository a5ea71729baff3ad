"""What a GNU Radio ZMQ PUB Sink sends, and the items of one of its messages.

The sink (gr-zeromq 3.10, ``base_sink_impl::send_message``) sends one ZMQ message per call of
its work function, carrying that call's items as the raw bytes of the flowgraph's buffer (host
order: little-endian on every platform GNU Radio ships for). With a ``key`` set, each message is
two frames, the key then the data. With ``pass_tags`` on, the data frame starts with a tag
header (``tag_headers.cc``): magic 0x5FF0 (uint16), version 1 (uint8), the absolute offset of
the first item and the number of tags (uint64 each, host order), then per tag its offset
(uint64) and three PMTs (key, value, srcid) in PMT serialization (big-endian, type byte first,
``pmt_serialize.cc``); the items follow. The header is skipped; the tags are not used.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import numpy.typing as npt

TAG_HEADER = struct.Struct("<HBQQ")
"""magic, version, offset of the first item, tag count."""
TAG_MAGIC, TAG_VERSION = 0x5FF0, 1
TAG_OFFSET = struct.Struct("<Q")
_U16, _U32 = struct.Struct(">H"), struct.Struct(">I")
PMT_FIXED = {0x00: 0, 0x01: 0, 0x06: 0, 0x03: 4, 0x04: 8, 0x05: 16, 0x0B: 8, 0x0D: 8}
"""PMT types of a fixed payload size (bytes): true, false, null, int32, double, complex,
uint64, int64."""
PMT_SYMBOL, PMT_PAIR, PMT_DICT, PMT_VECTOR, PMT_UNIFORM, PMT_TUPLE = 2, 7, 9, 8, 10, 12
UNIFORM_ITEM_BYTES = (1, 1, 2, 2, 4, 4, 8, 8, 4, 8, 8, 16)
"""Element size (bytes) of a uniform vector by subtype: u8 s8 u16 s16 u32 s32 u64 s64 f32 f64
c32 c64."""


class WireError(ValueError):
    """A message that is not what the configured sink sends."""


def _pmt_end(data: memoryview, pos: int) -> int:
    """The offset just past the serialized PMT starting at ``pos``."""
    kind = data[pos]
    pos += 1
    if kind in PMT_FIXED:
        return pos + PMT_FIXED[kind]
    if kind == PMT_SYMBOL:
        return pos + 2 + _U16.unpack_from(data, pos)[0]
    if kind in (PMT_PAIR, PMT_DICT):
        return _pmt_end(data, _pmt_end(data, pos))
    if kind in (PMT_VECTOR, PMT_TUPLE):
        count = _U32.unpack_from(data, pos)[0]
        pos += 4
        for _ in range(count):
            pos = _pmt_end(data, pos)
        return pos
    if kind == PMT_UNIFORM:
        subtype = data[pos] & 0x7F  # the high bit is an endianness flag, never set
        count, pad = _U32.unpack_from(data, pos + 1)[0], data[pos + 5]
        if subtype >= len(UNIFORM_ITEM_BYTES):
            raise WireError(f"unknown PMT uniform vector type {subtype}")
        return pos + 6 + pad + count * UNIFORM_ITEM_BYTES[subtype]
    raise WireError(f"unknown PMT type {kind:#04x}")


def skip_tag_header(data: memoryview) -> int:
    """The offset of the first item in a message of a sink with ``pass_tags`` on."""
    try:
        magic, version, _, tags = TAG_HEADER.unpack_from(data)
        if (magic, version) != (TAG_MAGIC, TAG_VERSION):
            raise WireError(f"no GNU Radio tag header (starts {bytes(data[:3]).hex()}; "
                            "is the sink's pass_tags off? then set radio.options.pass_tags: "
                            "false)")
        pos = TAG_HEADER.size
        for _ in range(tags):
            pos += TAG_OFFSET.size
            for _ in range(3):  # key, value, srcid
                pos = _pmt_end(data, pos)
    except (struct.error, IndexError) as e:
        raise WireError("a tag header cut short") from e
    if pos > len(data):
        raise WireError("a tag header cut short")
    return pos


def items(message: memoryview, dtype: np.dtype[Any], pass_tags: bool) -> npt.NDArray[Any]:
    """The items of one data frame, as the sink's ``dtype``."""
    start = skip_tag_header(message) if pass_tags else 0
    size = len(message) - start
    if size % dtype.itemsize:
        hint = "" if pass_tags else ("; is the sink's pass_tags on? then set "
                                     "radio.options.pass_tags: true")
        raise WireError(f"a message of {size} bytes is not a whole number of "
                        f"{dtype.itemsize}-byte {dtype.name} items (the sink's type or vector "
                        f"length differ{hint})")
    return np.frombuffer(message, dtype=dtype, offset=start)

