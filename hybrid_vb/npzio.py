"""Safe, deterministic, atomic ``.npz`` reading and writing.

- Reading never unpickles (``allow_pickle=False``) and turns every failure into a one-line
  :class:`~hybrid_vb.errors.FormatError` naming the file and key.
- Writing is byte-for-byte deterministic (fixed zip timestamps, sorted keys) so the same inputs
  and seed give the same file, and atomic (a temporary file in the target folder, then
  ``os.replace``) so an interrupted run never leaves a half-written output behind.
"""

from __future__ import annotations

import errno
import io
import os
import stat
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .errors import FormatError

_FIXED_DATE = (1980, 1, 1, 0, 0, 0)


def read_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Load every array of an ``.npz`` file without unpickling anything.

    Raises :class:`FormatError` (one line) when the file is missing, is not an npz archive, or
    holds an object (pickled) array in any key.
    """
    path = Path(path)
    if path.is_dir():
        raise FormatError(f"{path}: is a folder, not a .npz file")
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
    except OSError as exc:
        raise FormatError(f"{path}: cannot be read ({_short(exc)})") from None
    if not magic.startswith(b"PK") and not magic.startswith(b"\x93NUMPY"):
        # numpy would call any other file "pickled (object) data", which misleads
        what = "an empty file" if not magic else "not a zip archive"
        raise FormatError(f"{path}: not a .npz archive ({what})")
    try:
        npz = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises many kinds for garbage input
        raise FormatError(f"{path}: not a .npz archive (truncated or corrupt zip: "
                          f"{_short(exc)})") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise FormatError(f"{path}: not a .npz archive (a single .npy array)")
    out: dict[str, np.ndarray] = {}
    with npz:
        for key in npz.files:
            try:
                out[key] = npz[key]
            except ValueError as exc:
                if "pickle" in str(exc).lower():
                    raise FormatError(
                        f"{path}: key '{key}' holds a pickled object array "
                        "(refused: files are read with allow_pickle=False)") from None
                raise FormatError(f"{path}: key '{key}' cannot be read ({_short(exc)})") from None
            except Exception as exc:
                raise FormatError(f"{path}: key '{key}' cannot be read ({_short(exc)})") from None
    return out


def write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray],
              compress: bool = True) -> Path:
    """Write ``arrays`` to ``path`` deterministically and atomically; returns the path.

    Object arrays are refused (they would need pickling to read back).
    """
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED

    def write(fh):
        with zipfile.ZipFile(fh, "w", compression=method) as zf:
            for key in sorted(arrays):
                arr = np.asanyarray(arrays[key])
                if arr.dtype.hasobject:
                    raise ValueError(f"key '{key}': object arrays cannot be written")
                buf = io.BytesIO()
                np.lib.format.write_array(buf, arr, allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_FIXED_DATE)
                info.compress_type = method
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())

    return write_atomic(path, write, binary=True)


def write_atomic(path: str | os.PathLike, write, binary: bool = False) -> Path:
    """Call ``write(fh)`` on a temporary file in ``path``'s folder (created if missing), then
    put it in place with ``os.replace``: an interrupted run never leaves half a file (only a
    hidden ``.NAME.*.tmp`` after a hard kill). A file already there keeps its permission bits
    and a symbolic link stays a link (its target is rewritten); a new file gets the usual
    ``0o666`` less the umask. Returns the path."""
    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    _no_file_in_the_way(path.parent, str(path))
    made = [d for d in (path.parent, *path.parent.parents) if not d.exists()]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # the folder: name the file asked for, not mkstemp's
        _remove_empty(made)
        raise _naming(exc, path, exc.filename) from None
    try:
        with (os.fdopen(fd, "wb") if binary else
              os.fdopen(fd, "w", encoding="utf-8", newline="\n")) as fh:
            write(fh)
        os.chmod(tmp, _mode_for(path))
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        _remove_empty(made)  # a failed write leaves no folder it made either
        if isinstance(exc, OSError):
            raise _naming(exc, path, tmp) from None
        raise
    return path


def _mode_for(path: Path) -> int:
    """The permission bits a rewrite of ``path`` keeps, or a new file's (0o666 less the umask)."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (innermost first) where they exist and are empty."""
    for d in folders:
        try:
            d.rmdir()
        except OSError:
            pass


