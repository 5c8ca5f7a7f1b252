"""The command-line reference page: every ``nsim`` subcommand's help, from its argparse parser.

The parser is the one ``nsim`` runs (:func:`nsim_theory.cli.build_parser`, assembled from the
``nsim.commands`` entry points), walked down through its sub-commands (``nsim scene run``,
``nsim reference check``, ...). ``nsim scene run NAME`` and ``nsim scene sweep NAME`` build a
parser per scene when they run (each scene's preset keys become its flags), so their help is not
in that tree: :func:`scene_helps` asks the command itself, as a user would, through the same
parser and its handlers (``nsim scene list --json`` for the names, then ``--help`` of each). Help
is formatted at a fixed width so the page does not depend on the terminal it was generated in.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
from collections.abc import Iterator

__all__ = ["WIDTH", "commands", "scenes", "scene_helps", "cli_page"]

#: the width the help text is wrapped to
WIDTH = 100


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser, str]]:
    """(name, parser, one-line help) of each sub-command of ``parser``."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            return [(name, child, helps.get(name) or (child.description or "").split(". ")[0].rstrip("."))
                    for name, child in action.choices.items()]
    return []


def commands(parser: argparse.ArgumentParser | None = None) -> list[tuple[str, argparse.ArgumentParser, str]]:
    """Every (command line, parser, one-line help) below ``nsim``, depth first, in the order of ``--help``."""
    from ..cli import build_parser
    parser = build_parser() if parser is None else parser
    out: list[tuple[str, argparse.ArgumentParser, str]] = []

    def walk(prefix: str, p: argparse.ArgumentParser) -> None:
        for name, child, line in _subcommands(p):
            out.append((f"{prefix} {name}", child, line))
            walk(f"{prefix} {name}", child)
    walk("nsim", parser)
    return out


@contextlib.contextmanager
def _width() -> Iterator[None]:
    """Help wrapped at :data:`WIDTH` columns, whatever the terminal."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH + 2)      # argparse wraps at COLUMNS - 2
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def _help(parser: argparse.ArgumentParser) -> str:
    with _width():
        return parser.format_help().rstrip()


def _stdout_of(parser: argparse.ArgumentParser, argv: list[str]) -> str:
    """What ``nsim ARGV`` prints on stdout: ``argv`` parsed by ``parser`` and its handler run, at
    :data:`WIDTH`. Raises ValueError if the command does not exit 0."""
    buf = io.StringIO()
    with _width(), contextlib.redirect_stdout(buf):
        try:
            args = parser.parse_args(argv)
            code = args.handler(args)
        except SystemExit as exc:           # argparse's own --help, or a usage error
            code = exc.code
    if code:
        raise ValueError(f"nsim {' '.join(argv)} exited {code}")
    return buf.getvalue().rstrip()


def scenes(parser: argparse.ArgumentParser | None = None) -> dict[str, str]:
    """``{scene: one-line description}`` of ``nsim scene list --json``; empty where no installed
    package contributes ``nsim scene``."""
    from ..cli import build_parser
    parser = build_parser() if parser is None else parser
    if "nsim scene list" not in {name for name, _, _ in commands(parser)}:
        return {}
    listed = json.loads(_stdout_of(parser, ["scene", "list", "--json"]))
    return {name: entry.get("help", "") for name, entry in listed.items()}


def scene_helps(parser: argparse.ArgumentParser | None = None) -> list[tuple[str, str]]:
    """(command line, help) of ``nsim scene run NAME --help`` and ``nsim scene sweep NAME --help``
    for every scene, in the order of ``nsim scene list`` (a sweep's only where it differs from the
    scene's run)."""
    from ..cli import build_parser
    parser = build_parser() if parser is None else parser
    out: list[tuple[str, str]] = []
    for name in scenes(parser):
        run = _stdout_of(parser, ["scene", "run", name, "--help"])
        out.append((f"nsim scene run {name}", run))
        sweep = _stdout_of(parser, ["scene", "sweep", name, "--help"])
        if sweep != run:
            out.append((f"nsim scene sweep {name}", sweep))
    return out


def _anchor(cmd: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", cmd.lower()).strip("-")


def _cell(text: str) -> str:
    return text.replace("|", "/")


def cli_page() -> str:
    """Markdown: ``nsim --help``, then one section per subcommand with its ``--help`` verbatim, then
    each scene's ``nsim scene run NAME --help`` and ``nsim scene sweep NAME --help``."""
    from ..cli import build_parser
    parser = build_parser()
    cmds = commands(parser)
    listed = scenes(parser)
    per_scene = dict(scene_helps(parser))
    lines = ["# Command-line reference", "",
             "Generated by `nsim docs` from the argparse parsers `nsim` runs: each section is that command's "
             "`--help`. Every command exits 0 when done, 1 when it ran and its acceptance check failed, "
             "2 on bad input (one line on stderr), 130 when interrupted.", "",
             "| command | what it does |", "|---|---|"]
    for name, _, line in cmds:
        lines.append(f"| [`{name}`](#{_anchor(name)}) | {_cell(line)} |")
    if listed:
        lines += ["", "Each scene has options of its own, the keys of its presets "
                      "([`nsim scene run NAME --help`](#each-scenes-options)):", "",
                  "| scene | what it runs | options |", "|---|---|---|"]
        for scene, what in listed.items():
            links = [f"[`{verb}`](#{_anchor(f'nsim scene {verb} {scene}')})" for verb in ("run", "sweep")
                     if f"nsim scene {verb} {scene}" in per_scene]
            lines.append(f"| `{scene}` | {_cell(what)} | {', '.join(links)} |")
    lines += ["", "## nsim", "", "```text", _help(parser), "```", ""]
    for name, p, _ in cmds:
        lines += [f"## {name}", "", "```text", _help(p), "```", ""]
    if per_scene:
        lines += ["## Each scene's options", "",
                  "`nsim scene run NAME` and `nsim scene sweep NAME` take the options every scene has "
                  "(above) and one flag per key of the scene's presets, with the `default` preset's value "
                  "shown. Each section below is that command's `--help`. A sweep of `MODULE:FUNCTION` "
                  "reads its options from the function's signature: "
                  "`nsim scene sweep MODULE:FUNCTION --help` lists them.", ""]
        for name, text in per_scene.items():
            lines += [f"### {name}", "", "```text", text, "```", ""]
    return "\n".join(lines)
