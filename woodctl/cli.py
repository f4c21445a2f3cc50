"""The ``woodctl`` command: thin dispatch to ``woodctl.commands.<name>``.

Each sub-command lives in its own module with two functions,
``add_arguments(parser)`` and ``run(ns) -> int``.  Only the module of the
sub-command being run is imported, so ``woodctl stream`` never pays for
CasADi or matplotlib.  Every :class:`~woodctl.errors.WoodctlError` becomes one
line on stderr and its exit code; argparse errors exit 2 with one line.
"""

from __future__ import annotations

from .base import startup as _startup

# before the imports (``woodctl`` installed it already when it imported the package)
_EARLY = _startup.install_early_handlers() if _startup.is_console_script() or __name__ == "__main__" else False

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from collections.abc import Sequence  # noqa: E402

from . import __version__  # noqa: E402
from .errors import WoodctlError, one_line  # noqa: E402

COMMANDS: dict[str, str] = {
    "plan": "plan a trajectory for a task file and write a plan file",
    "verify": "check a plan file's exact peaks against its limits",
    "bench": "run the swarm benchmark suite (the paper's Table 3, Figure 9)",
    "plot": "plot a plan (joint curves, or the Cartesian path)",
    "stream": "stream a plan to CiA 402 drives over CAN",
    "demo": "plan the paper's task and stream it to simulated drives",
    "move": "move the axes from where they stand to a goal (point to point, jerk-limited)",
    "jog": "jog one joint at a time by steps or continuously, with a deadman",
    "home": "home the drives of a task's [can.homing] (CiA 402 homing mode)",
}


class _Parser(argparse.ArgumentParser):
    """argparse parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {one_line(message)}\n")
        raise SystemExit(2)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; import only ``command``'s module (none when None)."""
    parser = _Parser(prog="woodctl", description="time-optimal trajectories for woodworking manipulators")
    parser.add_argument("--version", action="version", version=f"woodctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if command == name:
            module = importlib.import_module(f"woodctl.commands.{name}")
            module.add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``woodctl`` console script; returns the exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    if threading.current_thread() is threading.main_thread() and argv is None:
        # SIGINT, SIGTERM, SIGHUP: KeyboardInterrupt, one line, exit 130 (the executor installs its own while
        # it streams); a closed stdout stops the status lines only
        _startup.install_run_handlers()
        _startup.protect_stdout()
    command = next((a for a in args if not a.startswith("-")), None)
    if command not in COMMANDS:
        command = None if not args or args[0] in ("-h", "--help") else command
    try:
        parser = build_parser(command if command in COMMANDS else None)
        ns = parser.parse_args(args)
        if ns.command is None:
            parser.print_help(sys.stderr)
            return 2
        module = importlib.import_module(f"woodctl.commands.{ns.command}")
        return int(module.run(ns) or 0)
    except WoodctlError as exc:
        sys.stderr.write(f"woodctl: error: {one_line(exc)}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        name = _startup.last_signal()
        sys.stderr.write(f"woodctl: interrupted{f' ({name})' if name else ''}\n")
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
