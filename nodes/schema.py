"""Node types as small declared schemas (in the spirit of ComfyUI's typed
``io.Schema`` and Blender's ``node_declare``): typed ports, parameters with
defaults, ranges or choices and a description, a version, and an ``execute``
function that calls plain functions in ``renderer/`` or ``nets/``."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from .errors import GraphError
from .types import PortType

PARAM_KINDS = ("float", "int", "bool", "str", "choice", "path", "floats")

#: bounds every parameter value meets whatever its declared range: integers
#: (and whole floats given for them) at most this large in size, strings and
#: paths at most this many characters, ``floats`` lists at most this long.
MAX_INT = 2 ** 53
MAX_STRING = 4096
MAX_LIST = 4096
#: the most characters of an offending value that a message quotes.
_QUOTE = 60


def _short(value: Any) -> str:
    """``repr(value)``, cut to a few dozen characters (a message stays one short line).

    Never fails: a huge integer is described by its digit count, not
    converted to text (Python refuses integers of more than 4,300 digits).
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    if isinstance(value, (list, tuple, dict)) and len(value) > 8:
        return f"a {type(value).__name__} of {len(value)} items"
    try:
        text = repr(value)
    except (ValueError, RecursionError):
        return f"a {type(value).__name__}"
    return text if len(text) <= _QUOTE else text[:_QUOTE - 1] + "…"


