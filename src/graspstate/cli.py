"""The ``graspstate`` command: a thin argparse layer over functions callable from Python.

Each sub-command lives in its own section: an ``_add_<name>`` function that declares the
arguments and a handler that imports lazily (so ``graspstate --help`` stays fast) and calls the
library function.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

Handler = Callable[[argparse.Namespace], int]
_COMMANDS: list[tuple[str, str, Callable[[argparse.ArgumentParser], None], Handler]] = []


def command(name: str, help: str):
    """Register ``fn(args) -> exit code`` as sub-command ``name``; its arguments come from ``fn.add``."""

    def wrap(fn):
        _COMMANDS.append((name, help, getattr(fn, "add", lambda p: None), fn))
        return fn

    return wrap


def arguments(adder: Callable[[argparse.ArgumentParser], None]):
    def wrap(fn):
        fn.add = adder
        return fn

    return wrap


# Each concern owns one section below. Pattern:
#
#   def _add_info(p: argparse.ArgumentParser) -> None:
#       p.add_argument("root")
#
#   @command("info", "table of objects, cases per label, frames per case, rates")
#   @arguments(_add_info)
#   def _info(args) -> int:
#       from graspstate.data.summary import print_info   # lazy import
#       return print_info(args.root)

# ------------------------------------------------------------------ data: info, validate

# ------------------------------------------------------------------ models: models, export

# ------------------------------------------------------------------ training: train, evaluate, sweep

# ------------------------------------------------------------------ sim: simulate

# ------------------------------------------------------------------ control: control, demo



def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="graspstate", description=__doc__.splitlines()[0])
    from graspstate import __version__

    parser.add_argument("--version", action="version", version=f"graspstate {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text, add, fn in _COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        add(p)
        p.set_defaults(_handler=fn)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_handler", None):
        parser.print_help()
        return 2
    try:
        return int(args._handler(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
