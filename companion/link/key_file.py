"""MAVLink 2 signing key files: a new 32-byte secret, written owner-only and never over
another, read back with a one-line error naming the field. No pymavlink here, so that the
command line's help (``companion keygen``) starts at once."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from companion.errors import ConfigError

KEY_BYTES = 32


def generate_key() -> bytes:
    """A new 32-byte secret from the operating system's random source."""
    return os.urandom(KEY_BYTES)


def write_key_file(path: str | Path, key: bytes) -> Path:
    """Write ``key`` to a new file readable by its owner only (mode 0600); never overwrites."""
    p = Path(path)
    if len(key) != KEY_BYTES:
        raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise ConfigError(str(p), "already exists; a key file is never overwritten (remove it "
                                  "first if you mean to replace the key)") from None
    except OSError as e:
        raise ConfigError(str(p), f"cannot create the key file ({e.strerror})") from None
    with os.fdopen(fd, "wb") as f:
        f.write(key)
        f.flush()
        os.fsync(f.fileno())
    return p


def read_key_file(path: str | Path, field: str = "--signing-key") -> bytes:
    """The 32-byte key in ``path``; a ConfigError naming ``field`` if it is missing, the wrong
    size, or readable by anyone but its owner (as ssh refuses such a private key)."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        data = p.read_bytes()
    except OSError as e:
        raise ConfigError(field, f"cannot read the key file {p} ({e.strerror}); "
                                 f"make one with `companion keygen {p}`") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(field, f"{p} is readable by others (mode {stat.S_IMODE(mode):04o}); "
                                 f"run `chmod 600 {p}`")
    if len(data) != KEY_BYTES:
        raise ConfigError(field, f"{p} holds {len(data)} bytes, a signing key is {KEY_BYTES} "
                                 f"(make one with `companion keygen`)")
    return data
