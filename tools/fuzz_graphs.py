"""Fuzz the graph loader: mutate the bundled graphs and check that every
mutant either loads (and its camera and lighting nodes then evaluate or fail
with the project's own error) or is refused with the project's own error.

Usage::

    .venv/bin/python tools/fuzz_graphs.py N [--seed S]

prints the count of each outcome and, for every other exception, the first
mutants that raised it; the exit status is 1 when there was any.
``tests/test_graph_fuzz.py`` runs the same mutations under hypothesis.
"""
from __future__ import annotations

import argparse
import collections
import copy
import json
import os
import random
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

GRAPHS_DIR = ROOT / "resources" / "graphs"

#: placeholders that :func:`render` swaps for text ``json.dumps`` cannot write.
_HUGE = "\u0000HUGE\u0000"
_DEEP = "\u0000DEEP\u0000"

EVIL_VALUES: list[Any] = [
    float("nan"), float("inf"), float("-inf"), 10 ** 30, -10 ** 30, 10 ** 400, 2 ** 63, 2 ** 53 + 1, 1e308, -1e-320,
    0, -1, 1, 1.5, -0.0, True, False, None, "", "x" * 100_000, "\u0000", "$RESOURCES/demo/photo.png", "../" * 50,
    [], {}, [1, 2], [float("nan")] * 9, [0.0] * 27, [1e308] * 28, [[1]], {"kind": "constant"},
    {"kind": "constant", "value": [float("inf")]}, {"kind": "file", "path": ""}, {"kind": "file", "path": 3},
    {"kind": "constant", "value": [1.0] * 100_000}, ["photo", "image"], ["nope", "image"], ["photo", "nope"],
    ["photo"], ["photo", "image", "x"], _HUGE, _DEEP,
]
VERSIONS: list[Any] = [0, -1, 2, 3, 99, 10 ** 20, 1.5, "1", None, True]


def bundled_documents() -> dict[str, dict]:
    """The bundled graphs as parsed JSON documents.

    Returns
    -------
    dict
        ``{file name: document}`` of every ``resources/graphs/*.json``.
    """
    return {p.name: json.loads(p.read_text()) for p in sorted(GRAPHS_DIR.glob("*.json"))}


