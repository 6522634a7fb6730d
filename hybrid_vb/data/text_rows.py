"""The rows of a small text table (a MOT track file, an attitude file): comma- or
whitespace-separated fields, ``#`` lines and blank lines skipped, a missing or unreadable file
one line of :class:`~hybrid_vb.errors.FormatError`."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import FormatError


def text_rows(path: str | os.PathLike, what: str) -> list[tuple[int, str, list[str]]]:
    """``(line number, line, fields)`` of each row of ``path`` (``what`` names the kind of file
    in the error for a folder, e.g. ``"a MOT track file"``)."""
    path = Path(path)
    out = []
    try:
        with open(path, "rb") as fh:  # a binary file is not read as text (its bytes shown)
            head = fh.read(4096)
        if head.startswith(b"PK\x03\x04") or b"\x00" in head:
            kind = "a .npz (zip) file" if head.startswith(b"PK") else "a binary file"
            raise FormatError(f"{path}: {kind}, not {what} (text rows)")
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            for lineno, raw in enumerate(fh, 1):
                line = raw.strip()
                if not line or line.startswith("#"):
                    continue
                fields = ([f.strip() for f in line.split(",")] if "," in line
                          else line.split())
                out.append((lineno, line, fields))
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FormatError(f"{path}: is a folder, not {what}") from None
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    return out
