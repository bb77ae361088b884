"""The ``vibro-openmm`` command.

Subcommands live in their own modules: each module listed in :data:`SUBCOMMAND_MODULES` defines
``register(subparsers)``, which adds its parser and sets ``func`` (called with the parsed arguments,
returning the exit code). A :class:`~vibro_openmm.errors.UserError` is printed without a traceback
and gives exit code 2; a :class:`~vibro_openmm.errors.RunInterrupted` (Ctrl-C or SIGTERM, the
checkpoint written at a block boundary) likewise, with exit code 130.
"""

import argparse
import importlib
import sys

from . import __version__
from .errors import RunInterrupted, UserError

#: Modules that add a subcommand, in the order of the help text.
SUBCOMMAND_MODULES = [
    "vibro_openmm.job",
    "vibro_openmm.inspection",
    "vibro_openmm.validation",
    "vibro_openmm.report",
    "vibro_openmm.animation",
    "vibro_openmm.vtk_export",
    "vibro_openmm.study",
]


def build_parser():
    """The argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="vibro-openmm",
        description="DEM of vibro-impact surface hardening and vibratory finishing, on OpenMM")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv=None):
    """Run the command line; return the exit code (0 ok, 1 a check failed, 2 a user error, 130 a
    run interrupted by SIGINT or SIGTERM at a block boundary)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as err:
        print(f"vibro-openmm: error: {err}", file=sys.stderr)
        return 2
    except RunInterrupted as err:
        print(f"vibro-openmm: {err}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
