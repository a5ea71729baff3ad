"""Choosing names from a known list: strategies, references, anything a command line or a
sweep file names by a comma-separated list."""

from __future__ import annotations

from collections.abc import Sequence

from companion.errors import ConfigError


def names(value: str, known: Sequence[str], flag: str) -> tuple[str, ...]:
    """A comma-separated list checked against ``known`` ("all" for every one), case-insensitive."""
    if value.strip().lower() == "all":
        return tuple(known)
    chosen = tuple(v.strip() for v in value.split(",") if v.strip())
    lookup = {k.upper(): k for k in known}
    unknown = [n for n in chosen if n.upper() not in lookup]
    if unknown or not chosen:
        raise ConfigError(flag, f"unknown {', '.join(unknown) or 'empty list'}; "
                                f"use 'all' or a list of {', '.join(known)}")
    return tuple(lookup[n.upper()] for n in chosen)
