"""``neucomp nodes [--json | --markdown] [--builtin]``: the node types with
their ports and parameters (ranges and units), built-in and plugins, and the
plugins that failed to load.  Imports no Qt and no torch.

``--markdown`` writes the reference page ``docs/nodes.md`` (with
``--builtin``: ``neucomp nodes --markdown --builtin > docs/nodes.md``;
``tests/test_nodes_doc.py`` checks that the page is current).
"""
from __future__ import annotations

import json
import sys

#: the command that regenerates docs/nodes.md (named in its header)
DOC_COMMAND = "neucomp nodes --markdown --builtin > docs/nodes.md"


def add_arguments(subparsers):
    """Add the ``nodes`` subcommand; return its parser."""
    p = subparsers.add_parser("nodes", help="list the node types with their ports and parameters",
                              description="List every node type (built-in and plugins: the entry point group "
                                          "neucomp.nodes and the user node folders) with its ports and "
                                          "parameters, and the plugins that could not be loaded.")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true", help="print one JSON document on stdout (a list of types)")
    fmt.add_argument("--markdown", action="store_true", help="print the Markdown reference page (docs/nodes.md)")
    p.add_argument("--builtin", action="store_true", help="only the built-in node types (no plugins)")
    return p


def schema_dict(s, origin: str = "") -> dict:
    """The JSON description of one node type (``neucomp nodes --json``)."""
    return {
        "type": s.type_id, "title": s.title, "category": s.category, "version": s.version,
        "description": s.description,
        "inputs": [{"name": p.name, "type": p.type.value, "optional": p.optional, "description": p.description}
                   for p in s.inputs],
        "outputs": [{"name": p.name, "type": p.type.value, "description": p.description} for p in s.outputs],
        "params": [p.to_dict() for p in s.params], "bypass": dict(s.bypass),
        "origin": origin or "code"}


def _cell(text) -> str:
    """Text for one Markdown table cell: one line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _value(v) -> str:
    return "`" + json.dumps(v, ensure_ascii=False) + "`"


def markdown(schemas) -> str:
    """The Markdown reference page of ``schemas`` (docs/nodes.md)."""
    out = ["# Node types", "",
           f"Generated from the node schemas (`nodes/library/*.py`) by `{DOC_COMMAND}`; do not edit by hand "
           "(`tests/test_nodes_doc.py` fails when it is out of date). Parameters show their kind, default, range "
           "and unit; a bypassed node passes the inputs named under *bypass* through. Plugins add their own types "
           "(`neucomp nodes` lists them): see [`nodes/registry.py`](../nodes/registry.py) and "
           "[`examples/plugins/`](../examples/plugins/).", ""]
    categories: dict[str, list] = {}
    for s in schemas:
        categories.setdefault(s.category, []).append(s)
    out += ["| category | node types |", "|---|---|"]
    for cat, items in categories.items():
        out.append(f"| {_cell(cat)} | " + ", ".join(f"[{_cell(s.title)}](#{s.type_id.replace('_', '-')})"
                                                    for s in items) + " |")
    for cat, items in categories.items():
        out += ["", f"## {cat}"]
        for s in items:
            out += ["", f'<a id="{s.type_id.replace("_", "-")}"></a>',
                    f"### {s.title} (`{s.type_id}`, v{s.version})", "", _cell(s.description), ""]
            if s.inputs:
                out += ["| input | type | description |", "|---|---|---|"]
                out += [f"| `{p.name}` | {p.type.value}{' (optional)' if p.optional else ''} | {_cell(p.description)} |"
                        for p in s.inputs]
                out.append("")
            if s.outputs:
                out += ["| output | type | description |", "|---|---|---|"]
                out += [f"| `{p.name}` | {p.type.value} | {_cell(p.description)} |" for p in s.outputs]
                out.append("")
            if s.params:
                out += ["| parameter | kind | default | range | unit | description |", "|---|---|---|---|---|---|"]
                for p in s.params:
                    kind = p.kind + (f" × {p.length}" if p.length else "")
                    rng = p.range_text().removesuffix(p.unit).strip() if p.unit else p.range_text()
                    if p.choices:
                        rng = ", ".join(f"`{c}`" for c in p.choices)
                    out.append(f"| `{p.name}` | {kind} | {_value(p.default)} | {_cell(rng)} | {_cell(p.unit)} | "
                               f"{_cell(p.description)} |")
                out.append("")
            if s.bypass:
                out += ["bypass: " + ", ".join(f"`{o}` ← `{i}`" for o, i in s.bypass.items()), ""]
            if out[-1] == "":
                out.pop()
    return "\n".join(out) + "\n"


def _text(schemas, origins) -> str:
    lines = []
    for s in schemas:
        where = origins.get(s.type_id, "")
        plugin = f", from {where}" if where not in ("builtin", "") else ""
        lines.append(f"{s.type_id} (v{s.version}, {s.category}{plugin}): {s.description}")
        for p in s.inputs:
            lines.append(f"   in  {p.name}: {p.type.value}{' (optional)' if p.optional else ''} — {p.description}")
        for p in s.outputs:
            lines.append(f"   out {p.name}: {p.type.value} — {p.description}")
        for p in s.params:
            rng = f" [{p.minimum}, {p.maximum}]" if p.minimum is not None or p.maximum is not None else ""
            unit = f" {p.unit}" if p.unit else ""
            ch = f" {{{', '.join(p.choices)}}}" if p.choices else ""
            lines.append(f"   param {p.name} ({p.kind}{rng}{unit}{ch}) = {p.default!r} — {p.description}")
    return "\n".join(lines)


def run(args) -> int:
    """Run ``neucomp nodes``; returns 0."""
    from nodes.registry import all_schemas, builtin_schemas, origin, plugin_failures
    schemas = builtin_schemas() if args.builtin else all_schemas()
    origins = {s.type_id: origin(s.type_id) for s in schemas}
    failures = [] if args.builtin else plugin_failures()
    if args.markdown:
        sys.stdout.write(markdown(schemas))
    elif args.json:
        print(json.dumps([schema_dict(s, origins[s.type_id]) for s in schemas], indent=2, ensure_ascii=False))
    else:
        print(_text(schemas, origins))
        for f in failures:
            print(f"FAILED plugin {f.source}: {f.reason}")
    # with --json and --markdown the failures are on stderr only: the registry's logged warnings
    return 0
