"""Domain errors: each carries a one-line message meant for the user, naming the file, key,
frame or argument at fault. CLIs print ``str(err)`` and exit non-zero; no traceback."""


class HybridVBError(Exception):
    """Base class of every error hybrid_vb reports to a user."""


class FormatError(HybridVBError):
    """A sequence.npz / result.npz violates FORMAT.md."""


class ConfigError(HybridVBError):
    """A bad argument, option or checkpoint."""


def run_cli(command, args, interrupted: str = "interrupted") -> int:
    """``command(args)`` for a CLI's ``main``: a :class:`HybridVBError` or an ``OSError`` (an
    output that cannot be written, a full disk) becomes one line ``error: ...`` and exit 2,
    Ctrl-C the line ``interrupted`` and exit 130 — never a traceback."""
    import sys

    try:
        return command(args)
    except HybridVBError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(interrupted, file=sys.stderr)
        return 130


def quiet_pipe(argv) -> None:
    """For a command run from a shell (``argv is None``): a reader that goes away (``score ...
    | head``) ends the command quietly, as for any Unix tool (the default SIGPIPE action),
    instead of a BrokenPipeError traceback. Calls from Python (tests) are left alone."""
    if argv is not None:
        return
    import signal
    import threading

    if hasattr(signal, "SIGPIPE") and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