def _naming(exc: OSError, path: Path, tmp: str | None) -> OSError:
    """``exc`` naming the file the user asked for rather than the hidden temporary one (a
    full disk, a folder that cannot be written); an error about another file is kept."""
    if exc.filename not in (None, tmp, str(path.parent), path.parent):
        return exc
    return OSError(exc.errno, exc.strerror or type(exc).__name__, str(path))


def _no_file_in_the_way(folder: Path, what: str) -> None:
    """Raise a one-line ConfigError when ``folder`` or the nearest of its parents that exists
    is a file (mkdir would say only "File exists" or "Not a directory")."""
    from .errors import ConfigError

    up = Path(folder)
    while not up.exists() and up != up.parent:
        up = up.parent
    if up.exists() and not up.is_dir():
        raise ConfigError(f"{what}: {up} is a file, not a folder")


def check_writable(folder: str | os.PathLike, what: str) -> None:
    """Raise a one-line :class:`~hybrid_vb.errors.ConfigError` naming ``what`` (the argument
    the folder came from) unless a file can be written in ``folder`` (created if missing):
    checked before a long run, so that its results are not computed for nowhere."""
    from .errors import ConfigError

    folder = Path(folder)
    _no_file_in_the_way(folder, what)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".hybrid_vb.", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        if folder.is_dir() and exc.errno == errno.ENOENT:  # e.g. /proc: there, but no files
            reason = "the folder exists but takes no new files"
        raise ConfigError(f"{what}: cannot write to the folder {folder} ({reason})") from None


def missing_part(folder: Path) -> Path | None:
    """The outermost of ``folder`` and its parents that does not exist yet (None: it does)."""
    top = None
    for q in (folder, *folder.parents):
        if q.exists():
            break
        top = q
    return top


def remove_if_empty(folder: Path, top: Path | None) -> None:
    """Remove the empty folders from ``folder`` up to ``top`` (what :func:`missing_part` said
    this run made): a run that wrote nothing leaves no folder behind."""
    if top is None:
        return
    for q in (folder, *folder.parents):
        try:
            q.rmdir()  # only an empty folder
        except OSError:
            return
        if q == top:
            return


def check_output_file(path: str | os.PathLike, what: str, kind: str,
                      make_folder: bool = True) -> None:
    """Raise a one-line :class:`~hybrid_vb.errors.ConfigError` naming ``what`` (the argument,
    e.g. ``"--csv out/"``) when the output file ``path`` is a folder (the write would say only
    "Is a directory") or its folder takes no files (:func:`check_writable`, which makes it
    when missing; with ``make_folder=False`` a missing folder is left to the write, which
    makes it); ``kind`` is the file name the help shows (``"TRACKS.csv"``)."""
    from .errors import ConfigError

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what}: is a folder; give a file name ({kind})")
    if make_folder or path.parent.is_dir():
        check_writable(path.parent, what)


def check_distinct(outputs, inputs=()) -> None:
    """Raise a one-line :class:`~hybrid_vb.errors.ConfigError` when an output path names an
    input's file or another output's (``outputs`` / ``inputs``: ``(argument, path)`` pairs;
    None paths are skipped; paths compared resolved, links followed): a command must not
    write over what it reads, nor one of its outputs over another."""
    from .errors import ConfigError

    seen: dict[Path, str] = {}
    for what, p in inputs:
        if p is not None:
            seen.setdefault(Path(p).resolve(), what)
    for what, p in outputs:
        if p is None:
            continue
        key = Path(p).resolve()
        if key in seen:
            raise ConfigError(f"{what}: {p} is also {seen[key]}, which it would overwrite; "
                              "give another path")
        seen[key] = what


def json_text(obj, indent: int = 1) -> str:
    """``obj`` as strict JSON (RFC 8259, which every parser reads): a NaN or infinite number,
    which Python's ``json`` would write as a bare ``NaN``, becomes ``null``; numpy scalars and
    arrays become numbers and lists; anything else its ``str``."""
    import json
    import math

    def clean(o):
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, np.ndarray):
            return clean(o.tolist())
        if isinstance(o, (np.floating, np.integer, np.bool_)):
            o = o.item()
        if isinstance(o, float):
            return o if math.isfinite(o) else None
        if o is None or isinstance(o, (bool, int, str)):
            return o
        return str(o)

    return json.dumps(clean(obj), indent=indent, allow_nan=False)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically (:func:`write_atomic`)."""
    return write_atomic(path, lambda fh: fh.write(text))


def _short(exc: BaseException) -> str:
    msg = str(exc).strip().splitlines()
    text = msg[0] if msg else type(exc).__name__
    return text if len(text) <= 120 else text[:117] + "..."
