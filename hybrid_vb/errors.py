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
    except BrokenPipeError:  # the reader went away (``score ... | head``): stop quietly
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 141
    except OSError as exc:
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(interrupted, file=sys.stderr)
        return 130
