"""The ``neucomp`` command line (SPEC section 5).

Exit status
-----------
0
    Success.
1
    Some items of a batch failed (photos of ``neucomp run``; for
    ``datagen``, the disk filled up); the others were done.
2
    Bad input or usage: a bad argument, an unreadable or malformed file, an
    output folder that cannot be made or written, not enough memory.  One line
    on stderr names the file, node, field or argument and the reason.
3
    The part asked for is not built yet.
70
    Internal error (a bug): one line ``neucomp CMD: internal error: TYPE:
    MESSAGE (details in LOGFILE)``; the traceback is in ``LOGFILE`` under
    ``$NEUCOMP_CACHE_DIR/logs`` (or ``~/.cache/neucomp/logs``).
130
    Interrupted (Ctrl-C, SIGINT).
143
    Terminated (SIGTERM).

No error prints a traceback unless the global ``--debug`` flag is given
(``neucomp --debug run ...``), which re-raises every error that is not one of
the project's own (:class:`renderer.errors.NeucompError`).
"""
from __future__ import annotations

import argparse
import datetime
import os
import signal
import sys
import threading
import traceback

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

EXIT_OK, EXIT_FAILURES, EXIT_INPUT, EXIT_NOT_BUILT = 0, 1, 2, 3
EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_TERMINATED = 70, 130, 143

#: the longest message printed (characters); longer ones are cut with "…".
MAX_MESSAGE = 400


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr (and exit status 2)."""

    def error(self, message: str):
        """Print ``PROG: error: MESSAGE (see 'PROG --help')`` and exit with status 2.

        Parameters
        ----------
        message : str
            argparse's reason.

        Raises
        ------
        SystemExit
            With status :data:`EXIT_INPUT`.
        """
        print(f"{self.prog}: error: {one_line(message)} (see '{self.prog} --help')", file=sys.stderr)
        raise SystemExit(EXIT_INPUT)


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM; it
    unwinds like Ctrl-C (finished work kept, temporary files removed)."""


#: the SIGTERM handlers :func:`main` has installed (a forked child drops them).
_OUR_HANDLERS: list = []


def _reset_sigterm_in_child() -> None:
    """In a forked child, give SIGTERM back its default action (a worker that
    is told to stop dies at once, even inside a long C call)."""
    try:
        if signal.getsignal(signal.SIGTERM) in _OUR_HANDLERS:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
    except (ValueError, OSError):
        pass


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_sigterm_in_child)


def one_line(text: object, limit: int = MAX_MESSAGE) -> str:
    """``text`` as one line of at most ``limit`` characters.

    Parameters
    ----------
    text : object
        A message (any object; ``str()`` of it).
    limit : int
        The most characters kept.

    Returns
    -------
    str
        White space (new lines included) collapsed to single spaces, cut with "…".
    """
    try:
        line = " ".join(str(text).split())
    except Exception:                      # noqa: BLE001 - a str() that fails must not hide the error
        line = f"<{type(text).__name__}>"
    return line if len(line) <= limit else line[:limit - 1] + "…"


