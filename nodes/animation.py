"""Keyframed parameters: a node's numeric parameters as functions of the frame.

A graph's ``animation`` (``Graph.animation``; the graph file's top-level
``"animation"``) maps a node id and one of its numeric parameters (kinds
``float``, ``int`` and ``floats``: an object's ``x``, ``y``, ``yaw``, ``scale``,
a camera's ``fov_y_deg``, ``pitch_deg`` …) to keys::

    "animation": {"object": {"x": [{"frame": 1, "value": 0, "interp": "smooth"},
                                   {"frame": 48, "value": 400}]}}

The value at frame ``f`` (:func:`value_at`): before the first key the first
key's value, after the last the last's; between keys k and k+1 the segment
is that of key k's ``interp``:

- ``linear``: straight from one value to the next;
- ``smooth`` (the default): a cubic Hermite segment with Catmull-Rom slopes
  (``(v[k+1] − v[k−1]) / (f[k+1] − f[k−1])``; 0 at the first and last key), so
  the curve passes through every key with a continuous slope and eases in
  and out at the ends;
- ``constant``: key k's value until key k+1.

A list value (``floats``) is interpolated element by element; an ``int``
parameter is rounded.  Batch replay of a shot (:mod:`nodes.sequence`) sets
every animated parameter to its value at each frame's number before the
frame is evaluated (:func:`apply_frame`), so the cache re-runs what depends
on it and nothing else.  Camera moves from Nuke come in as keys too
(:func:`chan_keys`).  Keys are edited, checked, through the graph
(``Graph.set_keys``, ``set_key``, ``remove_key``, ``go_to_frame``:
:mod:`nodes.keyframes`), which the app's timeline uses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .errors import GraphError

__all__ = ["Key", "INTERPOLATIONS", "ANIMATABLE_KINDS", "value_at", "kind_value_at", "parse_animation", "animation_to_dict",
           "apply_frame", "chan_keys", "place_objects"]

INTERPOLATIONS = ("smooth", "linear", "constant")
ANIMATABLE_KINDS = ("float", "int", "floats")
#: The most keys one parameter may hold (a day of 24 fps frames, twice over).
MAX_KEYS = 4_200_000


@dataclass(frozen=True)
class Key:
    """One keyframe: the value at ``frame`` and the interpolation of the segment after it."""

    frame: float
    value: Any
    interp: str = "smooth"

    def to_dict(self) -> dict:
        return {"frame": self.frame, "value": self.value, "interp": self.interp}


def _segment(k0: Key, k1: Key, before: Key | None, after: Key | None, f: float, i: int | None):
    def v(k: Key) -> float:
        return float(k.value[i] if i is not None else k.value)
    v0, v1 = v(k0), v(k1)
    span = float(k1.frame - k0.frame)
    t = (f - k0.frame) / span
    if k0.interp == "constant":
        return v0
    if k0.interp == "linear":
        return v0 + (v1 - v0) * t
    m0 = 0.0 if before is None else (v1 - v(before)) / float(k1.frame - before.frame) * span
    m1 = 0.0 if after is None else (v(after) - v0) / float(after.frame - k0.frame) * span
    t2, t3 = t * t, t * t * t
    return (2 * t3 - 3 * t2 + 1) * v0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * v1 + (t3 - t2) * m1


def value_at(keys: list[Key], frame: float):
    """The value of an animated parameter at ``frame`` (module docstring); keys sorted by frame."""
    if not keys:
        raise GraphError("an animated parameter needs at least one key")
    if frame <= keys[0].frame:
        return keys[0].value
    if frame >= keys[-1].frame:
        return keys[-1].value
    lo, hi = 0, len(keys) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if keys[mid].frame <= frame:
            lo = mid
        else:
            hi = mid
    k0, k1 = keys[lo], keys[lo + 1]
    before = keys[lo - 1] if lo > 0 else None
    after = keys[lo + 2] if lo + 2 < len(keys) else None
    if isinstance(k0.value, list):
        return [_segment(k0, k1, before, after, frame, i) for i in range(len(k0.value))]
    return _segment(k0, k1, before, after, frame, None)


def parse_animation(data: Any, graph) -> dict[str, dict[str, list[Key]]]:
    """The graph file's ``animation`` object as keys, checked against the graph's nodes.

    Raises
    ------
    GraphError
        Naming the field (``animation.<node>.<param>[k]``): an unknown node or
        parameter, a parameter that is not numeric, a key without a finite
        frame, two keys on one frame, a value of the wrong shape, an unknown
        interpolation.
    """
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise GraphError("'animation' must be an object of node id → {parameter: [keys]}", field="animation")
    out: dict[str, dict[str, list[Key]]] = {}
    for node_id, params in data.items():
        where = f"animation.{node_id}"
        if node_id not in graph.nodes:
            raise GraphError(f"animation of node '{node_id}', which the graph does not have", field=where)
        if not isinstance(params, dict):
            raise GraphError("must be an object of parameter → [keys]", field=where)
        schema = graph.nodes[node_id].schema
        for name, keys in params.items():
            field = f"{where}.{name}"
            param = next((p for p in schema.params if p.name == name), None)
            if param is None:
                raise GraphError(f"node '{node_id}' ({schema.type_id}) has no parameter '{name}'", field=field)
            if param.kind not in ANIMATABLE_KINDS:
                raise GraphError(f"parameter '{name}' is a {param.kind}; only numbers can be animated", field=field)
            if not isinstance(keys, list) or not keys or len(keys) > MAX_KEYS:
                raise GraphError(f"must be a list of 1 to {MAX_KEYS} keys", field=field)
            parsed = []
            for k, key in enumerate(keys):
                kf = f"{field}[{k}]"
                if not isinstance(key, dict):
                    raise GraphError("a key must be an object {frame, value, interp}", field=kf)
                frame, value, interp = key.get("frame"), key.get("value"), key.get("interp", "smooth")
                if isinstance(frame, bool) or not isinstance(frame, (int, float)) or not math.isfinite(frame):
                    raise GraphError(f"'frame' must be a finite number, got {frame!r:.40}", field=kf)
                if interp not in INTERPOLATIONS:
                    raise GraphError(f"'interp' must be one of {', '.join(INTERPOLATIONS)}, got {interp!r:.40}",
                                     field=kf)
                if param.kind == "floats":
                    ok = isinstance(value, list) and value and all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)
                else:
                    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                if not ok:
                    raise GraphError(f"'value' must be {'a list of finite numbers' if param.kind == 'floats' else 'a finite number'}"
                                     f", got {value!r:.60}", field=kf)
                if parsed and isinstance(value, list) and len(value) != len(parsed[0].value):
                    raise GraphError("every key of a list parameter needs the same number of values", field=kf)
                parsed.append(Key(frame, value, interp))
            parsed.sort(key=lambda k: k.frame)
            frames = [k.frame for k in parsed]
            if len(set(frames)) != len(frames):
                raise GraphError("two keys on one frame", field=field)
            out.setdefault(node_id, {})[name] = parsed
    return out


def animation_to_dict(animation: Mapping[str, Mapping[str, list[Key]]]) -> dict:
    """The graph file's ``animation`` object (empty nodes left out)."""
    return {n: {p: [k.to_dict() for k in keys] for p, keys in sorted(params.items())}
            for n, params in sorted(animation.items()) if params}


