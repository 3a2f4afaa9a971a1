"""pamarm._files: bounded reading of a user's file, output folders that change as a whole, the
folder lock, and the clean-up of what killed runs leave."""

import hashlib
import os
import subprocess
import sys
import textwrap

import pytest

from pamarm import _files as F
from pamarm.params import PamarmError


class Refused(PamarmError, ValueError):
    pass


def _read(path, limit=1000, **kw):
    return F.read_text_file(path, f"--x {path.name}", "test file", Refused, limit=limit, **kw)


# --- reading ------------------------------------------------------------------------------------


def test_regular_files_are_read_and_everything_else_is_refused_before_opening(tmp_path):
    ok = tmp_path / "ok.txt"
    ok.write_text("hello\n")
    assert _read(ok) == "hello\n"
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)  # no writer: opening it for reading would block forever
    with pytest.raises(Refused, match=r"--x pipe: is a FIFO \(named pipe\), not a regular file; expected a test file"):
        _read(fifo)
    with pytest.raises(Refused, match="is a character device"):
        F.read_text_file("/dev/zero", "--x /dev/zero", "test file", Refused)
    with pytest.raises(Refused, match="is a directory, expected a test file"):
        _read(tmp_path)
    with pytest.raises(Refused, match="no such file"):
        _read(tmp_path / "missing")


def test_the_size_limit_is_checked_before_reading_and_names_how_to_raise_it(tmp_path):
    big = tmp_path / "big.csv"
    with open(big, "wb") as fh:  # sparse: 3 GiB of size, nothing on disk
        fh.truncate(3 * 2**30)
    with pytest.raises(Refused, match=r"is 3 GiB, more than the limit of 1000 bytes for a test file \(--max raises it\)"):
        _read(big, limit_hint="--max raises it")
    exact = tmp_path / "exact.txt"
    exact.write_bytes(b"x" * 1000)
    assert len(_read(exact)) == 1000
    exact.write_bytes(b"x" * 1001)
    with pytest.raises(Refused, match="more than the limit"):
        _read(exact)