def log_dir() -> str:
    """The folder of internal-error logs.

    Returns
    -------
    str
        ``$NEUCOMP_CACHE_DIR/logs`` when the variable is set, else
        ``~/.cache/neucomp/logs``.
    """
    root = os.environ.get("NEUCOMP_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "neucomp")
    return os.path.join(root, "logs")


def write_error_log(command: str, argv: list[str], exc: BaseException) -> tuple[str | None, str | None]:
    """Write the traceback of an internal error to a new log file (atomically).

    Parameters
    ----------
    command : str
        The subcommand that failed.
    argv : list of str
        The arguments it was given.
    exc : BaseException
        The error, with its traceback.

    Returns
    -------
    (path, None) when the log was written, (None, reason) when it could not be.
    """
    from renderer.atomic import atomic_write_text
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = os.path.join(log_dir(), f"neucomp-{command}-{stamp}-{os.getpid()}.log")
    text = (f"neucomp {command}: internal error\nargv: {argv!r}\npython: {sys.version.split()[0]}\n"
            f"time: {datetime.datetime.now().isoformat(timespec='seconds')}\n\n"
            + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        atomic_write_text(path, text)
    except (OSError, ValueError) as err:
        return None, one_line(getattr(err, "strerror", None) or err, 120)
    return path, None


def _os_error(exc: OSError) -> str:
    """One line for an OSError: the path(s) it names and the reason."""
    reason = exc.strerror or one_line(exc) or type(exc).__name__
    paths = [os.fsdecode(f) for f in (exc.filename, exc.filename2) if f is not None and not isinstance(f, int)]
    if not paths:
        return reason
    hint = ""
    if exc.errno in (20, 21, 17):        # ENOTDIR, EISDIR, EEXIST
        hint = " (a file is where a folder is expected, or the other way round)"
    elif exc.errno in (13, 30, 1):       # EACCES, EROFS, EPERM
        hint = " (no permission to write there)"
    return f"{' → '.join(paths)}: {reason}{hint}"

#: subcommands whose part is not built yet, and the issue that builds it.
NOT_BUILT = {
    "gui": "the desktop compositor (issue #6)",
    "datagen": "the synthetic training data generator (issue #4)",
    "train": "network training (issue #5)",
    "eval": "network evaluation (issue #5)",
    "export": "ONNX export (issue #5)",
}


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="neucomp", description="Neural compositor: virtual objects in photographs "
                "with PRT shadows and reflections (node graphs, batch replay, layer stacks).",
                epilog="Exit status: 0 success, 1 some batch items failed, 2 bad input or usage, 3 not built, "
                       "70 internal error (traceback in a log file), 130 interrupted, 143 terminated.")
    p.add_argument("--debug", action="store_true",
                   help="show the traceback of an internal error instead of writing it to a log file")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    run = sub.add_parser("run", help="replay a saved graph over photos", description="Apply a saved graph to "
                         "many photos: writes <stem>.<format> per photo and, with --layers, <stem>.exr.")
    run.add_argument("graph", help="graph file (JSON)")
    run.add_argument("--input", "-i", nargs="+", required=True, metavar="PHOTO", help="photos, glob patterns, frame patterns (shot.####.exr, shot.%%04d.png) or videos")
    run.add_argument("--output", "-o", required=True, metavar="DIR", help="output folder (created if missing)")
    run.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                     help="set a parameter before running (JSON values: 120, [1,2], true); repeatable")
    run.add_argument("--layers", action="store_true", help="also write the EXR layer stack per photo")
    run.add_argument("--format", default="png", choices=["png", "jpg", "tif", "exr"], help="composite format")
    run.add_argument("--input-node", metavar="ID", help="the load_image node the photos go into (default: 'photo')")
    run.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    from .cli_shot import add_shot_arguments
    add_shot_arguments(run)

    demo = sub.add_parser("demo", help="run the default graph on the bundled demo photo, headless")
    demo.add_argument("--output", "-o", default="out/demo", metavar="DIR", help="output folder (default out/demo)")

    from .cli_nodes import add_arguments as add_nodes_arguments
    add_nodes_arguments(sub)

    bench = sub.add_parser("bench", help="benchmarks (print figures)")
    bench.add_argument("what", choices=["render", "datagen", "nets", "pipeline", "gui", "camera"])
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--size", metavar="WxH", help="pipeline: the photo's size (the demo photo resized; "
                       "default its own 1280x720)")
    bench.add_argument("--graph", metavar="GRAPH", help="pipeline: a bundled graph's name (default, "
                       "several_objects) or a graph file (default: default)")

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
    "camera": ("app.cli_camera", "add_arguments", "run"),
    "export-nuke": ("app.cli_handoff", "add_nuke_arguments", "run_nuke"),
    "export-blender": ("app.cli_handoff", "add_blender_arguments", "run_blender"),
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


def _exit_code(code) -> int:
    """The exit status a ``SystemExit`` carries (None: 0; a message: printed, 2)."""
    if code is None:
        return EXIT_OK
    if isinstance(code, int):
        return code
    print(one_line(code), file=sys.stderr)
    return EXIT_INPUT


