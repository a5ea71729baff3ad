"""One module per ``companion`` subcommand.

Each module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; the
CLI discovers them here (in alphabetical order), so adding a command touches no other file.
"""
