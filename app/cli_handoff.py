"""``neucomp export-nuke`` and ``neucomp export-blender``: a layer stack handed to Nuke or
Blender as a script that rebuilds the composite with their own nodes (:mod:`renderer.handoff`).

- ``neucomp export-nuke STACK.exr -o comp.nk``: a Nuke script (Read, a Shuffle per
  layer, Grade for the gains, Invert, Merge2 multiply / plus, Viewer);
- ``neucomp export-blender STACK.exr -o comp.py``: a script for ``blender -b -P comp.py``
  building the same operations as compositor nodes.

The gains are the graph's Blend node's, from the stack's header; the layers are shuffled
under the names the stack holds (its header's ``layer_names``: ``descriptive``
``background``, ``shadow``, ... or the ``letters`` ``B``, ``S``, ...; no key: letters).  Bad input: one line
on stderr naming the file, exit status 2 (``app.cli``).  The script is written to a
temporary name and renamed.
"""
from __future__ import annotations


def _add(subparsers, name: str, what: str, suffix: str):
    p = subparsers.add_parser(
        name, help=f"write a {what} script that rebuilds the composite from a layer stack",
        description=f"Read a Neucomp layer stack (an EXR with background, shadow, matte, colour and "
                    f"reflection, or with the letters B, S, A, C, R as its header's layer_names says, written by "
                    f"the Export Layer Stack node or 'neucomp run --layers') and write a {what} script that rebuilds paper Eq. 1, "
                    f"I = B(1 - gS S)(1 - A) + C A + gR R, with {what}'s own nodes; the gains gS, gR come from the "
                    f"graph in the stack's header.")
    p.add_argument("stack", help="the layer stack (EXR)")
    p.add_argument("--output", "-o", required=True, metavar=f"FILE{suffix}", help=f"the script to write ({suffix})")
    return p


def add_nuke_arguments(subparsers):
    """Add ``export-nuke``; returns its parser."""
    return _add(subparsers, "export-nuke", "Nuke", ".nk")


def add_blender_arguments(subparsers):
    """Add ``export-blender``; returns its parser."""
    return _add(subparsers, "export-blender", "Blender", ".py")


def _read(path: str):
    from renderer.handoff import check_stack
    from renderer.layer_stack import read_layer_stack
    stack = read_layer_stack(path)
    check_stack(stack.layers, path, stack.layer_names)
    return stack


def _write(path: str, text: str) -> None:
    from pathlib import Path

    from renderer.atomic import atomic_write_bytes
    from renderer.image_io import check_output_path
    check_output_path(Path(path), path)
    atomic_write_bytes(path, text.encode("utf-8"))


def run_nuke(args) -> int:
    """``neucomp export-nuke``: 0 on success (errors raise InputError: exit 2)."""
    from renderer.handoff import composite_ops, gains, nuke_script
    stack = _read(args.stack)
    h, w = next(iter(stack.layers.values())).shape[:2]
    _write(args.output, nuke_script(args.stack, w, h, composite_ops(*gains(stack.metadata), stack.layer_names),
                                        stack.channels))
    print(f"{args.stack} → {args.output} (Nuke script: Read, Shuffle per layer, Merge2)")
    return 0


def run_blender(args) -> int:
    """``neucomp export-blender``: 0 on success (errors raise InputError: exit 2)."""
    from renderer.handoff import blender_script, composite_ops, gains
    stack = _read(args.stack)
    _write(args.output, blender_script(args.stack, composite_ops(*gains(stack.metadata), stack.layer_names)))
    print(f"{args.stack} → {args.output} (run: blender -b -P {args.output})")
    return 0
