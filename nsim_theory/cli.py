"""The ``nsim`` command: one entry point that assembles every package's subcommands.

Subcommands register themselves through the ``nsim.commands`` entry-point group
(see pyproject.toml): each entry is a function ``register(subparsers)`` that adds a
parser and sets ``handler=callable(args) -> int``. So ``nsim_theory`` never imports
``lattice``, and a package that is not importable simply contributes no command.
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib.metadata import entry_points
from typing import Sequence

from .errors import NsimError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nsim", description="Check and apply Nonlinear Stress Inference Microscopy (NSIM).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for ep in sorted(entry_points(group="nsim.commands"), key=lambda e: e.name):
        try:
            register = ep.load()
        except ImportError:  # a package of the distribution that is not importable here
            continue
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nsim``; return the exit status (0 ok, 1 a check failed, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "handler", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except NsimError as exc:
        print(f"nsim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nsim {args.command}: interrupted", file=sys.stderr)
        return 130


def dump_json(obj: object) -> None:
    """Print ``obj`` as JSON (the one way every subcommand writes --json)."""
    json.dump(obj, sys.stdout, indent=2, default=str)
    sys.stdout.write("\n")


def parse_params(pairs: Sequence[str] | None) -> dict[str, float]:
    """``["mu=50", "n=3"]`` -> ``{"mu": 50.0, "n": 3.0}`` with an error naming the bad pair."""
    out: dict[str, float] = {}
    for pair in pairs or ():
        name, sep, value = pair.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise NsimError(f"--param expects NAME=VALUE with a number, got {pair!r}") from None
    return out
