"""Cancellation of long work (an object's PRT precomputation).

A progress callback raises :class:`Cancelled` to stop the work it reports
on (:func:`renderer.prt.compute` checks it between ray-casting batches).  It
is a :class:`~renderer.errors.NeucompError`: the node evaluation turns it
into one line on the node that was running ("... cancelled"), like any other
error a user can cause, and nothing half done is kept or cached.
"""
from __future__ import annotations

from .errors import NeucompError


class Cancelled(NeucompError):
    """Work stopped at the user's request; the message says what was stopped."""
