"""The ``gcs`` command line: one module a subcommand, each with ``register(subparsers)``.

- ``gcs plan`` (:mod:`.plan`): plan a field file, write the plan JSON, a picture, the schema;
- ``gcs serve`` (:mod:`.serve`): the mission service;
- ``gcs demo`` (:mod:`.demo`): the paper's field flown end to end by five simulated drones;
- ``gcs simulate`` (:mod:`.simulate`): fly a plan closed-loop through the drone model;
- ``gcs sim`` (:mod:`.sim`): simulated PX4 vehicles on the SITL ports (also ``python -m gcs.sim``).

The subcommands are imported when the parser is built, not with the package, so ``python -m
gcs.sim`` (which imports :mod:`.sim`) does not load the planner or the service.
"""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    from gcs.cli import demo, plan, serve, sim, simulate

    parser = argparse.ArgumentParser(prog="gcs", description="agrifleet ground control")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (plan, serve, demo, simulate, sim):
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
