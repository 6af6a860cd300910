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
    The part asked for is not available in this installation
    (:class:`renderer.errors.NotBuiltError`).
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
the project's own (:class:`renderer.errors.NeucompError`).  A crash in
native code (the process killed by SIGSEGV or SIGABRT) prints the Python
stacks of every thread on stderr (:mod:`faulthandler`), to say which step
was running.

Commands
--------
Each subcommand lives in its own module, named in the plain table
:data:`COMMANDS` (the module's function that adds its arguments, and the one
that runs it).  A command's ``--json`` prints exactly one JSON document on
stdout; everything else (notes, "wrote …", progress bars, warnings) goes to
stderr, and output written straight to the stdout file descriptor (a C
library, a child process) is sent to stderr while a ``--json`` command runs.

Logging
-------
The project's loggers (``neucomp.*``, ``app``, ``nodes``, ``renderer``,
``nets``, ``datagen``) print to stderr: informative messages ("wrote …") by
default, ``-v`` adds debug messages, ``-q`` keeps warnings and errors only
(``-qq`` errors only).  These are the global flags, before the command
(``neucomp -q eval ...``); a command's own ``--quiet`` (``neucomp run
--quiet``) still turns off its progress bars.  Other libraries' messages
print at warning and above (with ``-vv``, everything).
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import faulthandler
import io
import logging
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

#: subcommand → (module, function adding its arguments to the subparsers, function
#: running it with the parsed arguments and returning the exit status), in the
#: order ``neucomp --help`` lists them.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "run": ("app.cli_run", "add_run_arguments", "cmd_run"),
    "demo": ("app.cli_run", "add_demo_arguments", "cmd_demo"),
    "nodes": ("app.cli_nodes", "add_arguments", "run"),
    "bench": ("app.cli_bench", "add_arguments", "cmd_bench"),
    "gui": ("app.cli_gui", "add_arguments", "run"),
    "datagen": ("datagen.cli", "add_arguments", "run"),
    "train": ("nets.cli", "add_train_arguments", "run_train"),
    "eval": ("nets.cli", "add_eval_arguments", "run_eval"),
    "export": ("nets.cli", "add_export_arguments", "run_export"),
    "lighting": ("app.cli_lighting", "add_arguments", "run"),
    "camera": ("app.cli_camera", "add_arguments", "run"),
    "export-nuke": ("app.cli_handoff", "add_nuke_arguments", "run_nuke"),
    "export-blender": ("app.cli_handoff", "add_blender_arguments", "run_blender"),
}

#: the top-level packages whose loggers print at the level -v / -q choose
_OUR_LOGGERS = ("neucomp", "app", "nodes", "renderer", "nets", "datagen", "resources")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="neucomp", description="Neural compositor: virtual objects in photographs "
                "with PRT shadows and reflections (node graphs, batch replay, layer stacks).",
                epilog="Exit status: 0 success, 1 some batch items failed, 2 bad input or usage, 3 not available, "
                       "70 internal error (traceback in a log file), 130 interrupted, 143 terminated.")
    p.add_argument("--debug", action="store_true",
                   help="show the traceback of an internal error instead of writing it to a log file")
    p.add_argument("-v", "--verbose", dest="log_verbose", action="count", default=0,
                   help="more messages on stderr (debug; -vv: other libraries' too)")
    p.add_argument("-q", "--quiet", dest="log_quiet", action="count", default=0,
                   help="fewer messages on stderr: warnings and errors only (-qq: errors only)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        _command(name)[0](sub)
    return p


def _command(name: str):
    """The (add arguments, run) functions of a subcommand (:data:`COMMANDS`)."""
    import importlib
    module_name, add, run = COMMANDS[name]
    module = importlib.import_module(module_name)
    return getattr(module, add), getattr(module, run)


def log_level(verbose: int, quiet: int) -> int:
    """The level of the project's loggers for ``-v`` / ``-q`` counts (default INFO)."""
    steps = [logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR]
    return steps[max(0, min(len(steps) - 1, 1 - verbose + quiet))]


class _StderrHandler(logging.Handler):
    """Writes each record as one line to the current ``sys.stderr`` (so a test's
    capture sees it): ``message`` for INFO, ``neucomp CMD: warning: message``
    for the others; other libraries' records below WARNING only with ``-vv``."""

    def __init__(self, command: str, level: int, everything: bool) -> None:
        super().__init__(logging.DEBUG)
        self.command, self.ours_level, self.everything = command, level, everything

    def filter(self, record: logging.LogRecord) -> bool:
        ours = record.name.split(".")[0] in _OUR_LOGGERS
        floor = self.ours_level if ours or self.everything else max(self.ours_level, logging.WARNING)
        return record.levelno >= floor

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
            if record.levelno != logging.INFO:
                where = f"{record.name}: " if record.levelno < logging.INFO else ""
                text = f"neucomp {self.command}: {record.levelname.lower()}: {where}{text}"
            sys.stderr.write(text + "\n")
            sys.stderr.flush()
        except Exception:                  # noqa: BLE001 - logging must never end a command
            self.handleError(record)


@contextlib.contextmanager
def _logging(command: str, verbose: int, quiet: int):
    """Route the loggers to stderr at the level -v / -q choose, for one command."""
    level = log_level(verbose, quiet)
    handler = _StderrHandler(command, level, verbose >= 2)
    root = logging.getLogger()
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(min(level, logging.WARNING) if verbose < 2 else logging.DEBUG)
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)


