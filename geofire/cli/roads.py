"""Command ``geofire roads ...``.

* ``geofire roads train``: train a road segmenter (:func:`geofire.roads.train.main_train`).
"""

from __future__ import annotations

import argparse

from geofire.cli.table import Command

__all__ = ["COMMANDS"]


def _add(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="roads_command", required=True, metavar="SUBCOMMAND")
    t = sub.add_parser("train",
                       help="train D-LinkNet / LinkNet on DeepGlobe folders, GeoTIFF + lines, synthetic scenes")
    from geofire.roads.train import add_train_arguments

    add_train_arguments(t)


def _run(args: argparse.Namespace) -> int:
    if args.roads_command == "train":
        from geofire.roads.train import main_train

        return main_train(args)
    raise SystemExit(f"unknown roads subcommand {args.roads_command!r}")


COMMANDS = (Command("roads", "road tools: `geofire roads train` trains a road segmentation model", _add, _run,
                    ("geofire roads train --help   # the training options",)),)
