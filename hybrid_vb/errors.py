"""Domain errors: each carries a one-line message meant for the user, naming the file, key,
frame or argument at fault. CLIs print ``str(err)`` and exit non-zero; no traceback."""


class HybridVBError(Exception):
    """Base class of every error hybrid_vb reports to a user."""


class FormatError(HybridVBError):
    """A sequence.npz / result.npz violates FORMAT.md."""


class ConfigError(HybridVBError):
    """A bad argument, option or checkpoint."""
