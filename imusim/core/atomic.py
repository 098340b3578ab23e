"""Safe outputs: atomic files, temporaries no one can redirect, a lock per output, replace rules.

Every file the testbench writes goes through this module (docs/robustness_outputs.md).

* **Temporaries** are created exclusively (``O_CREAT | O_EXCL | O_NOFOLLOW``, mode 0o600) under an
  unpredictable name ``.NAME.partial-PID-RANDOM`` in the target's folder: a symbolic link planted
  at any name, predicted or not, is never opened through. The writer's process id stays in the
  name so that the files of a killed run can be told from a live run's
  (:func:`remove_stale_partials`). The data goes through the file descriptor; the name is used
  once more, for the rename, after checking it still names the file written.
* **Publishing** is ``os.replace`` of the temporary onto the final name (after ``fsync``), which
  replaces whatever is at that name (a link is replaced, never followed), then an ``fsync`` of the
  folder. Readers see the old file or the new one, never a part.
* **Replacing** (``force``): only a regular file, or a symbolic link to a regular file, is
  replaced (:func:`check_replaceable`); a folder, a device, a FIFO, a socket, a link to any of
  those (``/proc/self/fd/1``) or a dangling link is refused with a :class:`UserError`. Without
  ``force`` anything at the name, even a dangling link, is refused.
* **Locking**: :class:`OutputLock` takes ``fcntl.flock`` on ``.NAME.lock`` in the output folder
  (opened without following links), without waiting: a second writer of the same output is refused
  at once, with a clear error, instead of racing the first. :func:`lock_held` tells, without
  taking it, whether a live writer holds a lock (``verify``).
* **Sets of files** (a dataset, an export, a sweep or report folder): :class:`FileSet`, one
  commit step that publishes every file or, on any failure, leaves the old set whole.
"""

from __future__ import annotations

import errno
import fcntl
import os
import secrets
import stat
from pathlib import Path

from imusim.core.errors import UserError

PARTIAL_TAG = ".partial-"
_CREATE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
_TEMP_ATTEMPTS = 100


def _random_suffix() -> str:
    """The unpredictable part of a temporary's name (12 hex digits, 48 bits)."""
    return secrets.token_hex(6)


