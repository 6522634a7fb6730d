"""Outputs are rewritten in place of what was there: a file keeps its permission bits, a
symbolic link stays a link (its target gets the new content), a new file gets 0o666 less the
umask (as ``open`` would), never a fixed mode."""

import os
import stat

import numpy as np

from hybrid_vb.npzio import write_atomic, write_npz, write_text_atomic


def _mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


def test_a_rewritten_file_keeps_its_permission_bits(tmp_path):
    out = tmp_path / "r.txt"
    out.write_text("old")
    os.chmod(out, 0o600)
    write_text_atomic(out, "new")
    assert out.read_text() == "new" and _mode(out) == 0o600
    os.chmod(out, 0o664)
    write_atomic(out, lambda fh: fh.write(b"bytes"), binary=True)
    assert out.read_bytes() == b"bytes" and _mode(out) == 0o664


def test_a_new_file_gets_the_umask(tmp_path):
    old = os.umask(0o077)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "a.txt") == 0o600
    old = os.umask(0o002)
    try:
        write_npz(tmp_path / "b.npz", {"a": np.arange(3)})
    finally:
        os.umask(old)
    assert _mode(tmp_path / "b.npz") == 0o664


def test_a_symbolic_link_stays_a_link(tmp_path):
    (tmp_path / "store").mkdir()
    target = tmp_path / "store" / "model.pt"
    target.write_bytes(b"old")
    link = tmp_path / "model.pt"
    link.symlink_to(target)
    write_atomic(link, lambda fh: fh.write(b"new"), binary=True)
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_bytes() == b"new"
    assert sorted(p.name for p in (tmp_path / "store").iterdir()) == ["model.pt"]  # no temp left
