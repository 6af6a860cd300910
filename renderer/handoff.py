"""Hand-off of a layer stack to Nuke and Blender (issue 17 item 3).

From an exported layer stack (SPEC section 4: layers ``B``, ``S``, ``A``,
``C``, ``R`` and the graph in the header; stored as ``background``,
``shadow``, ``matte``, ``colour``, ``reflection`` in a stack whose header
says ``layer_names: descriptive``) this writes a script that rebuilds
the composite of paper Eq. 1 with the other program's own nodes, so that a
compositor can go on there (tweak the gains, grade a layer, swap the plate)::

    I = B ∘ (1 − g_S S) ∘ (1 − A) + C ∘ A + g_R R

with the shadow and reflection gains ``g_S``, ``g_R`` of the graph's Blend
node (1 when the header has no graph).

Both scripts are built from one list of operations (:func:`composite_ops`),
each ``(name, op, inputs, argument)``:

- ``("B", "layer", (), "background")``: a layer of the stack as RGB (one
  channel copied to all three), by the name the stack stores it under
  (``"B"`` in a letters stack); the operation names are the SPEC letters
  under either scheme;
- ``("Sg", "gain", ("S",), 1.2)``: times a constant;
- ``("1-S", "invert", ("Sg",), None)``: one minus;
- ``("BS", "multiply", ("B", "1-S"), None)`` and ``"plus"``: per pixel.

Nuke (``.nk``, a Tcl-like text): a Read of the stack, a classic ``Shuffle``
per layer (``in <layer>``; a single-channel layer's one channel copied to
red, green and blue), ``Grade`` (``multiply``) for a gain, ``Invert`` for
one minus, ``Merge2`` (``operation multiply`` / ``plus``) for the products
and sums, ending in a Viewer.  Blender (a Python script for ``blender -b
-P``): the same operations as compositor nodes (Image, Separate/Combine
colour, Math, Mix) wired into the Composite node.  Neither program runs
here: the tests interpret each script's operations on the stack's layers in
numpy and compare with the stack's ``composite``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from .errors import InputError
from .layer_names import DEFAULT_READ_SCHEME, file_layer_name

#: Layers the composite needs (SPEC section 3 names).
NEEDED = ("B", "S", "A", "C", "R")


def needed_layers(layer_names: str = DEFAULT_READ_SCHEME) -> tuple[str, ...]:
    """The stored names of :data:`NEEDED` in a stack of scheme ``layer_names``
    (``descriptive``: ``background``, ``shadow``, ``matte``, ``colour``, ``reflection``)."""
    return tuple(file_layer_name(n, layer_names) for n in NEEDED)


def gains(metadata: Mapping[str, Any]) -> tuple[float, float]:
    """``(g_S, g_R)``: the shadow and reflection gains of the graph's Blend node in a
    stack header (1, 1 when the header holds no graph or no Blend node)."""
    graph = metadata.get("graph")
    if isinstance(graph, str):
        try:
            graph = json.loads(graph)
        except ValueError:
            graph = None
    nodes = graph.get("nodes", {}) if isinstance(graph, dict) else {}
    blends = [n for n in nodes.values() if isinstance(n, dict) and n.get("type") == "blend"]
    params = blends[0].get("params", {}) if len(blends) == 1 else {}
    return float(params.get("shadow_gain", 1.0)), float(params.get("reflection_gain", 1.0))


def composite_ops(shadow_gain: float = 1.0, reflection_gain: float = 1.0,
                  layer_names: str = DEFAULT_READ_SCHEME) -> list[tuple]:
    """The operations of Eq. 1 with gains (see the module notes); the last one is the result.

    ``layer_names`` is the stack's scheme (:attr:`renderer.layer_stack.LayerStack.layer_names`):
    the ``layer`` operations read the layers under the names it stores them as."""
    ops = [(n, "layer", (), file_layer_name(n, layer_names)) for n in NEEDED]
    s, r = "S", "R"
    if shadow_gain != 1.0:
        ops.append(("S_gain", "gain", ("S",), float(shadow_gain)))
        s = "S_gain"
    if reflection_gain != 1.0:
        ops.append(("R_gain", "gain", ("R",), float(reflection_gain)))
        r = "R_gain"
    ops += [("one_minus_S", "invert", (s,), None), ("one_minus_A", "invert", ("A",), None),
            ("B_shadowed", "multiply", ("B", "one_minus_S"), None),
            ("B_behind", "multiply", ("B_shadowed", "one_minus_A"), None),
            ("C_premult", "multiply", ("C", "A"), None),
            ("with_object", "plus", ("B_behind", "C_premult"), None),
            ("composite", "plus", ("with_object", r), None)]
    return ops


def check_stack(layers: Mapping[str, Any], path: str, layer_names: str = DEFAULT_READ_SCHEME) -> None:
    """:class:`InputError` naming the file and the first layer the composite needs that it lacks
    (under the stack's scheme ``layer_names``)."""
    needed = needed_layers(layer_names)
    missing = [name for name in needed if name not in layers]
    if missing:
        raise InputError(f"{path}: no layer {missing[0]!r} (a hand-off needs {', '.join(needed)}, its header "
                         f"saying layer_names {layer_names}: export them with the Export Layer Stack node's "
                         f"background, shadow, alpha, colour and reflection)")


def apply_ops(ops: list[tuple], layers: Mapping[str, Any]):
    """Evaluate :func:`composite_ops` on a stack's layers (H, W, C) in numpy: the result (H, W, 3)
    float32 (what the scripts build; a one-channel layer is copied to three)."""
    import numpy as np
    values: dict[str, Any] = {}
    for name, op, inputs, arg in ops:
        if op == "layer":
            a = np.asarray(layers[arg], np.float32)
            values[name] = np.repeat(a, 3, axis=-1) if a.shape[-1] == 1 else a[..., :3]
        elif op == "gain":
            values[name] = values[inputs[0]] * np.float32(arg)
        elif op == "invert":
            values[name] = np.float32(1.0) - values[inputs[0]]
        elif op == "multiply":
            values[name] = values[inputs[0]] * values[inputs[1]]
        elif op == "plus":
            values[name] = values[inputs[0]] + values[inputs[1]]
        else:
            raise ValueError(f"unknown operation {op!r}")
    return values[ops[-1][0]]


def _tcl(text: str) -> str:
    return "{" + text.replace("\\", "/").replace("{", "").replace("}", "") + "}"


def nuke_script(stack_path: str | Path, width: int, height: int, ops: list[tuple],
                channels: Mapping[str, list[str]]) -> str:
    """A Nuke script (text) that reads ``stack_path`` and builds ``ops``.

    Parameters
    ----------
    stack_path : path
        The EXR (written as an absolute path).
    width, height : int
        Its size (the script's format).
    ops : list
        :func:`composite_ops`.
    channels : dict of str to list of str
        Each layer's EXR channel suffixes (``["R", "G", "B"]``, ``["Y"]``, ``["A"]``):
        a single-channel layer is shuffled from its one channel (Nuke reads
        the suffix ``A`` as ``alpha``, any other as the layer's first channel).
    """
    fmt = f'"{width} {height} 0 0 {width} {height} 1 neucomp_{width}x{height}"'
    out = ["#! nuke", "# Written by neucomp export-nuke: paper Eq. 1 rebuilt from the layer stack",
           "version 13.0", f"Root {{\n inputs 0\n name comp\n format {fmt}\n}}",
           f"Read {{\n inputs 0\n file {_tcl(str(Path(stack_path).resolve()))}\n format {fmt}\n"
           f" origset true\n raw true\n name Read_stack\n xpos 0\n ypos -200\n}}",
           "set N_read [stack 0]"]
    x = 0
    for name, op, inputs, arg in ops:
        if op == "layer":
            suffixes = channels.get(arg, ["R", "G", "B"])
            if len(suffixes) == 1:
                src = "alpha" if suffixes[0] == "A" else "red"
                rgb = f" red {src}\n green {src}\n blue {src}\n"
            else:
                rgb = " red red\n green green\n blue blue\n"
            out.append(f"push $N_read\nShuffle {{\n in {arg}\n{rgb} alpha black\n name Shuffle_{arg}\n"
                       f" xpos {x}\n ypos -100\n}}")
            x += 110
        else:
            out += [f"push $N_{i}" for i in reversed(inputs)]
            if op == "gain":
                body = f"Grade {{\n channels rgb\n multiply {arg!r}\n"
            elif op == "invert":
                body = "Invert {\n channels rgb\n"
            elif op in ("multiply", "plus"):
                body = f"Merge2 {{\n inputs 2\n operation {op}\n Achannels rgb\n Bchannels rgb\n output rgb\n"
            else:
                raise ValueError(f"unknown operation {op!r}")
            out.append(body + f" name {name}\n}}")
        out.append(f"set N_{name} [stack 0]")
    last = ops[-1][0]
    out.append(f"push $N_{last}\nViewer {{\n inputs 1\n name Viewer1\n}}")
    return "\n".join(out) + "\n"


_BLENDER_BUILDER = '''
import sys

import bpy

def build(stack_path, ops):
    """Compositor nodes for OPS, wired into the Composite and Viewer nodes."""
    scene = bpy.context.scene
    scene.use_nodes = True
    tree = getattr(scene, "compositing_node_group", None) or scene.node_tree
    tree.nodes.clear()
    image = tree.nodes.new("CompositorNodeImage")
    image.image = bpy.data.images.load(stack_path, check_existing=True)
    sockets = {}
    for k, (name, op, inputs, arg) in enumerate(OPS):
        if op == "layer":
            out = image.outputs.get(arg) or image.outputs.get(arg + ".Combined")
            if out is None:
                raise RuntimeError("the stack has no pass %r (its passes: %s)" % (arg, [o.name for o in image.outputs]))
            node = None
            if out.type == "VALUE":      # one channel: to grey RGB
                node = tree.nodes.new("CompositorNodeCombineColor")
                for i in range(3):
                    tree.links.new(out, node.inputs[i])
                out = node.outputs[0]
            sockets[name] = out
            continue
        if op in ("gain", "invert"):
            node = tree.nodes.new("CompositorNodeMixRGB")
            node.blend_type = "MULTIPLY" if op == "gain" else "SUBTRACT"
            node.inputs[0].default_value = 1.0
            if op == "gain":
                tree.links.new(sockets[inputs[0]], node.inputs[1])
                node.inputs[2].default_value = (arg, arg, arg, 1.0)
            else:
                node.inputs[1].default_value = (1.0, 1.0, 1.0, 1.0)
                tree.links.new(sockets[inputs[0]], node.inputs[2])
        else:
            node = tree.nodes.new("CompositorNodeMixRGB")
            node.blend_type = {"multiply": "MULTIPLY", "plus": "ADD"}[op]
            node.inputs[0].default_value = 1.0
            tree.links.new(sockets[inputs[0]], node.inputs[1])
            tree.links.new(sockets[inputs[1]], node.inputs[2])
        node.name = node.label = name
        node.location = (200 * k, 0)
        sockets[name] = node.outputs[0]
    composite = tree.nodes.new("CompositorNodeComposite")
    tree.links.new(sockets[OPS[-1][0]], composite.inputs[0])
    viewer = tree.nodes.new("CompositorNodeViewer")
    tree.links.new(sockets[OPS[-1][0]], viewer.inputs[0])

build(STACK, OPS)
'''


def blender_script(stack_path: str | Path, ops: list[tuple]) -> str:
    """A Python script for ``blender -b -P script.py`` that builds ``ops`` as compositor nodes.

    ``STACK`` and ``OPS`` are plain literals at its top (read back with
    ``ast.literal_eval`` by the tests); the builder below them maps each
    operation to Blender nodes.
    """
    head = ["# Written by neucomp export-blender: paper Eq. 1 rebuilt from the layer stack.",
            "# Run: blender -b -P this.py  (or open it in Blender's text editor and run it)",
            f"STACK = {str(Path(stack_path).resolve())!r}",
            "OPS = ["]
    head += [f"    {tuple(op)!r}," for op in ops]
    head.append("]")
    return "\n".join(head) + "\n" + _BLENDER_BUILDER
