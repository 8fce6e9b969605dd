"""The ``scanseg`` command line: one subcommand per module of :mod:`service.cli`.

Each subcommand module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``. Options may also come from ``SCANSEG_<OPTION>`` environment variables
(a flag beats a variable). Exit status: 0 success, 2 bad usage, 1 runtime failure, with a
one-line message on stderr (no traceback unless ``--debug``).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from scanseg.errors import ConfigError, ScansegError

#: Subcommand modules, in the order ``scanseg --help`` lists them.
COMMANDS: tuple[str, ...] = (
    "demo",
    "serve",
    "fakesensor",
    "decode",
    "segment",
    "record",
    "echo",
    "plot",
    "bench",
    "eval",
)


class UsageError(ConfigError):
    """Bad command-line usage (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse would exit(2) itself; keep one path
        raise UsageError(f"{self.prog}: {message}")


def _apply_env_defaults(parser: argparse.ArgumentParser, command: str) -> None:
    """Let ``SCANSEG_<OPTION>`` set any long option's default (flags still win)."""
    for action in parser._actions:
        longs = [s for s in action.option_strings if s.startswith("--")]
        if not longs or action.dest in ("help", "debug"):
            continue
        var = "SCANSEG_" + longs[0][2:].upper().replace("-", "_")
        raw = os.environ.get(var)
        if raw is None:
            continue
        if isinstance(action, argparse._StoreTrueAction):
            value: object = raw.strip().lower() in ("1", "true", "yes", "on")
        elif isinstance(action, argparse._AppendAction):
            value = [action.type(v) if action.type else v for v in raw.split(",") if v]
        elif action.type is not None:
            try:
                value = action.type(raw)
            except (TypeError, ValueError) as exc:
                raise UsageError(f"scanseg {command}: {var}={raw!r}: {exc}") from exc
        else:
            value = raw
        if action.choices is not None and value not in action.choices:
            raise UsageError(f"scanseg {command}: {var}={raw!r} is not one of {action.choices}")
        action.default = value
        action.required = False


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    parser = _Parser(prog="scanseg", description="SICK LMS100 line extraction stack")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    modules: dict[str, object] = {}
    for name in COMMANDS:
        module = importlib.import_module(f"service.cli.{name}")
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        p.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
        module.add_arguments(p)
        _apply_env_defaults(p, module.NAME)
        modules[module.NAME] = module
    return parser, modules


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    try:
        parser, modules = build_parser()
        args = parser.parse_args(argv)
        debug = debug or bool(getattr(args, "debug", False))
        logging.basicConfig(
            level=logging.DEBUG if debug else logging.INFO,
            format="%(asctime)s %(levelname)s %(name)s: %(message)s",
            stream=sys.stderr,
        )
        if not args.command:
            parser.print_help()
            return 2
        return int(modules[args.command].run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except ConfigError as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (ScansegError, OSError) as exc:
        if debug:
            raise
        print(f"error: {exc} (run with --debug for details)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
