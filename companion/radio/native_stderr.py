"""What native libraries print straight to the process's stderr, kept off the operator's
terminal: SoapySDR's modules (avahi, UHD, ALSA, ...) write a dozen lines there while a device
is enumerated and opened, even when none is found, around the one-line error that matters."""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def native_stderr_logged(logger: logging.Logger, what: str) -> Iterator[None]:
    """While the block runs, file descriptor 2 goes to a temporary file; afterwards what was
    written there is logged at DEBUG as ``what`` said it (``companion -v`` shows it)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as caught:
        os.dup2(caught.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            text = caught.read().decode(errors="replace").strip()
            if text:
                logger.debug("%s said on stderr: %s", what, text)