def finite_number(value: Any, where: str) -> float:
    """``value`` as a finite float, or a :class:`GraphError` naming ``where``.

    Parameters
    ----------
    value : Any
        A value from a graph file or an edit (JSON numbers arrive as int or float).
    where : str
        What the value is, for the message (``node 'light' parameter 'yaw_deg'``).

    Returns
    -------
    float
        The value; ints as large as a float can hold are converted.

    Raises
    ------
    GraphError
        For a bool, a non-number, NaN, ±Inf or an integer too large for a float.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GraphError(f"{where}: expected a number, got {_short(value)}")
    if isinstance(value, int) and value.bit_length() > 1000:
        raise GraphError(f"{where}: expected a finite number, got {_short(value)}")
    try:
        out = float(value)
    except OverflowError:
        raise GraphError(f"{where}: expected a finite number, got {_short(value)}") from None
    if not math.isfinite(out):
        raise GraphError(f"{where}: expected a finite number, got {out!r}")
    return out


#: a Python type given as a parameter's kind, and the kind it stands for.
_TYPE_KINDS = {float: "float", int: "int", bool: "bool", str: "str"}
_MISSING = object()


def _kind_name(kind: Any, choices: tuple) -> str:
    """The kind string of ``kind``: a kind string, or ``float``/``int``/``bool``/``str``
    (``str`` with ``choices`` is ``choice``), or ``pathlib.Path`` (``path``)."""
    if isinstance(kind, str):
        return kind
    if kind is str and choices:
        return "choice"
    if kind in _TYPE_KINDS:
        return _TYPE_KINDS[kind]
    import pathlib
    if kind in (pathlib.Path, pathlib.PurePath):
        return "path"
    raise ValueError(f"unknown parameter kind {kind!r} (give one of {', '.join(PARAM_KINDS)}, "
                     "or float, int, bool, str, pathlib.Path)")


@dataclass(frozen=True, init=False)
class Param:
    """A node parameter.

    ``kind`` is one of ``float int bool str choice path floats`` (the
    Python types ``float``, ``int``, ``bool``, ``str`` and ``pathlib.Path``
    are accepted for the scalar kinds; ``str`` with ``choices`` is a
    ``choice``).  ``floats`` is a list of numbers of length ``length`` (or any
    length when None).  ``minimum`` / ``maximum`` bound numbers (and every
    element of ``floats``); ``unit`` is shown after the value (``"mm"``,
    ``"°"``, ``"×"``) by ``neucomp nodes``, the Properties panel and
    ``docs/nodes.md``.

    Both spellings declare the same parameter::

        Param("gain", "float", 1.0, "multiplies S", 0.0, 4.0)          # positional (older nodes)
        Param("gain", float, default=1.0, min=0.0, max=4.0, unit="×",
              description="multiplies S")                             # keywords (the house style)
    """

    name: str
    kind: str
    default: Any
    description: str
    minimum: float | None
    maximum: float | None
    choices: tuple[str, ...]
    length: int | None
    unit: str

    def __init__(self, name: str, kind: Any, default: Any = _MISSING, description: str = "",
                 lo: float | None = None, hi: float | None = None, choices: tuple[str, ...] | list = (),
                 length: int | None = None, *, min: float | None = None, max: float | None = None,  # noqa: A002
                 unit: str = "", minimum: float | None = None, maximum: float | None = None) -> None:
        choices = tuple(choices)
        kind = _kind_name(kind, choices)
        bounds = {"lo/min/minimum": (lo, min, minimum), "hi/max/maximum": (hi, max, maximum)}
        low, high = (self._one_bound(what, values, name) for what, values in bounds.items())
        if default is _MISSING:
            if not choices:
                raise ValueError(f"parameter {name!r}: no default given")
            default = choices[0]
        for key, value in (("name", name), ("kind", kind), ("default", default), ("description", description),
                           ("minimum", low), ("maximum", high), ("choices", choices), ("length", length),
                           ("unit", unit)):
            object.__setattr__(self, key, value)
        self.__post_init__()

    @staticmethod
    def _one_bound(what: str, values: tuple, name: str) -> float | None:
        given = [v for v in values if v is not None]
        if len(given) > 1:
            raise ValueError(f"parameter {name!r}: give its bound once ({what})")
        return given[0] if given else None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"parameter {self.name!r}: a name must be an identifier")
        if self.kind not in PARAM_KINDS:
            raise ValueError(f"parameter {self.name}: unknown kind {self.kind!r}")
        if not isinstance(self.unit, str) or len(self.unit) > 16 or "\n" in self.unit:
            raise ValueError(f"parameter {self.name}: a unit is a short string, got {self.unit!r}")
        if self.kind == "choice" and not self.choices:
            raise ValueError(f"parameter {self.name}: a choice needs choices")
        if self.minimum is not None and self.maximum is not None and self.minimum > self.maximum:
            raise ValueError(f"parameter {self.name}: minimum {self.minimum} is above maximum {self.maximum}")

    def check_default(self) -> None:
        """Raise ValueError when the default is not a value the parameter accepts
        (checked for every registered node type, built-in or plugin)."""
        try:
            self.coerce(self.default, f"parameter {self.name!r} default")
        except GraphError as exc:
            raise ValueError(str(exc)) from None

    def coerce(self, value: Any, where: str) -> Any:
        """Check ``value`` and return it in canonical form.

        Raises
        ------
        GraphError
            Naming ``where`` (e.g. ``node 'render' parameter 'samples'``) and
            saying what was expected.
        """
        k = self.kind
        if k == "bool":
            if isinstance(value, bool):
                return value
            raise GraphError(f"{where}: expected true or false, got {_short(value)}")
        if k in ("str", "path"):
            if not isinstance(value, str):
                raise GraphError(f"{where}: expected a string, got {_short(value)}")
            if len(value) > MAX_STRING:
                raise GraphError(f"{where}: the string is too long ({len(value)} characters, at most {MAX_STRING})")
            if "\x00" in value:
                raise GraphError(f"{where}: the string holds a NUL character")
            return value
        if k == "choice":
            if isinstance(value, str) and value in self.choices:
                return value
            raise GraphError(f"{where}: expected one of {', '.join(self.choices)}, got {_short(value)}")
        if k == "int":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise GraphError(f"{where}: expected an integer, got {_short(value)}")
            if isinstance(value, float) and not math.isfinite(value):
                raise GraphError(f"{where}: expected a finite integer, got {value!r}")
            if isinstance(value, int) and abs(value) > MAX_INT:
                raise GraphError(f"{where}: the integer is too large (at most 2**53 in size)")
            if isinstance(value, float) and (abs(value) > MAX_INT or not value.is_integer()):
                raise GraphError(f"{where}: expected an integer, got {value!r}")
            value = int(value)
            self._check_range(value, where)
            return value
        if k == "float":
            value = self._number(value, where)
            self._check_range(value, where)
            return value
        # floats
        if not isinstance(value, (list, tuple)):
            raise GraphError(f"{where}: expected a list of numbers, got {_short(value)}")
        if self.length is not None and len(value) != self.length:
            raise GraphError(f"{where}: expected {self.length} numbers, got {len(value)}")
        if len(value) > MAX_LIST:
            raise GraphError(f"{where}: expected at most {MAX_LIST} numbers, got {len(value)}")
        out = [self._number(v, where) for v in value]
        for v in out:
            self._check_range(v, where)
        return out

    @staticmethod
    def _number(value: Any, where: str) -> float:
        return finite_number(value, where)

    def _check_range(self, value: float, where: str) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise GraphError(f"{where}: expected a finite number, got {value!r}")
        if self.minimum is not None and value < self.minimum:
            raise GraphError(f"{where}: {value} is below the minimum {self.minimum}")
        if self.maximum is not None and value > self.maximum:
            raise GraphError(f"{where}: {value} is above the maximum {self.maximum}")

    def to_dict(self) -> dict:
        """JSON description of the parameter (for the app's properties panel and docs)."""
        d = {"name": self.name, "kind": self.kind, "default": self.default,
             "description": self.description}
        for key in ("minimum", "maximum", "length"):
            if getattr(self, key) is not None:
                d[key] = getattr(self, key)
        if self.choices:
            d["choices"] = list(self.choices)
        if self.unit:
            d["unit"] = self.unit
        return d

    def range_text(self) -> str:
        """The range and unit in words, as ``neucomp nodes`` and docs/nodes.md show them:
        ``[0.0, 4.0] ×``, ``≥ 1``, ``mm`` or ``""``."""
        lo, hi = self.minimum, self.maximum
        rng = (f"[{lo}, {hi}]" if lo is not None and hi is not None else f"≥ {lo}" if lo is not None
               else f"≤ {hi}" if hi is not None else "")
        return " ".join(t for t in (rng, self.unit) if t)


@dataclass(frozen=True)
class Port:
    """A typed input or output port.  Optional inputs may stay unconnected.

    ``bypass_only`` marks an input that only the node's bypass reads (its
    raw pass-through): the engine evaluates it only while the node is
    bypassed, so an active network node does not pay for the raw layer it
    would fall back to.  A bypassed node evaluates only its bypass inputs.

    ``lazy`` marks an output the node may leave out when nothing in the
    evaluation pulls it (Nuke computes only the channels asked for): the node
    asks :meth:`ExecContext.wants`; a cached run that left it out is run again
    when a later evaluation pulls it.
    """

    name: str
    type: PortType
    description: str
    optional: bool = False
    bypass_only: bool = False
    lazy: bool = False


ExecuteFn = Callable[["ExecContext", Mapping[str, Any], Mapping[str, Any]], dict[str, Any]]
MigrateFn = Callable[[int, dict], dict]


@dataclass(frozen=True)
class NodeSchema:
    """The declaration of one node type.

    Attributes
    ----------
    type_id : str
        Stable identifier saved in graph files (``load_image``).
    version : int
        Bumped when parameters change meaning; ``migrate(old_version, params)``
        turns saved parameters of an older version into the current ones.
    execute : callable
        ``execute(ctx, inputs, params) -> {output port: value}``.  Pure: it
        depends only on its inputs, parameters and the files they name.
    bypass : mapping output port -> input port
        What passes through when the node is bypassed; empty means the node
        cannot be bypassed.
    file_params : names of ``path`` parameters whose file content is part of
        the cache key.
    output_node : True for nodes that write files or show results (sinks).
    cacheable : False for nodes with side effects (file writers): they run
        every time they are asked for.
    legacy_ids : older type ids that load as this type.
    proxy_outputs : full-resolution picture outputs (IMAGE or MASK ports of a
        source such as a photo) that an evaluation at a proxy scale
        (:class:`~nodes.evaluate.Evaluator` ``proxy``) area-averages down;
        everything downstream then runs at the smaller size.
    thread_bound : True for nodes that must run on the thread that evaluates
        the graph (their state is bound to it, as an OpenGL context is); the
        evaluator runs them before it hands out the branches that need them,
        and refuses with a clear error if one is ever asked for on a branch thread.
    """

    type_id: str
    title: str
    category: str
    description: str
    execute: ExecuteFn
    version: int = 1
    inputs: tuple[Port, ...] = ()
    outputs: tuple[Port, ...] = ()
    params: tuple[Param, ...] = ()
    bypass: Mapping[str, str] = field(default_factory=dict)
    file_params: tuple[str, ...] = ()
    output_node: bool = False
    cacheable: bool = True
    migrate: MigrateFn | None = None
    legacy_ids: tuple[str, ...] = ()
    proxy_outputs: tuple[str, ...] = ()
    thread_bound: bool = False

    def input(self, name: str) -> Port | None:
        """The input port called ``name``, or None."""
        return next((p for p in self.inputs if p.name == name), None)

    def output(self, name: str) -> Port | None:
        """The output port called ``name``, or None."""
        return next((p for p in self.outputs if p.name == name), None)

    def param(self, name: str) -> Param | None:
        """The parameter called ``name``, or None."""
        return next((p for p in self.params if p.name == name), None)

    def default_params(self) -> dict[str, Any]:
        """A fresh ``{name: default}`` of every parameter (lists copied)."""
        return {p.name: (list(p.default) if isinstance(p.default, (list, tuple)) else p.default)
                for p in self.params}


@dataclass
class ExecContext:
    """What ``execute`` may know beyond its inputs: the node id (for messages),
    the graph's folder (to resolve relative paths) and a place to put notes
    (warnings) that the evaluation report carries."""

    node_id: str
    base_dir: str
    notes: list[str] = field(default_factory=list)
    #: returns the JSON document of the graph being evaluated (for file headers)
    graph_document: Callable[[], dict] | None = None
    #: CPU threads this run may use: all the evaluator's when it runs alone,
    #: a share when independent branches of the graph run beside it (None: the
    #: node's own default)
    threads: int | None = None
    #: the node's lazy outputs (``Port.lazy``) this evaluation pulls (None: all of them)
    wanted: frozenset[str] | None = None
    #: the cache keys of the inputs' values it reads (input port → key: equal keys, equal values),
    #: for a node that keeps part of its work across changes of its own parameters
    input_keys: dict[str, str] = field(default_factory=dict)

    def wants(self, port: str) -> bool:
        """Whether output ``port`` is needed (a lazy output nothing pulls is not)."""
        return self.wanted is None or port in self.wanted

    def resolve(self, path: str) -> str:
        """``path`` resolved against the graph's folder (or ``$RESOURCES``)."""
        from .paths import resolve_path
        return resolve_path(path, self.base_dir)
