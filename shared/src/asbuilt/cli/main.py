"""Entry point of the `asbuilt` command: one lazily imported module per command."""

from __future__ import annotations

import argparse
import importlib
import sys

from asbuilt.core.errors import AsbuiltError

COMMANDS = {
    "up": "start the whole stack on this machine (router + one process per service)",
    "demo": "make a synthetic site, run a segmentation job end to end, print the per-category table",
    "synth": "generate a synthetic construction site (splat.ply, cloud.ply, anchors.json, gt.json)",
    "segment": "submit a segmentation job and download every result file",
    "align": "align a splat to a point cloud (similarity transform) and write alignment.json",
    "render": "render a splat from cameras.json to PNG / depth / alpha files",
    "eval": "per-category TP/FP/FN table of results against ground truth",
    "bench": "run a benchmark: bus, render, vlm, agent, gateway",
}


def _load(command: str):
    return importlib.import_module(f"asbuilt.cli.commands.{command}")


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    """Parser with every command; only the command being run is imported."""
    parser = argparse.ArgumentParser(prog="asbuilt", description="asbuilt: as-built capture to trusted building elements")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:
            try:
                _load(name).add_arguments(p)
            except ModuleNotFoundError as exc:
                if exc.name == f"asbuilt.cli.commands.{name}":
                    p.set_defaults(_missing=True)
                else:
                    raise
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; AsbuiltError becomes a one-line message and exit code 1."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    if getattr(args, "_missing", False):
        sys.stderr.write(f"asbuilt {args.command}: not available in this installation\n")
        return 2
    try:
        return int(_load(args.command).run(args) or 0)
    except AsbuiltError as exc:
        sys.stderr.write(f"asbuilt {args.command}: error: {exc.message}\n")
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