def test_a_byte_order_mark_is_dropped_where_asked_and_binary_is_refused(tmp_path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbfa = 1\n")
    assert _read(p, encoding="utf-8-sig") == "a = 1\n"
    assert _read(p).startswith("\ufeff")
    p.write_bytes(b"a\x00b")
    with pytest.raises(Refused, match="NUL"):
        _read(p)
    p.write_bytes(b"\xff\xfe")
    with pytest.raises(Refused, match="not valid UTF-8 at byte 0"):
        _read(p)


# --- one file -----------------------------------------------------------------------------------


def test_stale_temporaries_of_dead_processes_are_removed_and_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".x.png.{dead_pid}-abcd.tmp"
    live = tmp_path / f".x.png.{os.getpid()}-efgh.tmp"
    legacy = tmp_path / ".x.png.k3j2h1g0.tmp"  # older pamarm: no PID, removed only under a lock
    other = tmp_path / f".y.png.{dead_pid}-abcd.tmp"
    for p in (stale, live, legacy, other):
        p.write_text("partial")
    assert F.remove_stale_temporaries(tmp_path, ["x.png"]) == [stale]
    assert live.exists() and legacy.exists() and other.exists()
    assert sorted(F.remove_stale_temporaries(tmp_path, ["x.png"], any_owner=True)) == sorted([live, legacy])
    assert other.exists()


# --- folders ------------------------------------------------------------------------------------


def _sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _visible(folder):
    return {p.name: p.read_text() for p in folder.iterdir() if not p.name.startswith(".")}


def _hidden(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _write(folder, files, **kw):
    with F.OutputFolder(folder, ["a.txt", "b.txt", "c.txt"], overwrite=True, **kw) as out:
        for name, text in files.items():
            out.file(name).write_text(text)


def test_a_new_set_replaces_the_old_one_whole_and_leaves_other_files(tmp_path):
    folder = tmp_path / "out"
    _write(folder, {"a.txt": "1a", "b.txt": "1b", "c.txt": "1c"}, command=["first"])
    (folder / "notes.txt").write_text("the user's")
    first = F.verify_folder(folder)
    assert first["command"] == ["first"] and first["files"]["a.txt"]["sha256"] == _sha(folder / "a.txt")
    _write(folder, {"a.txt": "2a", "b.txt": "2b"})  # c.txt is not part of the new set: it must go
    assert _visible(folder) == {"a.txt": "2a", "b.txt": "2b", "notes.txt": "the user's"}
    second = F.verify_folder(folder)
    assert second["run"] != first["run"] and sorted(second["files"]) == ["a.txt", "b.txt"]
    assert _hidden(folder) == [F.MANIFEST]


def test_a_failure_before_the_commit_leaves_the_old_set_and_no_staging(tmp_path):
    folder = tmp_path / "out"
    _write(folder, {"a.txt": "1a", "b.txt": "1b"})
    before = _visible(folder)
    with pytest.raises(RuntimeError):
        with F.OutputFolder(folder, ["a.txt", "b.txt"], overwrite=True) as out:
            out.file("a.txt").write_text("2a")
            raise RuntimeError("the study failed half-way")
    assert _visible(folder) == before and _hidden(folder) == [F.MANIFEST]
    with pytest.raises(F.OutputError, match=r"cannot be written \(No space left on device\); the folder keeps its previous files"):
        with F.OutputFolder(folder, ["a.txt"], overwrite=True) as out:
            raise OSError(28, "No space left on device")
    assert _visible(folder) == before


def test_an_earlier_set_or_file_is_replaced_only_with_overwrite(tmp_path):
    folder = tmp_path / "out"
    _write(folder, {"a.txt": "1a"}, command=["pamarm", "first"])
    with pytest.raises(F.OutputError, match=r"holds the output of an earlier run \(pamarm first\); pass --overwrite"):
        F.OutputFolder(folder, ["a.txt", "b.txt"]).open()
    loose = tmp_path / "loose"
    loose.mkdir()
    (loose / "b.txt").write_text("the user's")
    (loose / "notes.txt").write_text("kept")
    with pytest.raises(F.OutputError, match="b.txt exists there; pass overwrite=True"):
        F.OutputFolder(loose, ["a.txt", "b.txt"], overwrite_label="overwrite=True").open()
    with F.OutputFolder(loose, ["a.txt"]) as out:  # only other files there: nothing is replaced
        out.file("a.txt").write_text("new")
    assert _visible(loose) == {"a.txt": "new", "b.txt": "the user's", "notes.txt": "kept"}
    assert _visible(folder) == {"a.txt": "1a"}


def test_adding_to_a_set_keeps_its_run_and_a_new_set_removes_the_addition(tmp_path):
    folder = tmp_path / "out"
    with F.OutputFolder(folder, ["a.txt"], stale=["panel.txt"]) as out:
        out.file("a.txt").write_text("1")
    run = F.read_manifest(folder)["run"]
    with F.OutputFolder(folder, ["panel.txt"], add=True) as out:
        out.file("panel.txt").write_text("drawn from run 1")
    m = F.verify_folder(folder)
    assert m["run"] == run and sorted(m["files"]) == ["a.txt", "panel.txt"]
    with F.OutputFolder(folder, ["a.txt"], stale=["panel.txt"], overwrite=True) as out:
        out.file("a.txt").write_text("2")
    assert _visible(folder) == {"a.txt": "2"}  # the old panel would describe the old run


def test_a_second_writer_is_told_which_process_holds_the_folder(tmp_path):
    folder = tmp_path / "out"
    with F.OutputFolder(folder, ["a.txt"]):
        with pytest.raises(F.FolderBusyError) as exc:
            F.OutputFolder(folder, ["a.txt"]).open()
    msg = str(exc.value)
    assert f"in use by process {os.getpid()} (" in msg and "\n" not in msg, msg  # its pid and command line
    with F.OutputFolder(folder, ["a.txt"], overwrite=True) as out:  # released: free again
        out.file("a.txt").write_text("x")


_KILLED_WRITER = textwrap.dedent("""
    import os, sys
    from pathlib import Path
    from pamarm import _files as F
    folder, stop_at = Path(sys.argv[1]), sys.argv[2]
    real_replace, real_rename = os.replace, os.rename
    moved = []
    def replace(a, b):
        if F.COMMIT in str(a):
            moved.append(a)
            if stop_at == "commit" and len(moved) == 2:
                os._exit(9)  # as kill -9: no clean-up of any kind
        return real_replace(a, b)
    os.replace = replace
    with F.OutputFolder(folder, ["a.txt", "b.txt", "c.txt"], overwrite=True) as out:
        for name in ("a.txt", "b.txt", "c.txt"):
            out.file(name).write_text("2" + name[0])
            if stop_at == "writing" and name == "b.txt":
                os._exit(9)
""")


@pytest.mark.parametrize("stop_at", ["writing", "commit"])
def test_a_process_killed_while_writing_or_committing_leaves_one_set(tmp_path, stop_at):
    folder = tmp_path / "out"
    _write(folder, {"a.txt": "1a", "b.txt": "1b", "c.txt": "1c"})
    old = _visible(folder)
    r = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(folder), stop_at], capture_output=True, text=True)
    assert r.returncode == 9, r.stderr
    new = {"a.txt": "2a", "b.txt": "2b", "c.txt": "2c"}
    if stop_at == "writing":  # before the commit point: the old set, and a stale staging folder
        assert _visible(folder) == old
        assert F.verify_folder(folder)["files"].keys() == old.keys()
        assert any(n.startswith(F.STAGING_PREFIX) for n in _hidden(folder))
    else:  # after it: the commit folder says so, and any pamarm command on the folder completes it
        assert (folder / F.COMMIT).is_dir()
        with pytest.raises(F.OutputError, match="unfinished commit"):
            F.verify_folder(folder)
        with F.settled_folder(folder, "test"):
            pass
        assert _visible(folder) == new and F.verify_folder(folder)
    _write(folder, {"a.txt": "3a"})  # the next writer removes whatever the killed one left
    assert _hidden(folder) == [F.MANIFEST] and _visible(folder) == {"a.txt": "3a"}


def test_a_stale_temporary_of_an_older_run_is_removed_by_the_next_writer(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".a.txt.Xk2j4h5g.tmp").write_text("left by a killed pamarm without staging")
    (folder / ".b.txt.99999999-x.tmp").write_text("left by a killed run")
    _write(folder, {"a.txt": "1"})
    assert _hidden(folder) == [F.MANIFEST]


def test_names_in_the_way_are_refused_before_anything_is_written(tmp_path):
    folder = tmp_path / "out"
    (folder / "b.txt").mkdir(parents=True)
    with pytest.raises(F.OutputError, match="b.txt exists there and is not a file"):
        F.OutputFolder(folder, ["a.txt", "b.txt"]).open()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(F.OutputError, match="cannot create the directory|exists and is not a directory"):
        F.OutputFolder(blocker / "sub", ["a.txt"]).open()
    assert F.read_manifest(tmp_path) is None
