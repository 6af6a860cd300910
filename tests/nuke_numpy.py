"""A reader of Nuke scripts (``.nk``) and a numpy interpreter of the nodes
:mod:`renderer.handoff` writes (Read, Shuffle, Grade, Invert, Merge2, Viewer):
Nuke does not run here, so the exported script is checked by doing what it
says on the stack's layers.

The syntax read is the one of Nuke's saved scripts: one command per line
(``set NAME [stack 0]``, ``push $NAME``, ``version ...``), node blocks
``Class {`` … ``}`` with one ``knob value`` per line; values are bare words,
``"quoted strings"`` or ``{braced}`` text.  Anything else is a syntax error.
"""
from __future__ import annotations

import re

import numpy as np

#: Nuke's built-in layers: a Shuffle ``in`` of one of these names takes Nuke's own
#: channels, not a layer of the stack so named, so a stack must not use them.
NUKE_BUILTIN_LAYERS = frozenset({"rgba", "rgb", "alpha", "depth", "motion", "forward", "backward", "mask", "deep"})

_WORD = re.compile(r'\s*("(?:[^"\\]|\\.)*"|\{[^{}]*\}|[^\s{}"]+)')


def _value(token: str) -> str:
    if token.startswith('"') and token.endswith('"'):
        return token[1:-1]
    if token.startswith("{") and token.endswith("}"):
        return token[1:-1]
    return token


def parse(text: str) -> list[tuple]:
    """The script as commands: ``("node", Class, {knob: value})``, ``("set", name)``,
    ``("push", name)``, ``("version", text)``.  Raises ValueError on a syntax error."""
    commands, node, knobs = [], None, None
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if node is not None:
            if line == "}":
                commands.append(("node", node, knobs))
                node = None
                continue
            m = re.match(r"([A-Za-z_][A-Za-z0-9_.]*)\s+(.*)$", line)
            if not m:
                raise ValueError(f"line {number}: expected 'knob value', got {line!r}")
            rest = m.group(2)
            parts = []
            while rest.strip():
                t = _WORD.match(rest)
                if not t:
                    raise ValueError(f"line {number}: cannot read {rest!r}")
                parts.append(_value(t.group(1)))
                rest = rest[t.end():]
            knobs[m.group(1)] = parts[0] if len(parts) == 1 else " ".join(parts)
            continue
        if m := re.fullmatch(r"set (\w+) \[stack 0\]", line):
            commands.append(("set", m.group(1)))
        elif m := re.fullmatch(r"push \$(\w+)", line):
            commands.append(("push", m.group(1)))
        elif line.startswith("version "):
            commands.append(("version", line[8:]))
        elif m := re.fullmatch(r"([A-Z][A-Za-z0-9]*) \{", line):
            node, knobs = m.group(1), {}
        else:
            raise ValueError(f"line {number}: not a Nuke script command: {line!r}")
    if node is not None:
        raise ValueError(f"node {node} is not closed")
    return commands


def _slots(suffixes: list[str]) -> dict[str, int]:
    """Nuke's rgba slot of each channel of a layer: R G B A by name, the others in order."""
    named = {"R": "red", "G": "green", "B": "blue", "A": "alpha"}
    slots, free = {}, ["red", "green", "blue", "alpha"]
    for k, s in enumerate(suffixes):
        if s in named:
            slots[named[s]] = k
            free.remove(named[s])
    for k, s in enumerate(suffixes):
        if s not in named:
            slots[free.pop(0)] = k
    return slots


def interpret(text: str, layers: dict, channels: dict) -> np.ndarray:
    """What the Viewer of the script shows, (H, W, 3) float32, given the Read's layers
    (name -> (H, W, C)) and each layer's EXR channel suffixes."""
    stack, named, shown = [], {}, None
    for command in parse(text):
        kind = command[0]
        if kind == "set":
            named[command[1]] = stack[-1]
        elif kind == "push":
            stack.append(named[command[1]])
        elif kind == "node":
            cls, knobs = command[1], command[2]
            n_inputs = int(knobs.get("inputs", 1))
            ins = [stack.pop() for _ in range(n_inputs)]
            if cls == "Root":
                continue
            if cls == "Read":
                out = ("read", layers)
            elif cls == "Shuffle":
                _, source = ins[0]
                layer = knobs["in"]
                if layer in NUKE_BUILTIN_LAYERS:
                    raise ValueError(f"Shuffle in {layer}: a Nuke built-in layer, not the stack's layer {layer!r}")
                data = np.asarray(source[layer], np.float32)
                slots = _slots(channels[layer])
                planes = []
                for out_channel in ("red", "green", "blue"):
                    src = knobs.get(out_channel, out_channel)
                    planes.append(np.zeros(data.shape[:2], np.float32) if src == "black"
                                  else data[..., slots[src]])
                out = np.stack(planes, axis=-1)
            elif cls == "Grade":
                out = ins[0] * np.float32(float(knobs.get("multiply", 1.0)))
            elif cls == "Invert":
                out = np.float32(1.0) - ins[0]
            elif cls == "Merge2":
                a, b = ins[0], ins[1]
                op = knobs.get("operation", "over")
                if op == "multiply":
                    out = a * b
                elif op == "plus":
                    out = a + b
                else:
                    raise ValueError(f"Merge2 operation {op!r} is not interpreted")
            elif cls == "Viewer":
                shown = ins[0]
                continue
            else:
                raise ValueError(f"node class {cls} is not interpreted")
            stack.append(out)
    if shown is None:
        raise ValueError("the script has no Viewer")
    return shown
