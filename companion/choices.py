"""Choosing names from a known list: strategies, references, anything a command line or a
sweep file names by a comma-separated list."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence

from companion.errors import ConfigError


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """"; did you mean 'x'?" for the closest of ``known`` (any case), or ""."""
    lookup = {k.lower(): k for k in known}
    close = difflib.get_close_matches(word.lower(), list(lookup), n=1, cutoff=0.6)
    return f"; did you mean {lookup[close[0]]!r}?" if close else ""


def names(value: str, known: Sequence[str], flag: str) -> tuple[str, ...]:
    """A comma-separated list checked against ``known`` ("all" for every one), case-insensitive."""
    if value.strip().lower() == "all":
        return tuple(known)
    chosen = tuple(v.strip() for v in value.split(",") if v.strip())
    lookup = {k.upper(): k for k in known}
    unknown = [n for n in chosen if n.upper() not in lookup]
    if not chosen:
        raise ConfigError(flag, f"empty list; use 'all' or a list of {', '.join(known)}")
    if unknown:
        raise ConfigError(flag, f"unknown {unknown[0]!r}{did_you_mean(unknown[0], known)} "
                                f"(use 'all' or a list of {', '.join(known)})")
    return tuple(lookup[n.upper()] for n in chosen)


def one_name(value: str, known: Sequence[str], flag: str) -> str:
    """One name of ``known``, case-insensitive; the same one-line error for an unknown name,
    an empty value, 'all' and a list."""
    lookup = {k.upper(): k for k in known}
    name = value.strip()
    if name.upper() in lookup:
        return lookup[name.upper()]
    if not name or name.lower() == "all" or "," in name:
        raise ConfigError(flag, f"name one of {', '.join(known)}, got {value!r}")
    raise ConfigError(flag, f"unknown {name!r}{did_you_mean(name, known)} "
                            f"(name one of {', '.join(known)})")
