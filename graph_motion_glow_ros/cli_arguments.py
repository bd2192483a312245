"""Command-line options shared by several tools, and options declared as data.

``option(...)`` holds one ``add_argument`` call as a value; ``add_options`` adds a sequence of them
in order (the order of ``--help``), so that a tool's command line reads as a table. The options
below mean the same wherever they appear. Not a tool itself: ``core`` and ``ros`` import no tool
module, this one included.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from graph_motion_glow_ros.core.dataset import SPLITS

Option = tuple[tuple[str, ...], dict[str, Any]]  # the flags and keywords of add_argument


def option(flag: str, help_text: str | None = None, **settings: Any) -> Option:
    """One ``add_argument(flag, help=help_text, **settings)`` call."""
    return (flag,), {**settings, "help": help_text}


def add_options(parser: argparse._ActionsContainer, options: Iterable[Option]) -> None:
    """``add_argument`` for every option, in order, to a parser or an argument group."""
    for flags, settings in options:
        parser.add_argument(*flags, **settings)


def values(args: argparse.Namespace, *names: str) -> dict[str, Any]:
    """``{name: args.<name>}``: parsed options passed on as keyword arguments of the same name."""
    return {name: getattr(args, name) for name in names}


PREPARED_DATA = option("--data", "prepared data file (.npz)", required=True, type=Path)
SEED = option("--seed", type=int, default=0)
DEVICE = option("--device", "auto, cpu or cuda", default="auto")
QUIET = option("--quiet", "no progress bar", action="store_true")


def split(help_text: str | None = None) -> Option:
    """``--split``: the split of the prepared data that is scored (default test)."""
    return option("--split", help_text, default="test", choices=SPLITS)


def json_file(help_text: str, required: bool = False) -> Option:
    """``--json``: the file a tool writes its results or summary to."""
    return option("--json", help_text, required=required, type=Path)
