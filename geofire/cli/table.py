"""One entry of the command table: a subcommand's name, help, arguments and function."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Command"]


@dataclass(frozen=True)
class Command:
    """A ``geofire`` subcommand.

    Attributes
    ----------
    name
        What the user types (``geofire NAME ...``).
    help
        One line for ``geofire --help``.
    add_arguments
        Adds the subcommand's arguments to its parser.
    run
        Runs it; returns the exit code (0 done, 2 the input is wrong, 1 anything else).
    examples
        Example command lines with a short comment each, shown by ``geofire NAME --help``.
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    examples: tuple[str, ...] = ()
