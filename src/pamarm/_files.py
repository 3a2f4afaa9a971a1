"""Files at the boundary, the one way pamarm reads a user's file and writes its output.

* :func:`read_text_file` / :func:`read_user_bytes`: a file a user names is checked to be a regular
  file (a FIFO, a device, a socket or a directory is refused in one line, before it is opened, so
  that nothing blocks) and is read only up to a stated size limit.
* :func:`atomic_output`: one file, written to a temporary name beside it and renamed over it.
* :class:`OutputFolder`: a folder of files that changes as a whole. The files are written into a
  staging folder inside the target; when all are written, the staging folder is renamed to
  ``.pamarm-commit`` (the commit point) and its files are moved over the target's. A run that is
  killed, fails or fills the disk before the commit point leaves the old set untouched; one killed
  after it leaves a commit folder that the next pamarm command on the folder completes before it
  does anything else. A manifest (``.pamarm-manifest.json``) names the run, and the size and
  SHA-256 of each file of the set, so the previous set's files are replaced or removed as a
  whole and a folder can be checked (:func:`verify_folder`).
* :class:`FolderLock`: an exclusive lock on a folder (``flock`` on the folder itself, so no lock
  file is left behind by a killed process); a second writer is told in one line which process
  holds it.

Stale temporaries of killed runs (``.NAME.PID-XXXX.tmp``, staging folders) are removed by the next
run that writes there.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import glob
import hashlib
import json
import os
import shutil
import stat
import tempfile
import uuid
from pathlib import Path

from pamarm._text import printable, size_text
from pamarm.errors import PamarmError

try:
    import fcntl
except ImportError:  # not POSIX: folders are not locked
    fcntl = None


class OutputError(PamarmError, OSError):
    """An output directory or file cannot be written."""


class FolderBusyError(OutputError):
    """Another process holds the lock on an output folder."""


# --- limits -------------------------------------------------------------------------------------

#: A rig file is a few kilobytes; 4 MiB leaves room for long measured brake maps.
RIG_FILE_LIMIT = 4 * 2**20
#: Other small text files a user names: scenario sets, a result folder's metrics.json.
TEXT_FILE_LIMIT = 4 * 2**20
#: A measured-run CSV: about 15 minutes at 1 kHz with every column of ``timeseries.csv``
#: (an hour of the runtime's 15-column log). Settable with ``--max-input-mb``.
CSV_FILE_LIMIT = 256 * 2**20

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a directory"))


def _what(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def read_user_bytes(path: str | Path, label: str, kind: str, error: type[Exception], *, limit: int,
                    limit_hint: str | None = None) -> bytes:
    """The bytes of a user's file, or ``error`` with one line naming ``label`` (e.g. ``--rig FILE``)
    and what is wrong: missing, not a regular file (checked before opening, so a FIFO without a
    writer cannot block), unreadable, or larger than ``limit`` bytes (``limit_hint`` says how to
    raise it)."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(f"{label}: no such file") from None
    except OSError as exc:
        raise error(f"{label}: cannot be read ({exc.strerror or exc})") from None
    _check_regular(st, label, kind, error, limit, limit_hint)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise error(f"{label}: cannot be read ({exc.strerror or exc})") from None
    try:
        _check_regular(os.fstat(fd), label, kind, error, limit, limit_hint)  # swapped since the stat?
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise error(f"{label}: cannot be read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if size > limit:  # grew while being read, or a file whose size the system does not report
        raise error(_too_large(label, kind, None, limit, limit_hint))
    return b"".join(chunks)


def _check_regular(st, label, kind, error, limit, limit_hint) -> None:
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{label}: is a directory, expected a {kind}")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{label}: is {_what(st.st_mode)}, not a regular file; expected a {kind}")
    if st.st_size > limit:
        raise error(_too_large(label, kind, st.st_size, limit, limit_hint))


def _too_large(label, kind, size, limit, limit_hint) -> str:
    what = f"is {size_text(size)}, more than" if size is not None else "is larger than"
    return f"{label}: {what} the limit of {size_text(limit)} for a {kind}" + (f" ({limit_hint})" if limit_hint else "")


def read_text_file(path: str | Path, label: str, kind: str, error: type[Exception], encoding: str = "utf-8", *,
                   limit: int = TEXT_FILE_LIMIT, limit_hint: str | None = None) -> str:
    """The text of a user's file (see :func:`read_user_bytes`), or ``error`` with one line: not
    UTF-8 text, or binary (NUL bytes). ``encoding="utf-8-sig"`` drops a leading byte-order mark."""
    raw = read_user_bytes(path, label, kind, error, limit=limit, limit_hint=limit_hint)
    try:
        text = raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(f"{label}: not a text file (not valid UTF-8 at byte {exc.start})") from None
    if "\x00" in text:
        raise error(f"{label}: not a text file (contains NUL bytes)")
    return text


