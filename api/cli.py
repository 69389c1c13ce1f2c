"""The ``evplan`` command line.

Exit status 2 is bad input: a usage error (an unknown option, a missing argument) or an
input the command rejects. Its message is on stderr; with ``--json`` it is also one JSON
object on stdout, ``{"error": ..., "command": ..., "exit_code": 2}``, for the program that
reads it.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys

from planner.errors import PlannerFault  # light: no numerical imports

# subcommand -> module in api.commands
COMMANDS = {
    "estimate": "estimate",
    "calibrate": "calibrate",
    "reproduce": "reproduce",
    "validate": "validate",
    "route": "route",
    "scenario": "scenario",
    "serve": "serve",
    "fleet": "fleet",
    "route-batch": "route_batch",
}


class UsageError(Exception):
    """A usage error of the command line, raised by :class:`Parser` (instead of argparse's
    printing and exit) for :func:`main` to answer.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The parser (the command's or a subcommand's) that found the error.
    message : str
        argparse's message, e.g. ``"the following arguments are required: QUERY.json"``.
    """

    def __init__(self, parser: argparse.ArgumentParser, message: str):
        super().__init__(message)
        self.parser = parser
        self.message = message


class Parser(argparse.ArgumentParser):
    """The argument parser of ``evplan`` and its subcommands (argparse makes subparsers of
    the parser's class): a usage error raises :class:`UsageError`; ``--help`` still prints
    and exits."""

    def error(self, message: str):
        raise UsageError(self, message)


def _wants_json(argv: list[str]) -> bool:
    """Whether ``--json`` (or an abbreviation of it, which argparse accepts) is among the
    options of ``argv``."""
    for arg in argv:
        if arg == "--":
            return False
        if len(arg) > 2 and "--json".startswith(arg.split("=", 1)[0]):
            return True
    return False


def _subcommand_parser(parser: argparse.ArgumentParser, argv: list[str]):
    """The parser of the (sub)command that ``argv`` names (``fleet estimate ...``: that of
    ``evplan fleet estimate``), ``parser`` when it names none."""
    for arg in argv:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or arg not in subs[0].choices:
            break
        parser = subs[0].choices[arg]
    return parser


def _usage_error(parser: argparse.ArgumentParser, exc: UsageError, argv: list[str]) -> int:
    """Answer a usage error as argparse does (usage and message on stderr) and, with
    ``--json``, as one JSON object on stdout; exit status 2."""
    if _wants_json(argv):
        command = argv[0] if argv and argv[0] in COMMANDS else None
        print(json.dumps({"error": exc.message, "command": command, "exit_code": 2}))
    # arguments no subcommand took are reported by the top parser: show the subcommand's usage
    at = _subcommand_parser(parser, argv) if exc.parser is parser else exc.parser
    at.print_usage(sys.stderr)
    print(f"{at.prog}: error: {exc.message}", file=sys.stderr)
    return 2


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="evplan",
        description=(
            "Energy-aware route planning for off-road electric vehicles, with power "
            "consumption estimated from GNSS positions."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(f"api.commands.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"api.commands.{module_name}":
                continue
            raise
        p = sub.add_parser(
            name,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        return _usage_error(parser, exc, argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``evplan route ... | head -1``): no traceback; stdout is
        # pointed at devnull so that the interpreter's final flush does not fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except PlannerFault as exc:  # valid input, a fault of the planner: exit 1, not "bad input"
        msg = f"{exc} (a fault of the planner, not of the input)"
        if getattr(args, "json", False):
            print(json.dumps({"error": msg, "command": args.command, "exit_code": 1}))
        print(f"evplan {args.command}: internal error: {msg}", file=sys.stderr)
        return 1
    except (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, KeyError) as exc:
        # Clear one-line errors for bad input; tracebacks are for bugs.
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        if getattr(args, "json", False):  # programs read one JSON object on stdout
            error = {"error": str(msg), "command": args.command, "exit_code": 2}
            print(json.dumps(error))
        print(f"evplan {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
