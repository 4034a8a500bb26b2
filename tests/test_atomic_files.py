"""Atomic writes: all or nothing, the old file intact after any failure, no temporary file left behind."""

import os

import pytest

from lanegraph import atomic_files
from lanegraph.atomic_files import atomic_write_bytes, atomic_write_text


def test_bytes_and_text_are_written_and_replace_what_was_there(tmp_path):
    path = tmp_path / "out.bin"
    atomic_write_bytes(path, b"\x00first\xff")
    assert path.read_bytes() == b"\x00first\xff"
    atomic_write_bytes(path, b"second")  # shorter than before: nothing of the old content stays
    assert path.read_bytes() == b"second"
    atomic_write_text(tmp_path / "note.txt", "Überholspur → ok\n")
    assert (tmp_path / "note.txt").read_bytes() == "Überholspur → ok\n".encode("utf-8")
    atomic_write_bytes(str(tmp_path / "as_str.bin"), b"")  # str paths, empty content
    assert (tmp_path / "as_str.bin").read_bytes() == b""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["as_str.bin", "note.txt", "out.bin"]


def test_missing_parent_folders_are_created(tmp_path):
    path = tmp_path / "a" / "b" / "c.json"
    atomic_write_text(path, "{}")
    assert path.read_text() == "{}"
    assert os.listdir(path.parent) == ["c.json"]


def test_the_file_gets_the_permissions_open_would_give(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "shared.bin", b"x")
        with open(tmp_path / "plain.bin", "wb") as f:
            f.write(b"x")
    finally:
        os.umask(old)
    mode = (tmp_path / "shared.bin").stat().st_mode & 0o777
    assert mode == (tmp_path / "plain.bin").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600