# --- one file -----------------------------------------------------------------------------------

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_output(path: str | Path):
    """Write a file atomically: yields a temporary path in the same folder; when the block ends
    without an exception the file is flushed to disk and renamed over ``path``, otherwise it is
    removed. A crash therefore leaves either the old file or the new one, never half of one; a
    killed process leaves its temporary (``.NAME.PID-XXXX.tmp``), which
    :func:`remove_stale_temporaries` recognises by the dead PID."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual permissions
        os.close(fd)
        yield Path(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and not isinstance(exc, PamarmError):  # a user's path: one clear line
            raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
        raise


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(folder: Path, names, *, any_owner: bool = False) -> list[Path]:
    """Remove the temporaries :func:`atomic_output` left for ``names`` in ``folder`` when its
    process was killed: those whose PID is no longer alive, or (``any_owner``, for a caller that
    holds the folder's lock) all of them, including those of older pamarm versions without a PID."""
    removed = []
    for name in names:
        for p in Path(folder).glob(f".{glob.escape(name)}.*.tmp"):
            middle = p.name[len(name) + 2:-4]
            head = middle.split("-", 1)[0]
            stale = any_owner or ("-" in middle and head.isdigit() and not _pid_alive(int(head)))
            if stale and p.is_file():
                with contextlib.suppress(OSError):
                    p.unlink()
                    removed.append(p)
    return removed


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


# --- locks --------------------------------------------------------------------------------------


def lock_holder(path: Path) -> str:
    """Who holds the ``flock`` on ``path``: "process 1234 (pamarm sweep ...)" where the system
    says (Linux: /proc/locks), else "another process"."""
    try:
        st = os.stat(path)
        want = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        with open("/proc/locks", encoding="ascii", errors="replace") as fh:
            for line in fh:
                parts = line.split()
                if len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == want:
                    pid = int(parts[4])
                    try:
                        with open(f"/proc/{pid}/cmdline", "rb") as c:
                            cmd = c.read(4096).replace(b"\x00", b" ").decode("utf-8", "replace").strip()
                    except OSError:
                        cmd = ""
                    return f"process {pid}" + (f" ({printable(cmd, 160)})" if cmd else "")
    except (OSError, ValueError):
        pass
    return "another process"


class FolderLock:
    """An exclusive, non-blocking ``flock`` on a folder (held open as a file descriptor; the
    system releases it when the process ends, however it ends, so there is no stale lock)."""

    def __init__(self, path: str | Path, label: str, *, create: bool = False):
        self.path = Path(path)
        self.label = label
        self.create = create  # make the folder if it is missing (again)
        self.fd: int | None = None

    def acquire(self) -> "FolderLock":
        if fcntl is None:
            return self
        for _ in range(3):  # the folder may be removed and made again by its last holder meanwhile
            try:
                if self.create:
                    self.path.mkdir(exist_ok=True)
                fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
            except OSError as exc:
                raise OutputError(f"{self.label}: cannot be opened ({exc.strerror or exc})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    self.fd = fd  # a file system without flock (some network ones): go on unlocked
                    return self
                holder = lock_holder(self.path)
                os.close(fd)
                raise FolderBusyError(f"{self.label}: in use by {holder}, which is writing there; wait for it to "
                                      f"finish or stop it") from None
            try:
                now, locked = os.stat(self.path), os.fstat(fd)
                same = (now.st_dev, now.st_ino) == (locked.st_dev, locked.st_ino)
            except OSError:
                same = False
            if same:
                self.fd = fd
                return self
            os.close(fd)
        raise OutputError(f"{self.label}: the folder keeps being removed and made again; is another process using it?")

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the last descriptor releases the lock
            self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


# --- a folder that changes as a whole -----------------------------------------------------------

MANIFEST = ".pamarm-manifest.json"
COMMIT = ".pamarm-commit"
STAGING_PREFIX = ".pamarm-staging-"
MANIFEST_FORMAT = "pamarm-output/1"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(folder: str | Path) -> dict | None:
    """The manifest of a pamarm output folder, or None (no manifest, or not one of ours)."""
    p = Path(folder) / MANIFEST
    try:
        if not p.is_file() or p.stat().st_size > TEXT_FILE_LIMIT:
            return None
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT or not isinstance(data.get("files"), dict):
        return None
    return data


def _roll_forward(folder: Path) -> bool:
    """Complete a commit that a killed process left (idempotent); True if there was one."""
    commit = folder / COMMIT
    if not commit.is_dir():
        return False
    manifest = read_manifest(commit)
    if manifest is None:  # its manifest was moved already: only the empty commit folder is left
        shutil.rmtree(commit, ignore_errors=True)
        return True
    new = manifest["files"]
    for name in manifest.get("remove", []):
        target = folder / name
        if name not in new and target.is_file():
            with contextlib.suppress(FileNotFoundError):
                target.unlink()
    for name in new:
        if (commit / name).is_file():
            os.replace(commit / name, folder / name)
    os.replace(commit / MANIFEST, folder / MANIFEST)  # last: a reader that sees it sees the whole set
    shutil.rmtree(commit, ignore_errors=True)
    _fsync_dir(folder)
    return True


def recover_folder(folder: str | Path, names=()) -> None:
    """Finish an interrupted commit and remove stale staging folders and temporaries of ``names``
    and of the current set. Call with the folder's lock held."""
    folder = Path(folder)
    _roll_forward(folder)
    for p in folder.glob(f"{STAGING_PREFIX}*"):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
    current = read_manifest(folder)
    known = set(names) | {MANIFEST} | set(current["files"] if current else ())
    remove_stale_temporaries(folder, sorted(known), any_owner=True)


def verify_folder(folder: str | Path) -> dict:
    """Check that ``folder`` holds exactly the set its manifest names (every file present with its
    size and SHA-256) and no unfinished commit or staging; returns the manifest, or raises
    :class:`OutputError` saying what is wrong."""
    folder = Path(folder)
    if (folder / COMMIT).exists():
        raise OutputError(f"{folder}: holds an unfinished commit ({COMMIT}); any pamarm command writing there completes it")
    manifest = read_manifest(folder)
    if manifest is None:
        raise OutputError(f"{folder}: no pamarm manifest ({MANIFEST})")
    for name, info in manifest["files"].items():
        p = folder / name
        if not p.is_file():
            raise OutputError(f"{folder}: {name} of run {manifest['run']} is missing")
        if p.stat().st_size != info["bytes"] or _sha256(p) != info["sha256"]:
            raise OutputError(f"{folder}: {name} is not the file of run {manifest['run']}")
    return manifest


def check_names_writable(folder: Path, names, label: str) -> None:
    for name in names:
        target = folder / name
        if target.exists() and not target.is_file():
            raise OutputError(f"{label}: {name} exists there and is not a file; remove it or choose another folder")


def check_no_output(folder: Path, names, label: str, overwrite_label: str = "--overwrite", *,
                    set_counts: bool = True) -> None:
    """Refuse to replace an earlier output without ``--overwrite``: a set of pamarm files (its
    manifest) or any of ``names`` already in ``folder``. Other files are never touched anyway."""
    existing = [n for n in names if (folder / n).exists()]
    manifest = read_manifest(folder) if set_counts else None
    if manifest is not None and manifest.get("files"):
        command = manifest.get("command")
        by = f" ({printable(' '.join(command), 80)})" if isinstance(command, list) and command else ""
        raise OutputError(f"{label}: holds the output of an earlier run{by}; pass {overwrite_label} to replace it, "
                          f"or choose another folder")
    if existing:
        raise OutputError(f"{label}: {existing[0]} exists there; pass {overwrite_label} to replace it, or choose "
                          f"another folder")


class OutputFolder:
    """Write a set of files into ``path`` as a whole (see the module docstring).

    ``files``: the names this run may write (write them into :meth:`file`); the new set is the
    ones written. The previous set (from the manifest), and any of ``files`` and ``stale`` that is
    left from an older run, is replaced or removed at the commit. With ``add=True`` the written
    files join the current set instead (``pamarm plot`` adding ``panels.png``). The folder is
    locked from entry to exit; use it as a context manager::

        with OutputFolder("run", ["a.csv", "b.json"], command=argv) as out:
            out.file("a.csv").write_text(...)
    """

    def __init__(self, path: str | Path, files, *, label: str | None = None, command: list[str] | None = None,
                 add: bool = False, stale=(), overwrite: bool = False, overwrite_label: str = "--overwrite"):
        self.path = Path(path)
        self.files = tuple(files)
        self.label = label or f"--out {printable(str(self.path), 200)}"
        self.command = command
        self.add = add
        self.stale = tuple(stale)
        self.overwrite = overwrite
        self.overwrite_label = overwrite_label
        self.stage: Path | None = None
        self._lock: FolderLock | None = None

    def open(self) -> "OutputFolder":
        p = self.path
        try:
            p.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise OutputError(f"{self.label}: exists and is not a directory") from None
        except OSError as exc:
            raise OutputError(f"{self.label}: cannot create the directory ({exc.strerror})") from None
        if not os.access(p, os.W_OK):
            raise OutputError(f"{self.label}: the directory is not writable")
        check_names_writable(p, self.files, self.label)
        self._lock = FolderLock(p, self.label).acquire()
        try:
            recover_folder(p, self.files + self.stale)
            if not self.overwrite:
                check_no_output(p, self.files if self.add else self.files + self.stale, self.label,
                                self.overwrite_label, set_counts=not self.add)
            self.stage = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", dir=p))
        except BaseException as exc:
            self._lock.release()
            if isinstance(exc, OSError) and not isinstance(exc, PamarmError):
                raise OutputError(f"{self.label}: cannot be written ({exc.strerror or exc})") from None
            raise
        return self

    def file(self, name: str) -> Path:
        """Where to write ``name`` of the set (inside the staging folder)."""
        if name not in self.files:
            raise ValueError(f"{name} is not one of the files of this output: {', '.join(self.files)}")
        return self.stage / name

    def __enter__(self) -> "OutputFolder":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self.commit()
            else:
                self.discard()
        finally:
            if self._lock is not None:
                self._lock.release()
        if isinstance(exc, OSError) and not isinstance(exc, PamarmError):  # a full disk, say: one clear line
            raise OutputError(f"{self.label}: cannot be written ({exc.strerror or exc}); the folder keeps its "
                              f"previous files") from None

    def discard(self) -> None:
        if self.stage is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
            self.stage = None

    def commit(self) -> dict:
        """Move the staged files over the target's; returns the new manifest."""
        try:
            return self._commit()
        except OSError as exc:
            self.discard()
            if isinstance(exc, PamarmError):
                raise
            raise OutputError(f"{self.label}: cannot be written ({exc.strerror or exc})") from None

    def _commit(self) -> dict:
        folder, stage = self.path, self.stage
        written = [n for n in self.files if (stage / n).is_file()]
        old = read_manifest(folder)
        files = {}
        for name in written:
            p = stage / name
            with open(p, "rb") as fh:
                os.fsync(fh.fileno())
            files[name] = {"bytes": p.stat().st_size, "sha256": _sha256(p)}
        if self.add and old is not None:
            run = old["run"]
            kept = {n: i for n, i in old["files"].items() if n not in files and (folder / n).is_file()}
            files = {**kept, **files}
            remove = []
        else:
            run = uuid.uuid4().hex
            previous = set(old["files"]) if old else set()
            remove = sorted(n for n in previous | set(self.files) | set(self.stale)
                            if n not in files and (folder / n).is_file())
        manifest = {
            "format": MANIFEST_FORMAT,
            "run": run,
            "command": self.command,
            "written_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "files": files,
            "remove": remove,
        }
        with open(stage / MANIFEST, "w", encoding="utf-8") as fh:
            json.dump(manifest, fh, indent=2)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(stage / MANIFEST, 0o666 & ~_UMASK)
        _fsync_dir(stage)
        os.rename(stage, folder / COMMIT)  # the commit point
        self.stage = None
        _fsync_dir(folder)
        _roll_forward(folder)
        return manifest


@contextlib.contextmanager
def settled_folder(path: str | Path, label: str):
    """Read a pamarm output folder: wait for no writer (refuse if one holds it) and complete an
    interrupted commit first, so that what is read is one set."""
    folder = Path(path)
    if fcntl is None:
        yield folder
        return
    lock = FolderLock(folder, label).acquire()
    try:
        if (folder / COMMIT).exists():
            try:
                _roll_forward(folder)
            except OSError as exc:
                raise OutputError(f"{label}: holds an unfinished write that cannot be completed "
                                  f"({exc.strerror or exc})") from None
        yield folder
    finally:
        lock.release()


def check_free_space(folder: str | Path, needed: int, label: str) -> None:
    """Refuse, before any work, an output that cannot fit on the folder's file system."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if needed > free:
        raise OutputError(f"{label}: the output needs about {size_text(needed)}, and only {size_text(free)} is free "
                          f"there")
