"""The companion's exception tree.

Every error the companion raises on purpose derives from :class:`CompanionError`; the CLI is
the one place that catches it, prints ``TypeName: message`` on one line and exits non-zero.

::

    CompanionError
    ├── ConfigError            a mission/sweep file or a command-line value is invalid (exit 2)
    ├── FieldLogError          a field log cannot be written or read
    ├── VehicleError           the vehicle cannot be reached or refused a step (MAVSDK's reason)
    │   └── NeedsOptionError   it can be flown only with an option the command lacks: one busy
    │                          with another flight (--take-over), a signed link (--signing-key)
    │                          (exit 2)
    ├── ReceiverError          an SDR cannot be opened, configured or read (the device's reason)
    ├── WorkerError            a worker process of a parallel job died (its signal or exit code)
    └── TerminatedError        a long command was stopped from outside by SIGTERM (exit 143)
"""

from __future__ import annotations


def one_line(text: str) -> str:
    """``text`` with every unprintable character (a newline in a YAML key, a NUL from a damaged
    file) written as its escape, so that an error stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class CompanionError(Exception):
    """Root of every error the companion raises deliberately; its message is one line."""

    exit_code: int = 1

    def __init__(self, message: str = "") -> None:
        super().__init__(one_line(message))


class ConfigError(CompanionError):
    """Invalid mission file or option; the message names the field and the fix."""

    exit_code = 2

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem


class FieldLogError(CompanionError):
    """A field log cannot be read (missing, no header, unknown schema) or is closed."""


class VehicleError(CompanionError):
    """The vehicle link or a vehicle command failed; the message carries the vehicle's reason,
    and ``result`` the MAVSDK result of a command the vehicle or MAVSDK refused (its enum name:
    ``DENIED``, ``BUSY``, ``TIMEOUT``, ``UNSUPPORTED``...; None for anything else, a timeout of
    our own included)."""

    exit_code = 3

    def __init__(self, message: str = "", result: str | None = None) -> None:
        super().__init__(message)
        self.result = result


class NeedsOptionError(VehicleError):
    """The vehicle answered, but flying it as asked needs an option the command lacks (it is
    armed or in a mission: ``--take-over``; it signs its link: ``--signing-key``); the message
    says what the vehicle is doing and names the option. Nothing has been sent to it."""

    exit_code = 2


class ReceiverError(CompanionError):
    """An SDR could not be opened, configured or read; the message carries the device's reason.
    The flight loop logs it as ``radio_error`` and flies on."""


class WorkerError(CompanionError):
    """A worker process of a parallel job (``companion simulate``'s chunk pool) died: killed by
    a signal (out of memory, a crash in compiled code) or exited; the message names the worker,
    how it died and what was lost."""


class TerminatedError(CompanionError):
    """A long command (``companion simulate``) was sent SIGTERM from outside: a time limit
    (``timeout``), a job scheduler or a kill. One line saying so and for how long it ran, instead
    of a silent exit."""

    exit_code = 143