def kind_value_at(kind: str, keys: list[Key], frame: float):
    """:func:`value_at`, rounded for a parameter of kind ``int``: the value a parameter
    of ``kind`` is set to at ``frame``."""
    value = value_at(keys, frame)
    return int(round(value)) if kind == "int" else value


def apply_frame(graph, frame: float) -> dict[tuple[str, str], Any]:
    """Set every animated parameter of ``graph`` to its value at ``frame``; returns what was set.

    Raises
    ------
    GraphError
        A value out of the parameter's range (the message names node, parameter and frame).
    """
    done: dict[tuple[str, str], Any] = {}
    for node_id, params in getattr(graph, "animation", {}).items():
        if node_id not in graph.nodes:
            continue
        schema = graph.nodes[node_id].schema
        for name, keys in params.items():
            kind = next((p.kind for p in schema.params if p.name == name), "float")
            value = kind_value_at(kind, keys, frame)
            try:
                graph.set_param(node_id, name, value)
            except GraphError as exc:
                raise GraphError(f"animation of {node_id}.{name} at frame {frame:g}: {exc}") from None
            done[(node_id, name)] = value
    return done


def chan_keys(path: str | Path, *, units_mm: float = 1000.0) -> dict[str, list[Key]]:
    """A Nuke ``.chan`` camera (one line per frame: frame, translate x y z, rotate x y z in
    degrees, vertical field of view in degrees; Nuke's frame: Y up, the camera looking
    down −Z) as linear keys of the camera node's parameters.

    ``height_mm`` is translate y × ``units_mm`` (the millimetres of one Nuke unit:
    1000 for metres), ``pitch_deg`` is −rotate x (Nuke's positive x rotation tilts
    up, the camera node's positive pitch looks down), ``roll_deg`` is −rotate z
    (Nuke's positive z rotation turns the camera counter-clockwise, so the horizon
    clockwise in the image; the camera node's positive roll turns the horizon
    counter-clockwise), ``fov_y_deg`` the
    file's field of view, and ``yaw_deg`` rotate y: not a camera-node parameter; it
    is returned for the shot's pan (stable lighting) and for placing objects
    (:func:`place_objects`), as are ``x_mm`` and ``y_mm``, the camera's place on the
    floor in the Z-up world (translate x and −translate z, × ``units_mm``).

    Raises
    ------
    GraphError
        A line that is not 8 numbers (a 7-number line lacks the field of view), naming it.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise GraphError(f"{p}: cannot read the .chan file ({exc})") from None
    out: dict[str, list[Key]] = {"height_mm": [], "pitch_deg": [], "roll_deg": [], "fov_y_deg": [], "yaw_deg": [],
                                 "x_mm": [], "y_mm": []}
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            nums = [float(x) for x in line.split()]
        except ValueError:
            nums = []
        if len(nums) != 8 or not all(math.isfinite(x) for x in nums):
            raise GraphError(f"{p} line {n}: expected 8 numbers (frame tx ty tz rx ry rz vfov), got {line.strip()[:60]!r}")
        frame, tx, ty, tz, rx, ry, rz, vfov = nums
        for name, value in (("height_mm", ty * units_mm), ("pitch_deg", -rx), ("roll_deg", -rz),
                            ("fov_y_deg", vfov), ("yaw_deg", ry), ("x_mm", tx * units_mm), ("y_mm", -tz * units_mm)):
            out[name].append(Key(frame, value, "linear"))
    if not out["fov_y_deg"]:
        raise GraphError(f"{p}: holds no frame")
    return out


def place_objects(graph, camera: Mapping[str, list[Key]], objects: list[str]) -> None:
    """Keep ``objects`` still in the world while an imported camera moves: keys of their
    ``x``, ``y`` and ``yaw`` at every frame of ``camera`` (:func:`chan_keys`).

    A photo's frame (SPEC §1) has the camera at ``(0, −d, h)`` with ``d = h / tan θ``,
    looking along +Y; an object's placement is in that frame.  The placement an
    object has at the camera's first frame (its parameters, or its own keys there)
    fixes it in the world; at frame k its placement is that world position seen from
    camera k: ``q_k = R(−ψ_k)(P − C_k) + (0, −d_k)``, yaw minus ``ψ_k`` (ψ the camera's
    yaw, C its place on the floor).  An object's own keys move it in the world (they
    are read in the first frame's photo frame).

    Raises
    ------
    GraphError
        A frame whose camera does not look down (pitch ≤ 1°): its photo frame has no
        floor origin.
    """
    frames = [k.frame for k in camera["yaw_deg"]]

    def cam(f):
        h, pitch = float(value_at(camera["height_mm"], f)), float(value_at(camera["pitch_deg"], f))
        if pitch <= 1.0:
            raise GraphError(f"--camera-chan: at frame {f:g} the camera looks {'up' if pitch < 0 else 'level'} "
                             f"(pitch {pitch:.3g}°): objects on the floor need a camera looking down")
        d = h / math.tan(math.radians(pitch))
        return (float(value_at(camera["x_mm"], f)), float(value_at(camera["y_mm"], f)),
                math.radians(float(value_at(camera["yaw_deg"], f))), d)

    cx0, cy0, psi0, d0 = cam(frames[0])
    for node_id in objects:
        params = graph.nodes[node_id].params
        own = graph.animation.get(node_id, {})
        keys: dict[str, list[Key]] = {"x": [], "y": [], "yaw": []}
        for f in frames:
            qx, qy, yaw = (float(value_at(own[n], f)) if n in own else float(params[n]) for n in ("x", "y", "yaw"))
            # the placement, read in the first frame's photo frame, to the world ...
            ux, uy = qx, qy + d0
            wx = cx0 + math.cos(psi0) * ux - math.sin(psi0) * uy
            wy = cy0 + math.sin(psi0) * ux + math.cos(psi0) * uy
            world_yaw = yaw + math.degrees(psi0)
            # ... and back into frame f's
            cx, cy, psi, d = cam(f)
            vx, vy = wx - cx, wy - cy
            keys["x"].append(Key(f, math.cos(-psi) * vx - math.sin(-psi) * vy, "linear"))
            keys["y"].append(Key(f, math.sin(-psi) * vx + math.cos(-psi) * vy - d, "linear"))
            keys["yaw"].append(Key(f, (world_yaw - math.degrees(psi) + 180.0) % 360.0 - 180.0, "linear"))
        graph.animation.setdefault(node_id, {}).update(keys)
