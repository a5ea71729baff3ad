"""``companion signing setup``: install a signing key on the vehicle (SETUP_SIGNING)."""

from __future__ import annotations

import argparse

from companion.errors import ConfigError

NAME = "signing"
HELP = "MAVLink 2 signing: install a key on the vehicle over a trusted link (docs/security.md)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    setup = sub.add_parser("setup", help="send the key to the vehicle with SETUP_SIGNING",
                           description="send the key to the vehicle with SETUP_SIGNING and wait "
                                       "until it signs with it")
    setup.add_argument("keyfile", help="the key file (companion keygen)")
    setup.add_argument("--connect", required=True,
                       help="the vehicle's USB link, e.g. serial:///dev/ttyACM0:115200")
    setup.add_argument("--i-am-on-usb", action="store_true",
                       help="confirm that this link is one nobody else can hear: "
                            "SETUP_SIGNING carries the key in the clear")


def run(args: argparse.Namespace) -> int:
    from companion.link.key_file import read_key_file
    from companion.link.setup import install_key

    if not args.i_am_on_usb:
        raise ConfigError("--i-am-on-usb", "SETUP_SIGNING sends the key in the clear; run it "
                                           "only over a USB cable and say so with --i-am-on-usb")
    key = read_key_file(args.keyfile, "keyfile")
    vehicle = install_key(args.connect, key)
    print(f"system {vehicle.system_id} component {vehicle.component_id} now signs with "
          f"{args.keyfile}")
    return 0
