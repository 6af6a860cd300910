"""``neucomp gui [ARGS...]``: open the desktop compositor (:func:`app.main.run_gui`
parses its own arguments: ``neucomp gui --help``)."""
from __future__ import annotations

import argparse


def add_arguments(subparsers):
    """Add the ``gui`` subcommand; every argument after it goes to the app."""
    p = subparsers.add_parser("gui", help="open the desktop compositor", add_help=False)
    p.add_argument("gui_args", nargs=argparse.REMAINDER)
    return p


def run(args) -> int:
    """Run ``neucomp gui``: the app's exit status."""
    from .main import run_gui
    return run_gui(list(args.gui_args))