def test_the_temporary_file_lives_beside_the_destination(tmp_path, monkeypatch):
    """os.replace is only atomic within one file system: the temporary file must be in the same folder."""
    seen = []
    real_replace = os.replace

    def spy(src, dst):
        seen.append((os.path.dirname(os.path.abspath(src)), os.path.abspath(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(atomic_files.os, "replace", spy)
    atomic_write_bytes(tmp_path / "sub" / "x.bin", b"x")
    assert seen == [(str(tmp_path / "sub"), str(tmp_path / "sub" / "x.bin"))]


@pytest.mark.parametrize("error", [OSError("disk full"), KeyboardInterrupt()])
@pytest.mark.parametrize("where", ["fsync", "replace"])
def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path, monkeypatch, error, where):
    path = tmp_path / "predictions.jsonl"
    path.write_bytes(b"old content\n")

    def fail(*args, **kwargs):
        raise error

    monkeypatch.setattr(atomic_files.os, where, fail)
    with pytest.raises(type(error)):
        atomic_write_bytes(path, b"new content that must never be seen half-written\n")
    monkeypatch.undo()
    assert path.read_bytes() == b"old content\n"
    assert os.listdir(tmp_path) == ["predictions.jsonl"]


def test_a_failure_while_writing_the_bytes_leaves_nothing_when_there_was_nothing(tmp_path, monkeypatch):
    real_fdopen = os.fdopen

    class Breaks:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, data):
            self.f.write(data[: len(data) // 2])  # half of it reaches the temporary file, then the write fails
            raise OSError("No space left on device")

    monkeypatch.setattr(atomic_files.os, "fdopen", lambda fd, mode: Breaks(real_fdopen(fd, mode)))
    with pytest.raises(OSError, match="No space"):
        atomic_write_text(tmp_path / "new.txt", "a" * 1000)
    monkeypatch.undo()
    assert os.listdir(tmp_path) == []


def _open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc to count open files")
@pytest.mark.parametrize("where", ["fchmod", "fdopen"])
def test_a_failure_before_the_file_object_exists_closes_the_descriptor(tmp_path, monkeypatch, where):
    before = _open_fds()

    def fail(*args, **kwargs):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(atomic_files.os, where, fail)
    for _ in range(3):
        with pytest.raises(OSError):
            atomic_write_bytes(tmp_path / "x.bin", b"x")
    monkeypatch.undo()
    assert _open_fds() <= before  # nothing leaked
    assert os.listdir(tmp_path) == []


def test_the_rename_is_flushed_to_disk_with_its_folder(tmp_path, monkeypatch):
    import stat

    flushed = []
    real_fsync = os.fsync

    def spy(fd):
        flushed.append(stat.S_ISDIR(os.fstat(fd).st_mode))
        real_fsync(fd)

    monkeypatch.setattr(atomic_files.os, "fsync", spy)
    atomic_write_bytes(tmp_path / "x.bin", b"x")
    assert flushed == [False, True]  # the file's bytes, then the folder holding the rename


def test_a_failure_names_the_destination_not_the_temporary_file(tmp_path, monkeypatch):
    import errno

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic_files.os, "fsync", full)
    with pytest.raises(OSError) as e:
        atomic_write_text(tmp_path / "p.jsonl", "x")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "p.jsonl")
    (tmp_path / "taken").mkdir()
    monkeypatch.undo()
    with pytest.raises(IsADirectoryError) as e:  # os.replace onto a folder
        atomic_write_text(tmp_path / "taken", "x")
    assert e.value.filename == str(tmp_path / "taken") and os.listdir(tmp_path) == ["taken"]


def test_check_can_create_raises_what_writing_would_without_writing(tmp_path):
    from lanegraph.atomic_files import check_can_create

    (tmp_path / "file").write_text("")
    (tmp_path / "folder").mkdir()
    check_can_create(tmp_path / "a" / "b" / "c.json")
    check_can_create(tmp_path / "folder", folder=True)
    check_can_create(tmp_path / "file")  # replaced, as atomic_write_bytes does
    with pytest.raises(NotADirectoryError) as e:
        check_can_create(tmp_path / "file" / "sub" / "c.json")
    assert e.value.filename == str(tmp_path / "file")
    with pytest.raises(NotADirectoryError):
        check_can_create(tmp_path / "file", folder=True)
    with pytest.raises(IsADirectoryError):
        check_can_create(tmp_path / "folder")
    assert sorted(os.listdir(tmp_path)) == ["file", "folder"]
    if os.geteuid() != 0:  # root writes anywhere
        (tmp_path / "folder").chmod(0o500)
        try:
            with pytest.raises(PermissionError):
                check_can_create(tmp_path / "folder" / "x.json")
        finally:
            (tmp_path / "folder").chmod(0o700)


def test_a_staging_folder_goes_if_the_block_fails_and_its_files_move_in_order(tmp_path, monkeypatch):
    from lanegraph.atomic_files import move_into_place, staging_folder

    out = tmp_path / "out"
    (out / ".run.partial" / "junk").mkdir(parents=True)  # what a killed run left
    with pytest.raises(KeyboardInterrupt):
        with staging_folder(out, "run") as staging:
            assert list(staging.iterdir()) == []
            (staging / "a.txt").write_text("a")
            raise KeyboardInterrupt
    assert os.listdir(out) == []
    (out / "pics").mkdir()
    (out / "pics" / "mine.txt").write_text("kept")
    moved = []
    real_replace = os.replace
    monkeypatch.setattr(atomic_files.os, "replace", lambda a, b: (moved.append(os.path.basename(b)), real_replace(a, b)))
    with staging_folder(out, "run") as staging:
        (staging / "pics").mkdir()
        (staging / "pics" / "1.png").write_text("1")
        (staging / "marker.jsonl").write_text("done")
        move_into_place(staging, out, ["pics", "absent", "marker.jsonl"])
    assert moved == ["1.png", "marker.jsonl"]  # the marker last
    assert sorted(os.listdir(out)) == ["marker.jsonl", "pics"] and sorted(os.listdir(out / "pics")) == ["1.png", "mine.txt"]
