"""The ``pneuwrex`` command: one entry point, each subcommand in its own module.

Subcommand modules are imported only when used, so ``pneuwrex characterize`` never
loads the web server and ``pneuwrex serve`` never loads matplotlib. Each module defines
``add_arguments(parser)`` and ``main(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("server.cli_serve", "run the console: runtime thread, API, pages and 3D view"),
    "db": ("server.cli_db", "database migrations (upgrade, downgrade, current)"),
    "user": ("server.cli_user", "create users (reads the password from standard input)"),
    "characterize": ("control.rig.characterize", "measure and fit a servovalve flow map"),
    "calibrate": ("control.calibrate", "learn the device's own weight map (no patient)"),
    "simulate": ("control.experiments.cli_simulate", "run one scenario on the simulated rig"),
    "reproduce": ("control.experiments.cli_reproduce", "reproduce the paper's section 4"),
    "bench": ("control.bench", "benchmarks: laws, controller step, plant, loop, API"),
    "rig-emulator": ("control.rig.emulator", "serve the rig protocol from a simulated rig"),
}


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; only the selected subcommand's module is imported."""
    parser = argparse.ArgumentParser(prog="pneuwrex", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        if name == selected:
            module = importlib.import_module(module_name)
            module.add_arguments(sub)
            sub.set_defaults(_main=module.main)
    return parser


def _version() -> str:
    from control import __version__

    return f"pneuwrex {__version__}"


def main(argv: list[str] | None = None) -> int:
    """Run ``pneuwrex``; returns the process exit code."""
    argv = sys.argv[1:] if argv is None else argv
    selected = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(selected if selected in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return int(args._main(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
