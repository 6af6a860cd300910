"""argparse ``type`` functions for bounded numbers, shared by every command.

Each returns a callable ``text -> value`` that raises
:class:`argparse.ArgumentTypeError` with a one-line reason (argparse then
names the option and exits with status 2): a count the machine could never
hold, a NaN learning rate or a split fraction of 3 is refused before any work.
"""
from __future__ import annotations

import argparse
import math

__all__ = ["int_range", "float_range"]


def _words(lo: int, hi: int | None) -> str:
    # the upper bound gets its own message (``parse``)
    if lo == 1:
        return "a positive integer"
    if lo == 0:
        return "0 or a positive integer"
    return f"an integer from {lo:,} to {hi:,}" if hi is not None else f"an integer of at least {lo:,}"


def int_range(lo: int, hi: int | None = None):
    """An integer in [lo, hi] (``hi`` None: no upper bound).

    Parameters
    ----------
    lo, hi : int
        Smallest and largest accepted value.

    Returns
    -------
    callable
        ``text -> int``.
    """
    def parse(text: str) -> int:
        try:
            value = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be {_words(lo, hi)}, got {str(text)[:40]!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"must be {_words(lo, hi)}, got {str(text)[:40]!r}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"{value} is more than the largest accepted, {hi:,}")
        return value
    parse.__name__ = "integer"
    return parse


def float_range(lo: float, hi: float, *, lo_open: bool = False):
    """A finite number in [lo, hi] (``(lo, hi]`` with ``lo_open``).

    Parameters
    ----------
    lo, hi : float
        Bounds.
    lo_open : bool
        Refuse ``lo`` itself (e.g. a learning rate must be above 0).

    Returns
    -------
    callable
        ``text -> float``; NaN and ±Inf are refused.
    """
    bounds = f"{'above' if lo_open else 'from'} {lo:g} {'and at most' if lo_open else 'to'} {hi:g}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be a number, got {str(text)[:40]!r}") from None
        ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and value <= hi
        if not ok:
            raise argparse.ArgumentTypeError(f"must be a finite number {bounds}, got {str(text)[:40]}")
        return value
    parse.__name__ = "number"
    return parse
