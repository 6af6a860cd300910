"""The ``neucomp`` command line (SPEC section 5).

Exit status: 0 success; 1 some photos of a batch failed; 2 bad input or
usage; 3 the part asked for is not built yet; 130 interrupted.
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

EXIT_FAILURES, EXIT_INPUT, EXIT_NOT_BUILT = 1, 2, 3

#: subcommands whose part is not built yet, and the issue that builds it.
NOT_BUILT = {
    "gui": "the desktop compositor (issue #6)",
    "datagen": "the synthetic training data generator (issue #4)",
    "train": "network training (issue #5)",
    "eval": "network evaluation (issue #5)",
    "export": "ONNX export (issue #5)",
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="neucomp", description="Neural compositor: virtual objects in photographs "
                                "with PRT shadows and reflections (node graphs, batch replay, layer stacks).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    run = sub.add_parser("run", help="replay a saved graph over photos", description="Apply a saved graph to "
                         "many photos: writes <stem>.<format> per photo and, with --layers, <stem>.exr.")
    run.add_argument("graph", help="graph file (JSON)")
    run.add_argument("--input", "-i", nargs="+", required=True, metavar="PHOTO", help="photos or glob patterns")
    run.add_argument("--output", "-o", required=True, metavar="DIR", help="output folder (created if missing)")
    run.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                     help="set a parameter before running (JSON values: 120, [1,2], true); repeatable")
    run.add_argument("--layers", action="store_true", help="also write the EXR layer stack per photo")
    run.add_argument("--format", default="png", choices=["png", "jpg", "tif", "exr"], help="composite format")
    run.add_argument("--input-node", metavar="ID", help="the load_image node the photos go into (default: 'photo')")
    run.add_argument("--quiet", "-q", action="store_true", help="no progress bar")

    demo = sub.add_parser("demo", help="run the default graph on the bundled demo photo, headless")
    demo.add_argument("--output", "-o", default="out/demo", metavar="DIR", help="output folder (default out/demo)")

    nodes = sub.add_parser("nodes", help="list the node types with their ports and parameters")
    nodes.add_argument("--json", action="store_true", help="machine-readable output")

    bench = sub.add_parser("bench", help="benchmarks (print figures)")
    bench.add_argument("what", choices=["render", "datagen", "nets", "pipeline", "gui"])
    bench.add_argument("--json", action="store_true", help="print one JSON object")

    for name, what in NOT_BUILT.items():
        if not _add_part_arguments(name, sub):
            sub.add_parser(name, help=f"[not built yet: {what}]")
    for name in PART_COMMANDS:
        if name not in NOT_BUILT:
            _add_part_arguments(name, sub)
    return p


#: subcommand → (module, function adding its arguments, function running it)
PART_COMMANDS = {
    "datagen": ("datagen.cli", "add_arguments", "run"),
    "train": ("nets.cli", "add_train_arguments", "run_train"),
    "eval": ("nets.cli", "add_eval_arguments", "run_eval"),
    "export": ("nets.cli", "add_export_arguments", "run_export"),
    "lighting": ("app.cli_lighting", "add_arguments", "run"),
}


def _part(name: str):
    """The (module, add, run) of a part's subcommand when that part is built."""
    import importlib
    import importlib.util
    entry = PART_COMMANDS.get(name)
    if entry is None or importlib.util.find_spec(entry[0]) is None:
        return None
    module = importlib.import_module(entry[0])
    add, run = getattr(module, entry[1], None), getattr(module, entry[2], None)
    return (module, add, run) if add and run else None


def _add_part_arguments(name: str, sub) -> bool:
    if name == "gui":
        import importlib.util
        if importlib.util.find_spec("app.main") is None:
            return False
        gui = sub.add_parser("gui", help="open the desktop compositor", add_help=False)
        gui.add_argument("gui_args", nargs=argparse.REMAINDER)
        return True
    part = _part(name)
    if part is None:
        return False
    part[1](sub)
    return True


def _not_built(command: str) -> int:
    print(f"neucomp {command}: not built yet — {NOT_BUILT.get(command, 'this part')} does not exist in this "
          "version. Nothing was done.", file=sys.stderr)
    return EXIT_NOT_BUILT


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    unbuilt = args.command in NOT_BUILT and not hasattr(args, "gui_args") and _part(args.command) is None
    if extra and not unbuilt and args.command != "gui":
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    from renderer.errors import NeucompError, NotBuiltError
    try:
        if args.command == "gui" and hasattr(args, "gui_args"):
            from .main import run_gui
            return run_gui(list(args.gui_args) + extra)
        part = _part(args.command)
        if part is not None:
            return part[2](args)
        if args.command in NOT_BUILT:
            return _not_built(args.command)
        if args.command == "run":
            from .cli_run import cmd_run
            return cmd_run(args)
        if args.command == "demo":
            from .cli_run import cmd_demo
            return cmd_demo(args)
        if args.command == "nodes":
            from .cli_run import cmd_nodes
            return cmd_nodes(args)
        if args.command == "bench":
            from .cli_bench import cmd_bench
            return cmd_bench(args)
    except NotBuiltError as exc:
        print(f"neucomp {args.command}: not built yet — {exc}", file=sys.stderr)
        return EXIT_NOT_BUILT
    except NeucompError as exc:
        print(f"neucomp {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"neucomp {args.command}: interrupted", file=sys.stderr)
        return 130
    return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
