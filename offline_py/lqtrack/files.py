"""The one place that opens a user's input files and writes the outputs.

Inputs (:func:`read_input`, :func:`check_input`): a regular file, opened non-blocking so that a
FIFO never hangs, and bounded in size, so that ``/dev/zero`` or a multi-GB file is refused at
once instead of read.

Outputs (:class:`OutputSet`): a command names every output first; each is checked (a
file-system-safe name, not a directory, FIFO, socket or device, not the same file as one of the
command's inputs), then written under a temporary name beside it (``.lqt-XXXXXXXX.tmp``: short,
so that a 255-byte final name still works), fsynced, and renamed onto its final name only when
every output of the set is written. An exception, Ctrl-C or SIGTERM (which the CLI turns into
an exception) removes the temporaries, so a refusal or a kill never leaves a partial output,
nor a hidden temporary file.
"""

from __future__ import annotations

import contextvars
import errno
import os
import signal
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from lqtrack.errors import InputError, OutputError

# Size bounds of the inputs, bytes (a bound is far above any real file of its kind).
MAX_JOB_BYTES = 16 << 20
MAX_CSV_BYTES = 1 << 30
MAX_LOG_BYTES = 1 << 33
MAX_SIDE_BYTES = 1 << 20
# (table files are opened by the compiled reader, which bounds them itself)

NAME_MAX = 255  # bytes in one file name (Linux, macOS)
TEMP_PREFIX, TEMP_SUFFIX = ".lqt-", ".tmp"

PathLike = str | os.PathLike[str]

class WriteError(OutputError, OSError):
    """Writing an output failed (a full disk, an I/O error): exit 4, and still an OSError for
    callers of the library that catch those."""


# errno of an output path that is wrong as given (bad input, exit 2); any other error while
# writing is an I/O error (exit 4).
_BAD_PATH = {errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.ENAMETOOLONG, errno.ELOOP}


def kind_of(mode: int) -> str | None:
    """What a file that is not regular is ("a directory", "a FIFO", ...); None if regular."""
    if stat.S_ISREG(mode):
        return None
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


# ---- inputs ---------------------------------------------------------------------------------