def main(argv: list[str] | None = None) -> int:
    """Run one ``neucomp`` command and return its exit status (never raises
    without ``--debug``, whatever goes wrong).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (the module docstring lists them).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    installed, previous, terminated = False, None, []
    main_pid = os.getpid()

    def on_sigterm(signum, frame):
        if os.getpid() != main_pid:        # a forked worker: die as SIGTERM means
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        terminated.append(signum)
        raise Terminated()

    if threading.current_thread() is threading.main_thread():
        try:
            previous = signal.signal(signal.SIGTERM, on_sigterm)
            installed = True
            _OUR_HANDLERS.append(on_sigterm)
        except (ValueError, OSError):
            pass
    try:
        code = _main(argv)
        # a part that reports its own interruption (datagen) says 130 for SIGTERM too
        return EXIT_TERMINATED if terminated and code == EXIT_INTERRUPTED else code
    finally:
        if installed:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
            _OUR_HANDLERS.remove(on_sigterm)


def _main(argv: list[str]) -> int:
    debug = _debug_is_global(argv)
    command = "?"
    try:
        parser = _parser()
        args, extra = parser.parse_known_args(argv)
        command = args.command
        unbuilt = args.command in NOT_BUILT and not hasattr(args, "gui_args") and _part(args.command) is None
        if extra and not unbuilt and args.command != "gui":
            name = " ".join(["neucomp", args.command] + ([args.action] if getattr(args, "action", None) else []))
            print(f"{name}: error: unrecognized arguments: {one_line(' '.join(extra), 200)} "
                  f"(see '{name} --help')", file=sys.stderr)
            return EXIT_INPUT
        debug = args.debug
        code = _dispatch(args, extra)
        return EXIT_INPUT if code is None else code
    except SystemExit as exc:
        return _exit_code(exc.code)
    except BaseException as exc:           # noqa: BLE001 - every error ends as one line and a status
        return _report(exc, command, argv, debug)


def _debug_is_global(argv: list[str]) -> bool:
    """Whether ``--debug`` comes before the subcommand (where the parser takes it)."""
    for arg in argv:
        if arg == "--debug":
            return True
        if not arg.startswith("-"):
            return False
    return False


def _report(exc: BaseException, command: str, argv: list[str], debug: bool) -> int:
    """Print the one line for an error that ended ``command`` and return its exit status."""
    from renderer.errors import NeucompError, NotBuiltError
    name = f"neucomp {command}" if command and command != "?" else "neucomp"
    if isinstance(exc, NotBuiltError):
        print(f"{name}: not built yet — {one_line(exc)}", file=sys.stderr)
        return EXIT_NOT_BUILT
    if isinstance(exc, NeucompError):
        print(f"{name}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    if isinstance(exc, Terminated):
        print(f"{name}: terminated (SIGTERM); finished work is kept", file=sys.stderr)
        return EXIT_TERMINATED
    if isinstance(exc, KeyboardInterrupt):
        print(f"{name}: interrupted; finished work is kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    if debug or not isinstance(exc, Exception):
        raise exc
    if isinstance(exc, MemoryError):
        print(f"{name}: error: not enough memory{': ' + one_line(exc, 120) if str(exc) else ''} (try smaller "
              "inputs, a smaller resolution or fewer workers)", file=sys.stderr)
        return EXIT_INPUT
    if isinstance(exc, OSError):
        print(f"{name}: error: {one_line(_os_error(exc))}", file=sys.stderr)
        return EXIT_INPUT
    path, why = write_error_log(command, argv, exc)
    where = f"details in {path}" if path else f"no log written: {why}; run with --debug for the traceback"
    print(f"{name}: internal error: {type(exc).__name__}: {one_line(exc, 200)} ({where})", file=sys.stderr)
    return EXIT_INTERNAL


def _dispatch(args, extra: list[str]) -> int | None:
    """Run the parsed command; errors propagate to :func:`_report`."""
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
        from .cli_nodes import run as run_nodes
        return run_nodes(args)
    if args.command == "bench":
        from .cli_bench import cmd_bench
        return cmd_bench(args)
    return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
