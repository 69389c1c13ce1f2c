"""The ``evplan`` command line."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
    args = parser.parse_args(argv)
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
    except (ValueError, FileNotFoundError, KeyError) as exc:
        # Clear one-line errors for bad input; tracebacks are for bugs.
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        if getattr(args, "json", False):  # programs read one JSON object on stdout
            error = {"error": str(msg), "command": args.command, "exit_code": 2}
            print(json.dumps(error))
        print(f"evplan {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