def _open_input(path: PathLike, what: str, max_bytes: int) -> tuple[int, int]:
    """fd (O_NONBLOCK) and size of a regular input file of at most max_bytes."""
    p = os.fspath(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise InputError(f"{p}: cannot read {what}: {exc.strerror or exc}") from None
    _check_regular(p, what, st, max_bytes)
    try:  # O_NONBLOCK: a FIFO swapped in after the stat must not block the open
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY)
    except OSError as exc:
        raise InputError(f"{p}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        _check_regular(p, what, st, max_bytes)
    except BaseException:
        os.close(fd)
        raise
    return fd, st.st_size


def _check_regular(p: str, what: str, st: os.stat_result, max_bytes: int) -> None:
    kind = kind_of(st.st_mode)
    if kind is not None:
        raise InputError(f"{p}: {what} is {kind}, expected a regular file")
    if st.st_size > max_bytes:
        raise InputError(f"{p}: {what} has {st.st_size} bytes, expected at most {max_bytes} "
                         "bytes")


def check_input(path: PathLike, what: str, max_bytes: int) -> int:
    """Refuse (InputError, one line) an input that is missing, not a regular file or over
    max_bytes, without reading it; returns its size."""
    fd, size = _open_input(path, what, max_bytes)
    os.close(fd)
    return size


def read_input(path: PathLike, what: str, max_bytes: int) -> bytearray:
    """The bytes of a regular input file of at most max_bytes, read into one buffer; reads at
    most max_bytes + 1 bytes (a file that grows past its bound after the check is refused)."""
    p = os.fspath(path)
    fd, size = _open_input(p, what, max_bytes)
    buf = bytearray(min(size, max_bytes) + 1)
    view, total = memoryview(buf), 0
    try:
        with os.fdopen(fd, "rb", buffering=0, closefd=True) as f:
            while total <= max_bytes:
                if total == len(buf):  # grew since the fstat
                    view.release()
                    buf.extend(bytes(min(len(buf), max_bytes + 1 - total)))
                    view = memoryview(buf)
                n = f.readinto(view[total:])
                if not n:
                    break
                total += n
    except OSError as exc:
        raise InputError(f"{p}: cannot read {what}: {exc.strerror or exc}") from None
    finally:
        view.release()
    if total > max_bytes:
        raise InputError(f"{p}: {what} has more than {max_bytes} bytes, expected at most "
                         f"{max_bytes} bytes")
    del buf[total:]
    return buf


# ---- names ----------------------------------------------------------------------------------

def check_name(name: str, where: str, longest_suffix: str = "") -> None:
    """A name that becomes part of a file name (a job's or a run's): no '/', NUL or other
    control or non-printable character, and `name + longest_suffix` within NAME_MAX bytes.
    `where` names the file and key in the message ("job.toml: job.name")."""
    if not name:
        raise InputError(f"{where}: empty name, expected letters, digits, '_', '-', '.'")
    for ch in name:
        if ch == "/" or not ch.isprintable() or ch.isspace():
            raise InputError(f"{where}: {name!r} holds {_char(ch)}, not allowed in a file "
                             "name; expected letters, digits, '_', '-', '.'")
    if name in (".", ".."):
        raise InputError(f"{where}: {name!r} is not a file name")
    size = len((name + longest_suffix).encode("utf-8", "surrogatepass"))
    if size > NAME_MAX:
        raise InputError(f"{where}: {name[:24]!r}... ({len(name)} characters) makes a file "
                         f"name of {size} bytes with {longest_suffix!r}, expected at most "
                         f"{NAME_MAX}: shorten the name")


def _char(ch: str) -> str:
    return "'/'" if ch == "/" else f"the character U+{ord(ch):04X}"


# ---- outputs --------------------------------------------------------------------------------

def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _same_file(a: str, b: str) -> bool:
    if os.path.abspath(a) == os.path.abspath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


_current: contextvars.ContextVar[OutputSet | None] = contextvars.ContextVar(
    "lqtrack_output_set", default=None)


class OutputSet:
    """Every output of one command, written all or nothing.

    ``add`` checks a path before any work is done; ``write_bytes``/``write_text``/``write_with``
    write it under a temporary name; ``commit`` checks every path again and renames each
    temporary onto its name; ``abort`` removes the temporaries (and directories this set made).
    As a context manager it commits on success, aborts on any exception, and is the set that the
    module-level writers (and so plots, tables) stage into.
    """

    def __init__(self, inputs: Iterable[PathLike | None] = ()) -> None:
        self._inputs: list[str] = [os.fspath(p) for p in inputs if p is not None]
        self._targets: dict[str, str] = {}   # abspath -> what it is (for messages)
        self._staged: dict[str, tuple[str, str]] = {}  # abspath -> (final path, temp path)
        self._made: list[str] = []
        self._token: contextvars.Token[OutputSet | None] | None = None

    def add_inputs(self, paths: Iterable[PathLike | None]) -> None:
        self._inputs += [os.fspath(p) for p in paths if p is not None]

    def add(self, path: PathLike, what: str = "output") -> Path:
        """Check and register an output path; refusal: InputError naming it (and the input it
        would overwrite)."""
        p = os.fspath(path)
        key = os.path.abspath(p)
        if key in self._targets:
            return Path(p)
        self._check(p, what)
        for other in self._targets:
            if _same_file(other, key):
                raise InputError(f"{p}: {what} is the same file as another output of this "
                                 f"command, {other}")
        self._targets[key] = what
        return Path(p)

    def _check(self, p: str, what: str) -> None:
        name = os.path.basename(p)
        size = len(os.fsencode(name))
        if size > NAME_MAX:
            raise InputError(f"{p[:60]}...: {what}: a file name of {size} bytes, expected at "
                             f"most {NAME_MAX}")
        try:
            st = os.stat(p)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            if exc.errno in _BAD_PATH:
                raise InputError(f"{p}: cannot write {what}: {exc.strerror}") from None
            raise WriteError(f"{p}: cannot write {what}: {exc.strerror}") from None
        if st is not None:
            kind = kind_of(st.st_mode)
            if kind is not None:
                raise InputError(f"{p}: {what} is {kind}; refusing to replace it, expected a "
                                 "regular file or a new name")
        for inp in self._inputs:
            if _same_file(p, inp):
                raise InputError(f"{p}: {what} would overwrite {inp}, an input of this "
                                 "command; choose another output name or directory")

    def mkdir(self, path: PathLike) -> Path:
        """Make an output directory (and its parents); an abort removes what this made."""
        p = Path(path)
        missing = []
        q = p
        while not q.exists() and q != q.parent:
            missing.append(q)
            q = q.parent
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            err = InputError if exc.errno in _BAD_PATH | {errno.EEXIST} else WriteError
            raise err(f"{p}: cannot make the output directory: {exc.strerror}") from None
        self._made += [str(m) for m in missing]
        return p

    def write_with(self, path: PathLike, write: Callable[[IO[bytes]], Any],
                   what: str = "output") -> Path:
        """Stage one output: `write(f)` writes its bytes to the temporary file f."""
        final = self.add(path, what)
        key = os.path.abspath(final)
        parent = os.path.dirname(key)
        try:
            fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=TEMP_SUFFIX, dir=parent)
        except OSError as exc:
            err = InputError if exc.errno in _BAD_PATH else WriteError
            raise err(f"{final}: cannot write {what}: {exc.strerror}") from None
        old = self._staged.get(key)
        self._staged[key] = (os.fspath(final), tmp)
        if old is not None:
            _unlink(old[1])
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
            with os.fdopen(fd, "wb") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise WriteError(f"{final}: cannot write {what}: {exc.strerror or exc}") from None
        return final

    def write_bytes(self, path: PathLike, data: bytes, what: str = "output") -> Path:
        return self.write_with(path, lambda f: f.write(data), what)

    def write_text(self, path: PathLike, text: str, what: str = "output") -> Path:
        return self.write_bytes(path, text.encode("utf-8"), what)

    def commit(self) -> list[Path]:
        """Check every output again, then rename each temporary onto its final name (with
        SIGINT/SIGTERM/SIGHUP held back, so that a signal lands before or after, not between)."""
        for key, (final, _tmp) in self._staged.items():
            self._check(final, self._targets[key])
        done = []
        held = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            for final, tmp in self._staged.values():
                try:
                    os.replace(tmp, final)
                except OSError as exc:
                    raise WriteError(f"{final}: cannot write: {exc.strerror}") from None
                done.append(Path(final))
            self._staged.clear()
            self._made.clear()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        return done

    def abort(self) -> None:
        """Remove every temporary file, and the directories this set made if still empty."""
        for _final, tmp in self._staged.values():
            _unlink(tmp)
        self._staged.clear()
        for d in self._made:  # deepest first
            try:
                os.rmdir(d)
            except OSError:
                pass
        self._made.clear()

    def __enter__(self) -> OutputSet:
        self._token = _current.set(self)
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if self._token is not None:
            _current.reset(self._token)
            self._token = None
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            self.abort()