def _umask() -> int:
    """The process's umask, read without changing it where Linux allows (/proc), else by setting
    and restoring it."""
    try:
        with open("/proc/self/status", "rb") as fh:
            for line in fh:
                if line.startswith(b"Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def final_mode() -> int:
    """Permissions a published file gets: what ``open(path, "w")`` would have given (0o666 less
    the umask), so atomic writing changes nothing but safety."""
    return 0o666 & ~_umask()


def fsync_dir(folder) -> None:
    """Make renames in ``folder`` durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_replaceable(path, *, force: bool) -> bool:
    """May an output be written at ``path``? Returns True when something is there (to replace).

    Raises
    ------
    UserError
        Something is at ``path`` and ``force`` is not set; or ``force`` is set and it is neither a
        regular file nor a symbolic link to a regular file (the link itself would be replaced,
        its target never written).
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise UserError(f"cannot check: {exc.strerror or exc}", path=path) from None
    if not force:
        raise UserError("exists; use --force to overwrite", path=path)
    if stat.S_ISDIR(st.st_mode):
        raise UserError("is a folder", path=path)
    if stat.S_ISREG(st.st_mode):
        return True
    if stat.S_ISLNK(st.st_mode):
        try:
            target = os.stat(path)
        except OSError:
            raise UserError(
                "is a symbolic link to nothing; not replacing it (remove it first)", path=path
            ) from None
        if stat.S_ISREG(target.st_mode):
            return True
        raise UserError(
            f"is a symbolic link to {_kind(target.st_mode)}; only a regular file "
            "(or a link to one) is replaced by --force",
            path=path,
        )
    raise UserError(
        f"is {_kind(st.st_mode)}; only a regular file (or a link to one) is replaced by --force", path=path
    )


def check_output_folder(folder) -> Path:
    """Refuse a folder that outputs cannot go in, before anything is written: a symbolic link
    loop (``a -> b -> a``), a file where a folder is meant, a dangling link, or another operating
    system error, each named. A missing folder is fine (the writer creates it) if its nearest
    existing ancestor is a folder.

    Raises
    ------
    UserError
        ``folder`` or the ancestor it would be created in is not a usable folder.
    """
    folder = Path(folder)
    p = folder
    while True:
        try:
            st = os.stat(p)
        except (FileNotFoundError, NotADirectoryError):
            if os.path.lexists(p) and os.path.islink(p):
                raise UserError("is a symbolic link to nothing; cannot write in it", path=p) from None
            if p.parent == p:
                return folder
            p = p.parent  # to be created: its ancestor must be a folder
            continue
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                while p.parent != p and _eloop(p.parent):  # name the link that loops
                    p = p.parent
                raise UserError(
                    "is a symbolic link loop (too many levels of symbolic links); remove it or "
                    "write elsewhere",
                    path=p,
                ) from None
            raise UserError(f"cannot write in it: {exc.strerror or exc}", path=p) from None
        if not stat.S_ISDIR(st.st_mode):
            what = "a file" if stat.S_ISREG(st.st_mode) else _kind(st.st_mode)
            raise UserError(f"is {what}, not a folder; cannot write in it", path=p)
        return folder


def _eloop(path: Path) -> bool:
    try:
        os.stat(path)
    except OSError as exc:
        return exc.errno == errno.ELOOP
    return False


def partial_prefix(path) -> str:
    """``.NAME.partial-PID-``: how the temporaries of ``path`` written by this process start."""
    return f".{Path(path).name}{PARTIAL_TAG}{os.getpid()}-"


def create_temp(path, *, suffix: str = "") -> tuple[int, Path]:
    """Create a new, empty temporary for ``path`` in its folder; returns (fd, temporary path).

    ``O_CREAT | O_EXCL | O_NOFOLLOW`` with mode 0o600: nothing that already exists at the chosen
    name (a planted link, a file) is opened; another random name is tried instead.
    """
    path = Path(path)
    for _ in range(_TEMP_ATTEMPTS):
        tmp = path.with_name(f"{partial_prefix(path)}{_random_suffix()}{suffix}")
        try:
            return os.open(tmp, _CREATE_FLAGS, 0o600), tmp
        except FileExistsError:
            continue
        except OSError as exc:
            if exc.errno == errno.ELOOP:  # a link raced in between: try another name
                continue
            raise UserError(f"cannot write: {exc.strerror or exc}", path=path) from exc
    raise UserError(f"cannot create a temporary file ({_TEMP_ATTEMPTS} names taken)", path=path)


def _same_file(fd: int, tmp: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.lstat(tmp)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


class AtomicFile:
    """One output file written through a temporary beside it and published by a rename.

    ``write`` appends bytes; ``commit`` makes the file durable, gives it the usual permissions and
    renames it onto ``path``; ``discard`` removes the temporary. Used as a context manager, the
    temporary goes unless committed.
    """

    def __init__(self, path, *, suffix: str = ""):
        self.path = Path(path)
        self.fd, self.tmp = create_temp(self.path, suffix=suffix)
        st = os.fstat(self.fd)
        self._ident = (st.st_dev, st.st_ino)
        self.bytes = 0
        self._closed = False
        self._committed = False

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        try:
            while view:
                n = os.write(self.fd, view)
                view = view[n:]
                self.bytes += n
        except OSError as exc:  # full disk, file size limit, ...: name the file
            raise UserError(f"cannot write: {exc.strerror or exc}", path=self.path) from exc
        return len(data)

    def sync(self) -> None:
        """Make the written bytes durable now (a full disk that the file system reports only at
        ``fsync`` fails here, before anything is published)."""
        try:
            os.fsync(self.fd)
        except OSError as exc:
            raise UserError(f"cannot write: {exc.strerror or exc}", path=self.path) from exc

    def commit(self, *, replace: bool = True) -> Path:
        """Publish the file at ``path``. ``replace=False``: only if nothing is there, decided
        atomically by the file system (a hard link, which fails if the name exists; where the
        file system has no hard links, a check and a rename)."""
        try:
            os.fsync(self.fd)
            os.fchmod(self.fd, final_mode())
            if not _same_file(self.fd, self.tmp):
                raise UserError(
                    f"the temporary file {self.tmp.name} was replaced while writing; not publishing it",
                    path=self.path,
                )
            os.close(self.fd)
            self._closed = True
            if replace or not _link_no_clobber(self.tmp, self.path):
                os.replace(self.tmp, self.path)
            self._committed = True
        except OSError as exc:
            raise UserError(f"cannot write: {exc.strerror or exc}", path=self.path) from exc
        fsync_dir(self.path.parent)
        return self.path

    def discard(self) -> None:
        """Close and remove the temporary (nothing once committed: the file is published)."""
        if self._committed:
            return
        if not self._closed:
            self._closed = True
            try:
                os.close(self.fd)
            except OSError:
                pass  # e.g. a full disk failing on close: the file goes anyway
        try:
            st = os.lstat(self.tmp)
            if (st.st_dev, st.st_ino) == self._ident:  # still the file we made, not another's
                os.unlink(self.tmp)
        except FileNotFoundError:
            pass

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if not self._committed:
            self.discard()
        return False


def _link_no_clobber(tmp: Path, path: Path) -> bool:
    """Publish ``tmp`` at ``path`` by a hard link and drop the temporary name; False when the file
    system cannot link (then the caller renames, after its own check).

    Raises
    ------
    UserError
        Something appeared at ``path`` (the link fails; nothing is replaced).
    """
    try:
        os.link(tmp, path, follow_symlinks=False)
    except FileExistsError:
        raise UserError("exists (it appeared while writing); use --force to overwrite", path=path) from None
    except OSError as exc:
        if exc.errno in (
            errno.EPERM,
            errno.ENOTSUP,
            errno.EOPNOTSUPP,
            errno.EXDEV,
            errno.EMLINK,
            errno.ENOSYS,
        ):
            check_replaceable(path, force=False)
            return False
        raise
    os.unlink(tmp)
    return True


def write_bytes_atomic(path, data, *, force: bool = False) -> Path:
    """Write ``data`` to ``path`` through an exclusive temporary and a rename in the same folder.

    ``data`` is bytes, or an iterable of bytes blocks written as they come (a large output need
    not sit in memory whole).

    Readers see the old file or the new one, never a part; a run killed mid-way leaves at most a
    ``.NAME.partial-PID-RANDOM`` file (reported by ``verify``). The folder is created if needed.

    Raises
    ------
    UserError
        ``path`` exists and ``force`` is not set; it is not replaceable
        (:func:`check_replaceable`); the write fails (the old file is then untouched).
    """
    path = Path(path)
    check_output_folder(path.parent)
    check_replaceable(path, force=force)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the folder: {exc.strerror or exc}", path=path.parent) from exc
    with AtomicFile(path) as out:
        for block in (data,) if isinstance(data, (bytes, bytearray, memoryview)) else data:
            out.write(block)
        if force:
            check_replaceable(path, force=True)  # something else may have appeared meanwhile
        out.commit(replace=force)
    return path


def remove_stale_partials(folder, names) -> list[Path]:
    """Remove temporaries ``.NAME.partial-PID-*`` of the files ``names`` in ``folder`` whose
    writer process is gone (a run killed mid-way); a live process's files are kept. Returns the
    removed paths."""
    removed = []
    stems = {f".{n}" for n in names}
    for p in Path(folder).glob(f".*{PARTIAL_TAG}*"):
        stem, _, rest = p.name.rpartition(PARTIAL_TAG)
        if stem not in stems:
            continue  # another output whose name starts like this one
        pid = rest.split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            try:
                if not p.is_symlink() and not p.is_dir():
                    p.unlink()
                    removed.append(p)
            except FileNotFoundError:
                pass
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # someone else's process (or not a pid): leave its files alone
    return True


class OutputLock:
    """An exclusive, non-waiting lock on output ``name`` in ``folder`` (``.NAME.lock``).

    ``fcntl.flock`` on a lock file opened with ``O_NOFOLLOW`` (a planted link is refused) and
    checked to be a regular file; the file is removed on release. A lock file removed by its
    holder while another process opened it is detected (inode check) and opened again.

    Raises
    ------
    UserError
        Another process holds the lock ("another run is writing ..."), or the lock file is a
        link or not a regular file.
    """

    def __init__(self, folder, name: str, *, what: str = "output"):
        self.path = Path(folder) / f".{name}.lock"
        self.what = what
        self.fd: int | None = None

    def acquire(self) -> "OutputLock":
        flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
        for _ in range(_TEMP_ATTEMPTS):
            try:
                fd = os.open(self.path, flags, 0o600)
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    raise UserError(
                        "the lock file is a symbolic link; not following it (remove it)", path=self.path
                    ) from None
                raise UserError(
                    f"cannot create the lock file: {exc.strerror or exc}", path=self.path
                ) from None
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                os.close(fd)
                raise UserError("the lock file is not a regular file (remove it)", path=self.path)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise UserError(
                    f"another run is writing {self.what} now (it holds "
                    f"{self.path.name}); wait for it to finish or write elsewhere",
                    path=self.path.parent,
                ) from None
            if _same_file(fd, self.path):
                self.fd = fd
                return self
            os.close(fd)  # its holder removed it while we opened it: take the new one
        raise UserError("cannot take the lock", path=self.path)

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            if _same_file(self.fd, self.path):
                os.unlink(self.path)  # while still holding it: no one else can own this name now
        except OSError:
            pass
        finally:
            os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, exc_type, exc, tb):
        self.release()
        return False


def create_temp_dir(path) -> Path:
    """Create a private folder (mode 0o700, an unpredictable name ``.NAME.partial-PID-RANDOM``)
    beside ``path``, for outputs that a library writes by name (a video encoder, a bag writer):
    no other user can enter it, so nothing in it can be swapped for a link."""
    path = Path(path)
    for _ in range(_TEMP_ATTEMPTS):
        tmp = path.with_name(f"{partial_prefix(path)}{_random_suffix()}")
        try:
            os.mkdir(tmp, 0o700)  # never follows a link; fails if anything is at the name
            return tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise UserError(f"cannot write: {exc.strerror or exc}", path=path) from exc
    raise UserError(f"cannot create a temporary folder ({_TEMP_ATTEMPTS} names taken)", path=path)


def publish_folder(new, path, old) -> Path:
    """Publish the finished folder ``new`` (made in a :func:`create_temp_dir` folder) at
    ``path``: whatever is at ``path`` (checked by the caller) moves to ``old`` (a name inside the
    same private folder, removed with it), then ``new`` is renamed into place; if that rename
    fails or is interrupted, the old folder is moved back, whole. One rename publishes the whole
    folder, so a reader sees the old one or the new one."""
    new, path, old = Path(new), Path(path), Path(old)
    moved = False
    try:
        if os.path.lexists(path):
            os.replace(path, old)
            moved = True
        os.replace(new, path)
    except BaseException:
        if moved and not os.path.lexists(path):
            os.replace(old, path)
        raise
    fsync_dir(path.parent)
    return path


def publish(tmp, path, *, force: bool) -> Path:
    """Rename ``tmp`` (a file made in a :func:`create_temp_dir` folder) onto ``path`` with the
    usual permissions, after :func:`check_replaceable`; fsyncs the file and the folder."""
    tmp, path = Path(tmp), Path(path)
    check_replaceable(path, force=force)
    try:
        fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            os.fsync(fd)
            os.fchmod(fd, final_mode())
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        raise UserError(f"cannot write: {exc.strerror or exc}", path=path) from exc
    fsync_dir(path.parent)
    return path


class FileSet:
    """Several output files published as one: the new set whole, or the old set left whole.

    Files that belong together (a dataset's samples, truth and metadata; an export's IMU and
    ground-truth files; a report and its figures) must never be seen mixed: a new IMU file beside
    the old ground truth scores with exit 0 and means nothing. The commit step:

    1. **stage**: every file is written to its own exclusive temporary in its target folder
       (:meth:`stage`, an :class:`AtomicFile`); nothing final is touched;
    2. **validate** (:meth:`commit`): every temporary is made durable (``fsync``: a full disk
       fails here) and every target checked (:func:`check_replaceable`, under ``force``);
    3. **move the old set aside**: each existing target, and each old file named by
       :meth:`drop`, is renamed to a temporary of its own, in the reverse of the publishing order,
       so the file that ties the old set (its metadata, staged last) goes first and no
       complete-looking old set remains while the new one appears;
    4. **publish** the staged files in the order staged, by a hard link that fails if anything
       appeared at the name (so a racing writer is never overwritten), the tying file last;
    5. only then **remove the old set**.

    A failure (or an interrupt: ``KeyboardInterrupt``, which SIGTERM and SIGHUP raise too) in
    any step removes what this set published and staged and renames the old files back, tying
    file last: the folder is as it was. Only a SIGKILL inside steps 3-5 can leave the old files
    under their ``.NAME.partial-PID-…`` names, which ``verify`` reports.
    """

    def __init__(self, *, force: bool):
        self.force = force
        self._staged: list[AtomicFile] = []
        self._drop: list[Path] = []
        self._aside: list[tuple[Path, Path]] = []  # (final name, where the old file is now)
        self._published: list[tuple[Path, tuple[int, int]]] = []
        self._done = False

    def stage(self, path) -> AtomicFile:
        """A temporary for ``path`` (its folder is created); write it, then :meth:`commit`."""
        path = Path(path)
        check_output_folder(path.parent)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the folder: {exc.strerror or exc}", path=path.parent) from exc
        f = AtomicFile(path)
        self._staged.append(f)
        return f

    def drop(self, path) -> None:
        """Remove the old file at ``path`` with the commit (one of the old set that the new set
        has no file for); it is restored if the commit fails."""
        self._drop.append(Path(path))

    @property
    def paths(self) -> list[Path]:
        """The final names of the staged files, in publishing order."""
        return [f.path for f in self._staged]

    def commit(self) -> list[Path]:
        """Publish every staged file (steps 2-5 above); returns their final names.

        Raises
        ------
        UserError
            A target exists without ``force`` or is not replaceable, a write or rename fails;
            the folder is then as it was before the commit.
        """
        try:
            for f in self._staged:
                f.sync()
                check_replaceable(f.path, force=self.force)
            targets = {f.path for f in self._staged}
            old = [p for p in self._drop if p not in targets and os.path.lexists(p)]
            old += [f.path for f in self._staged if os.path.lexists(f.path)]
            for p in reversed(old):  # the tying file of the old set first
                self._move_aside(p)
            for f in self._staged:
                f.commit(replace=False)
                self._published.append((f.path, f._ident))
        except BaseException:
            self._rollback()
            raise
        self._done = True
        for _, aside in self._aside:
            _unlink_quietly(aside)
        for folder in {p.parent for p, _ in self._aside}:
            fsync_dir(folder)
        return self.paths

    def _move_aside(self, path: Path) -> None:
        # an exclusive temporary of ours is created first and then replaced by the old file:
        # the rename can never land on a name someone else planted
        fd, aside = create_temp(path, suffix=".old")
        os.close(fd)
        try:
            os.replace(path, aside)
        except OSError as exc:
            _unlink_quietly(aside)
            raise UserError(f"cannot replace: {exc.strerror or exc}", path=path) from exc
        self._aside.append((path, aside))

    def _rollback(self) -> None:
        for path, ident in reversed(self._published):
            try:
                st = os.lstat(path)
                if (st.st_dev, st.st_ino) == ident:  # still the file we published
                    os.unlink(path)
            except OSError:
                pass
        self._published.clear()
        for f in self._staged:
            f.discard()
        for path, aside in reversed(self._aside):  # the old tying file comes back last
            try:
                if not os.path.lexists(path):
                    os.replace(aside, path)
            except OSError:
                pass  # left under its temporary name: verify reports it
        self._aside.clear()

    def discard(self) -> None:
        """Remove the staged temporaries (nothing once committed)."""
        if not self._done:
            self._rollback()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.discard()
        return False


def _unlink_quietly(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def lock_held(folder, name: str) -> bool:
    """Does a live process hold :class:`OutputLock` ``.NAME.lock`` in ``folder`` now?

    The lock file is opened read-only without following links and without creating it, and a
    shared lock is tried without waiting: refused means a writer holds it. A missing lock file,
    a link or anything else that is not a lock file means no live writer."""
    path = Path(folder) / f".{name}.lock"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return False
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def partial_writer_pid(partial) -> int | None:
    """The process id in a temporary's name ``.NAME.partial-PID-RANDOM`` (None if none)."""
    _, tag, rest = Path(partial).name.rpartition(PARTIAL_TAG)
    pid = rest.split("-", 1)[0]
    return int(pid) if tag and pid.isdigit() else None


def partial_target(partial) -> str:
    """The final name ``NAME`` a temporary ``.NAME.partial-PID-RANDOM`` is written for."""
    stem = Path(partial).name.rpartition(PARTIAL_TAG)[0]
    return stem[1:] if stem.startswith(".") else stem


def writer_alive(pid: int | None) -> bool:
    """Is the process ``pid`` (a temporary's writer) still running? (True for another user's:
    it cannot be asked, so its files are left alone.)"""
    return pid is not None and _pid_alive(pid)