def _containers(doc: Any, path: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys) to a dict or list inside ``doc``."""
    out = []
    if isinstance(doc, dict):
        out.append(path)
        for k, v in doc.items():
            out.extend(_containers(v, path + (k,)))
    elif isinstance(doc, list):
        out.append(path)
        for i, v in enumerate(doc):
            out.extend(_containers(v, path + (i,)))
    return out


def _at(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def _evil(rng: random.Random) -> Any:
    value = rng.choice(EVIL_VALUES)
    return copy.deepcopy(value)


def _number_in(param, rng: random.Random) -> float:
    lo = param.minimum if param.minimum is not None else -1e6
    hi = param.maximum if param.maximum is not None else 1e6
    value = rng.choice([lo, hi, 0.0, 1.0, -1.0, rng.uniform(lo, hi), rng.uniform(lo, hi)])
    return min(max(value, lo), hi)


def _valid_value(type_id: Any, rng: random.Random) -> tuple[str, Any] | None:
    """A parameter of node type ``type_id`` and a value its schema accepts
    (edges of the range included), or None for an unknown type."""
    from nodes.registry import get_schema
    from renderer.errors import NeucompError
    if not isinstance(type_id, str):
        return None
    try:
        schema = get_schema(type_id)
    except NeucompError:
        return None
    if not schema.params:
        return None
    param = rng.choice(schema.params)
    if param.kind == "bool":
        return param.name, rng.random() < 0.5
    if param.kind == "choice":
        return param.name, rng.choice(param.choices)
    if param.kind in ("str", "path"):
        return param.name, rng.choice(["", "x", "$RESOURCES/demo/photo.png", "missing.exr", "/", "C", "B_sh0"])
    if param.kind == "int":
        return param.name, int(_number_in(param, rng))
    if param.kind == "float":
        return param.name, _number_in(param, rng)
    n = param.length if param.length is not None else rng.choice([0, 1, 3, 9, 27])
    return param.name, [_number_in(param, rng) for _ in range(n)]


def mutate(doc: dict, rng: random.Random) -> dict:
    """One to four random mutations of a graph document (a changed copy).

    Deletes keys, swaps values for values of other types, NaN, ±Inf, huge
    integers, deep nesting, long strings, wrong versions, bad links and
    overrides, and renames nodes.

    Parameters
    ----------
    doc : dict
        A graph document (not changed).
    rng : random.Random
        The source of every choice.

    Returns
    -------
    dict
        The mutant (may hold the placeholders :func:`render` expands).
    """
    doc = copy.deepcopy(doc)
    for _ in range(rng.choice([1, 1, 1, 2, 2, 3, 4])):
        op = rng.choice(["delete", "replace", "replace", "param", "param", "version", "link", "override",
                         "rename", "ui", "schema", "add_key"] + ["valid_param"] * 8)
        nodes = doc.get("nodes") if isinstance(doc, dict) else None
        node_ids = list(nodes) if isinstance(nodes, dict) else []
        node = nodes[rng.choice(node_ids)] if node_ids else None
        if op in ("delete", "replace", "add_key"):
            paths = _containers(doc)
            target = _at(doc, rng.choice(paths))
            if isinstance(target, dict) and target:
                key = rng.choice(list(target))
                if op == "delete":
                    del target[key]
                elif op == "replace":
                    target[key] = _evil(rng)
                else:
                    target[rng.choice(["links", "bypass", "extra", "overrides", "inputs", "params", "ui"])] = \
                        _evil(rng)
            elif isinstance(target, list) and target:
                i = rng.randrange(len(target))
                if op == "delete":
                    del target[i]
                else:
                    target[i] = _evil(rng)
        elif op == "param" and isinstance(node, dict) and isinstance(node.get("params"), dict):
            params = node["params"]
            name = rng.choice(list(params) + ["unknown_param"]) if params else "unknown_param"
            params[name] = _evil(rng)
        elif op == "valid_param" and isinstance(node, dict) and isinstance(node.get("params"), dict):
            value = _valid_value(node.get("type"), rng)
            if value is not None:
                node["params"][value[0]] = value[1]
        elif op == "version" and isinstance(node, dict):
            node["version"] = rng.choice(VERSIONS)
        elif op == "link" and isinstance(node, dict):
            inputs = node.setdefault("inputs", {}) if isinstance(node.get("inputs", {}), dict) else None
            if inputs is not None:
                port = rng.choice(list(inputs) + ["background", "nope"]) if inputs else "background"
                src = rng.choice(node_ids + ["nope"])
                inputs[port] = rng.choice([[src, rng.choice(["image", "sh", "camera", "mask", "x"])], _evil(rng)])
        elif op == "override" and isinstance(node, dict):
            node["overrides"] = {rng.choice(["image", "sh", "composite", "camera", "nope"]): _evil(rng)}
        elif op == "rename" and node_ids:
            old = rng.choice(node_ids)
            new = rng.choice(["", "1abc", "a b", "x" * 1000, "photo", "ok_id", "é"])
            nodes[new] = nodes.pop(old)
        elif op == "ui":
            doc["ui"] = rng.choice([{"positions": {"photo": _evil(rng)}}, {"positions": _evil(rng)}, _evil(rng),
                                    {"positions": {"photo": [_evil(rng), 0]}}])
        elif op == "schema":
            doc["schema"] = rng.choice(VERSIONS + [_evil(rng)])
            if doc["schema"] == 0 and rng.random() < 0.5:
                doc["links"] = rng.choice([[["photo", "image", "blend", "background"]], [["a"]], _evil(rng),
                                           [[n, "image", m, "background"] for n in node_ids[:2] for m in node_ids[:2]]])
    return doc


def render(doc: Any, rng: random.Random) -> str:
    """JSON text of a mutant: placeholders become integers of more than 4,300
    digits or deep nesting, and the text is sometimes cut or damaged.

    Parameters
    ----------
    doc : Any
        A mutant from :func:`mutate`.
    rng : random.Random
        The source of every choice.

    Returns
    -------
    str
    """
    text = json.dumps(doc)
    text = text.replace(json.dumps(_HUGE), "1" * rng.choice([4301, 5000, 100]))
    depth = rng.choice([10, 63, 65, 500, 5000, 100_000])
    text = text.replace(json.dumps(_DEEP), "[" * depth + "]" * depth)
    r = rng.random()
    if r < 0.05:
        text = text[:rng.randrange(len(text) + 1)]
    elif r < 0.10:
        i = rng.randrange(len(text) + 1)
        text = text[:i] + rng.choice(["{", "]", '"', "\\", "NaN", "-", "\ud800", "1e999999"]) + text[i:]
    return text


def check_one(text: str, base_dir: str) -> str:
    """Load one mutant and evaluate its camera and lighting nodes.

    Parameters
    ----------
    text : str
        The graph's JSON text.
    base_dir : str
        The folder its relative paths resolve against.

    Returns
    -------
    str
        ``"loaded, evaluated"``, ``"loaded, evaluation refused"`` (a
        NeucompError from a node) or ``"refused"`` (a GraphError at load).

    Raises
    ------
    Exception
        Anything that is not a :class:`renderer.errors.NeucompError`: a bug.
    """
    from nodes.errors import GraphError
    from nodes.evaluate import Evaluator
    from nodes.graph_file import loads_graph
    from renderer.errors import NeucompError
    try:
        graph = loads_graph(text, source="mutant.json", base_dir=base_dir)
    except GraphError:
        return "refused"
    targets = [i for i, n in graph.nodes.items() if n.type == "camera"
               or (n.type == "sh_light" and n.params.get("mode") not in ("estimate",))]
    if not targets:
        return "loaded, nothing to evaluate"
    try:
        Evaluator(graph, parallel=False).evaluate(targets)
    except NeucompError:
        return "loaded, evaluation refused"
    return "loaded, evaluated"


def fuzz(n: int, seed: int = 0, examples: int = 3) -> tuple[collections.Counter, dict[str, list[str]]]:
    """Run ``n`` mutants of the bundled graphs.

    Parameters
    ----------
    n : int
        How many mutants.
    seed : int
        Seed of the mutations.
    examples : int
        How many offending mutants to keep per other exception type.

    Returns
    -------
    (Counter of outcomes, {exception description: [mutant text (cut), ...]})
    """
    rng = random.Random(seed)
    docs = list(bundled_documents().values())
    counts: collections.Counter = collections.Counter()
    bugs: dict[str, list[str]] = {}
    for _ in range(n):
        text = render(mutate(rng.choice(docs), rng), rng)
        try:
            counts[check_one(text, str(GRAPHS_DIR))] += 1
        except Exception as exc:           # noqa: BLE001 - counting bugs is the point
            key = f"{type(exc).__name__}: {str(exc)[:120]}"
            counts[f"BUG {type(exc).__name__}"] += 1
            bugs.setdefault(key, [])
            if len(bugs[key]) < examples:
                bugs[key].append(text[:300])
    return counts, bugs


def main(argv: list[str] | None = None) -> int:
    """Command line: ``fuzz_graphs.py N [--seed S]``; returns 1 when any mutant raised another exception.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("n", type=int, help="number of mutants")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    counts, bugs = fuzz(args.n, args.seed)
    for outcome, k in sorted(counts.items()):
        print(f"{k:8d}  {outcome}")
    for key, texts in bugs.items():
        print(f"\n{key}")
        for t in texts:
            print(f"   {t!r}")
    return 1 if bugs else 0


if __name__ == "__main__":
    sys.exit(main())