def _unlink(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


@contextmanager
def _one(path: PathLike) -> Iterator[OutputSet]:
    """The active output set, or a set of this one output committed at once."""
    active = _current.get()
    if active is not None:
        yield active
        return
    outs = OutputSet()
    try:
        yield outs
        outs.commit()
    except BaseException:
        outs.abort()
        raise


def write_with(path: PathLike, write: Callable[[IO[bytes]], Any], what: str = "output") -> Path:
    """Write one output through `write(f)`: staged in the active OutputSet, or atomically now."""
    with _one(path) as outs:
        return outs.write_with(path, write, what)


def write_bytes(path: PathLike, data: bytes, what: str = "output") -> Path:
    """Write bytes to `path`: staged in the active OutputSet, or atomically now."""
    return write_with(path, lambda f: f.write(data), what)


def write_text(path: PathLike, text: str, what: str = "output") -> Path:
    """Write UTF-8 text to `path`: staged in the active OutputSet, or atomically now."""
    return write_bytes(path, text.encode("utf-8"), what)


def output_dir(arg: PathLike, flag: str = "-o") -> Path:
    """An output directory argument, checked before any work: an existing path must be a
    directory (a missing one is created once every input has been read)."""
    path = Path(arg)
    try:
        st = os.stat(path)
    except OSError:
        return path  # missing (or below a file): the mkdir names the reason
    if not stat.S_ISDIR(st.st_mode):
        kind = kind_of(st.st_mode) or "file"
        raise InputError(f"{path}: {flag} names an existing {kind.removeprefix('a ')}, "
                         "expected a directory (existing or to be created)")
    return path