@contextlib.contextmanager
def _json_stdout():
    """While a ``--json`` command runs: what is written to file descriptor 1 by
    anything but Python's ``sys.stdout`` (a C library, a child process that
    inherits it) goes to stderr; ``sys.stdout`` keeps the real stdout."""
    try:
        sys.stdout.flush()
        real = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    saved = sys.stdout
    try:
        os.dup2(2, 1)
        stream = open(real, "w", encoding=getattr(saved, "encoding", None) or "utf-8", closefd=False)
    except OSError:
        os.close(real)
        yield
        return
    try:
        if _is_fd1(saved):              # (under a test's capture sys.stdout is not fd 1: kept)
            sys.stdout = stream
        yield
    finally:
        try:
            sys.stdout.flush()
        finally:
            sys.stdout = saved
            stream.close()
            os.dup2(real, 1)
            os.close(real)


def _is_fd1(stream) -> bool:
    try:
        return stream.fileno() == 1
    except (OSError, ValueError, AttributeError):
        return False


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
    _enable_crash_stacks()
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


def _enable_crash_stacks() -> None:
    """On a fatal signal in native code (SIGSEGV, SIGABRT, ...), print the Python stacks of every thread to stderr.

    A crash in a C library (Ray's core worker, a GL driver) otherwise ends the
    process with a bare ``-11`` and nothing said; the stacks name the command's
    step that was running.  Libraries that install their own handler later
    (Ray's) pass the signal on to this one.
    """
    if faulthandler.is_enabled():
        return
    with contextlib.suppress(AttributeError, ValueError, OSError, io.UnsupportedOperation):
        faulthandler.enable(file=sys.stderr, all_threads=True)


def _main(argv: list[str]) -> int:
    debug = _debug_is_global(argv)
    command = "?"
    try:
        parser = _parser()
        args, extra = parser.parse_known_args(argv)
        command = args.command
        if extra and command != "gui":
            name = " ".join(["neucomp", args.command] + ([args.action] if getattr(args, "action", None) else []))
            print(f"{name}: error: unrecognized arguments: {one_line(' '.join(extra), 200)} "
                  f"(see '{name} --help')", file=sys.stderr)
            return EXIT_INPUT
        debug = args.debug
        with _logging(command, args.log_verbose, args.log_quiet):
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
        print(f"{name}: not available — {one_line(exc)}", file=sys.stderr)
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
    """Run the parsed command (``gui`` gets the arguments the parser left);
    errors propagate to :func:`_report`."""
    if args.command == "gui":
        args.gui_args = list(args.gui_args) + list(extra)
    run = _command(args.command)[1]
    if getattr(args, "json", False):
        with _json_stdout():
            return run(args)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
