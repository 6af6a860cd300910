"""What a node plugin imports: the declarations (:class:`Param`, :class:`Port`,
:class:`PortType`, :func:`node`, :class:`NodeSchema`, :func:`register`) and the
errors an ``execute`` raises (:class:`PortValueError` for a bad input value,
:class:`InputError` for a bad file or parameter).  These names are the
stable plugin API; everything else in ``nodes`` may change.

A plugin is a module (an entry point of the group ``neucomp.nodes``, or a
``.py`` file in ``~/.config/neucomp/nodes`` or ``$NEUCOMP_NODE_PATH``) that
declares its node types at import; see ``examples/plugins/`` and
:mod:`nodes.registry`.
"""
from __future__ import annotations

from renderer.errors import InputError

from .errors import PortValueError
from .registry import ENTRY_POINT_GROUP, node, register
from .schema import ExecContext, NodeSchema, Param, Port
from .types import PortType

__all__ = ["ENTRY_POINT_GROUP", "ExecContext", "InputError", "NodeSchema", "Param", "Port", "PortType",
           "PortValueError", "node", "register"]
