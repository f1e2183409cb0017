"""``mpm list``: the packaged scenarios and model files, each with its description."""

from __future__ import annotations

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"list"}


def add_parser(subparsers) -> None:
    subparsers.add_parser(
        "list",
        help="list the packaged scenarios (usable by name: mpm run table3)",
        description="The scenario and model files shipped with the package; any command that takes a "
        "scenario or model file also takes one of these names.",
    )


def run(args) -> int:
    from ..packaged import packaged_scenarios

    items = packaged_scenarios()
    w = max(len(s.name) for s in items) + 2
    for kind, title in (("scenario", "scenarios"), ("model", "model files (mpm diagnose --model NAME)")):
        print(f"{title}:")
        for s in items:
            if s.kind == kind:
                print(f"  {s.name.ljust(w)}{s.description}")
    return 0
