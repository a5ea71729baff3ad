"""``companion keygen``: write a new MAVLink 2 signing key."""

from __future__ import annotations

import argparse

from companion.link.key_file import KEY_BYTES, generate_key, write_key_file

NAME = "keygen"
HELP = f"write a new {KEY_BYTES}-byte MAVLink 2 signing key (mode 0600; never overwrites)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyfile", help="the key file to create, e.g. ~/.config/companion/uav1.key")


def run(args: argparse.Namespace) -> int:
    path = write_key_file(args.keyfile, generate_key())
    print(f"wrote a {KEY_BYTES}-byte signing key to {path} (mode 0600); install it on the "
          f"vehicle over USB with `companion signing setup --connect URL {path} --i-am-on-usb`")
    return 0
