import os
import stat

import pytest

from egomod.io import atomic_write, git_sha


def test_atomic_write_replaces_only_on_success(tmp_path):
    p = tmp_path / "f.txt"
    with atomic_write(p, "w") as fh:
        fh.write("one")
    assert p.read_text() == "one"
    with pytest.raises(RuntimeError), atomic_write(p, "w") as fh:
        fh.write("two")
        raise RuntimeError("interrupted")
    assert p.read_text() == "one"
    assert [q.name for q in tmp_path.iterdir()] == ["f.txt"]


def test_atomic_write_gives_normal_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        p = tmp_path / "new.bin"
        with atomic_write(p) as fh:
            fh.write(b"x")
        assert stat.S_IMODE(p.stat().st_mode) == 0o644  # not mkstemp's 0600
        p.chmod(0o640)
        with atomic_write(p) as fh:
            fh.write(b"y")
        assert stat.S_IMODE(p.stat().st_mode) == 0o640  # an existing file keeps its mode
    finally:
        os.umask(old)


def test_git_sha_outside_a_checkout(tmp_path):
    assert git_sha(tmp_path) is None
    (tmp_path / ".git").mkdir()
    (tmp_path / ".git" / "HEAD").write_text("0123abcd\n")
    assert git_sha(tmp_path) == "0123abcd"
