"""Atomic file writing and reading: results are never left half-written, nor lost.

A file is written to a temporary file in the same folder, flushed and fsync'ed, then moved
over the target with ``os.replace`` (atomic on POSIX and Windows): a crash leaves either the
old file or the new one. The temporary name carries the writer's process id
(``.<name>.<pid>.<random>.tmp``), so a later write removes the leftovers of writers that were
killed (SIGKILL leaves no chance to clean up) without touching those of live ones. Files get
the permissions ``0o666`` minus the umask, like ``open()`` would give (``mkstemp`` alone gives
0600, which hides results from colleagues).

A pair of files that belong together (a run's CSV and the JSON that records the CSV's SHA-256)
is saved as one unit by :func:`save_pair`: the CSV goes first under a content-addressed name
beside its public one (``.<name>.csv.<sha256>``), then the JSON's atomic rename commits the
new pair, then the CSV takes its public name. At every instant the pair reads
(:func:`committed_csv`) as the old one or the new one, whatever kills the writer; a later save
finishes or undoes what an interrupted one left. Writers of one folder hold an exclusive
``flock`` on it (readers a shared one), so of two concurrent saves to one name the last wins
whole. :func:`read_regular` reads a file only if it is a regular file of bounded size (a FIFO
would hang the reader, ``/dev/zero`` exhaust its memory).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no folder lock, the commit order remains
    fcntl = None  # type: ignore[assignment]

_TMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[^.]+\.tmp$")
_STAGED = re.compile(r"^\.(?P<name>.+)\.(?P<digest>[0-9a-f]{64})$")


def _umask() -> int:
    """Return the process umask (read-only on Linux; elsewhere set-and-restore)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def remove_stale_temps(folder: Path, name: str | None = None) -> int:
    """Delete temp files of dead writers in ``folder`` (of target ``name`` only, if given)."""
    n = 0
    try:
        entries = list(folder.iterdir())
    except OSError:
        return 0
    for f in entries:
        m = _TMP.match(f.name)
        if m is None or (name is not None and m["name"] != name) or _alive(int(m["pid"])):
            continue
        try:
            f.unlink()
            n += 1
        except OSError:
            pass
    return n


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``.

    A crash mid-write leaves either the old file or none, never a partial one.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(p.parent, p.name)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.{os.getpid()}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return p


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def sha256_hex(data: bytes) -> str:
    """Return the SHA-256 of ``data`` as 64 hex digits."""
    return hashlib.sha256(data).hexdigest()


def _fsync_dir(folder: Path) -> None:
    """Make the renames in ``folder`` durable (best effort: not every system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def folder_lock(folder: Path, exclusive: bool) -> Iterator[None]:
    """Hold an ``flock`` on ``folder`` (exclusive for writers, shared for readers).

    The kernel drops the lock when its holder dies, so a killed writer never blocks the next.
    Where the folder cannot be locked (no ``fcntl``, a file system without ``flock``) the
    commit order alone keeps every pair whole against crashes.
    """
    fd = None
    if fcntl is not None:
        try:
            fd = os.open(folder, os.O_RDONLY)
            fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        except OSError:
            pass
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)              # releases the lock


def _staged(csv_path: Path, digest: str) -> Path:
    return csv_path.with_name(f".{csv_path.name}.{digest}")


def _committed_digest(json_path: Path) -> str | None:
    """Return the CSV digest the JSON at ``json_path`` records (None: no JSON or none)."""
    try:
        meta = json.loads(json_path.read_bytes())
    except (OSError, ValueError):
        return None
    d = meta.get("csv_sha256") if isinstance(meta, dict) else None
    return d if isinstance(d, str) else None


def _settle(csv_path: Path, json_path: Path) -> None:
    """Finish or undo what interrupted saves of this pair left (under the folder lock).

    A staged CSV that the JSON commits takes the public name (the save was killed after its
    commit point); any other staged CSV is dropped (killed before it).
    """
    committed = _committed_digest(json_path)
    for f in list(csv_path.parent.iterdir()):
        t = _TMP.match(f.name)
        if t is not None:
            # a dead writer's temp of this pair's staged CSV (any digest) or of its JSON: the
            # write it belonged to never finished (atomic_write_bytes cleans only its target's)
            s = _STAGED.match(t["name"])
            ours = (s is not None and s["name"] == csv_path.name) or t["name"] == json_path.name
            if ours and not _alive(int(t["pid"])):
                with contextlib.suppress(OSError):
                    f.unlink()
            continue
        m = _STAGED.match(f.name)
        if m is None or m["name"] != csv_path.name:
            continue
        try:
            if m["digest"] == committed:
                os.replace(f, csv_path)
            else:
                f.unlink()
        except OSError:
            pass


def save_pair(csv_path: Path, json_path: Path, csv_data: bytes,
              json_for: Callable[[str], bytes]) -> tuple[Path, Path]:
    """Save a CSV and the JSON recording its digest as one unit (module docstring).

    ``json_for(digest)`` returns the JSON's bytes given the CSV's SHA-256 (hex). The JSON's
    atomic rename is the commit point: a failure or a kill before it leaves the old pair, after
    it the new one. Raises what the writes raise (``OSError`` on a full disk), the old pair
    intact.
    """
    folder = csv_path.parent
    folder.mkdir(parents=True, exist_ok=True)
    digest = sha256_hex(csv_data)
    staged = _staged(csv_path, digest)
    with folder_lock(folder, exclusive=True):
        _settle(csv_path, json_path)
        try:
            atomic_write_bytes(staged, csv_data)
            _fsync_dir(folder)                      # the CSV is durable before the commit
            atomic_write_bytes(json_path, json_for(digest))   # the commit point
        except BaseException:
            _settle(csv_path, json_path)            # drop the staged CSV unless committed
            raise
        os.replace(staged, csv_path)
        _fsync_dir(folder)
    return csv_path, json_path


def committed_csv(csv_path: Path, digest: str | None) -> bytes | None:
    """Return the bytes of the CSV a pair's JSON commits (``digest``), None if it is gone.

    The CSV under its public name when it has ``digest`` (or no digest is recorded: a pair
    saved before digests), else the staged CSV of a save killed after its commit point. Call
    it under ``folder_lock(folder, exclusive=False)`` with the JSON read in the same hold.
    """
    if digest is None:                      # a pair saved before digests
        return read_regular(csv_path)
    missing = False
    try:
        raw = read_regular(csv_path)
        if sha256_hex(raw) == digest:
            return raw
    except FileNotFoundError:               # a first save killed after its commit point?
        missing = True
    try:
        staged = read_regular(_staged(csv_path, digest))
    except FileNotFoundError:
        if missing:
            raise FileNotFoundError(f"no such file: {str(csv_path)!r}") from None
        return None
    except (OSError, ValueError):
        return None
    return staged if sha256_hex(staged) == digest else None


def read_regular(path: str | os.PathLike[str], limit: int | None = None) -> bytes:
    """Return the bytes of ``path`` if it is a regular file of at most ``limit`` bytes.

    Raises
    ------
    OSError
        It cannot be opened (``FileNotFoundError`` when it does not exist).
    ValueError
        It is not a regular file (a FIFO, a device, a folder) or is larger than ``limit``;
        the message gives the reason, the caller names the file.
    """
    # O_NONBLOCK: opening a FIFO without a writer must not hang; it is refused below
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    with os.fdopen(fd, "rb", buffering=0) as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"is not a regular file (a {_kind(st.st_mode)})")
        if limit is not None and st.st_size > limit:
            raise ValueError(f"is {st.st_size} bytes, above the limit of {limit} bytes")
        data = fh.read() if limit is None else fh.read(limit + 1)   # one buffer
    if limit is not None and len(data) > limit:
        raise ValueError(f"grew above the limit of {limit} bytes while it was read")
    return data


def regular_size(path: str | os.PathLike[str]) -> int:
    """Return the size [bytes] of ``path`` if it is a regular file (symlinks followed).

    Raises ``OSError`` (``FileNotFoundError``) or ``ValueError`` as :func:`read_regular`.
    """
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"is not a regular file (a {_kind(st.st_mode)})")
    return st.st_size


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "FIFO"), (stat.S_ISCHR, "character device"),
                       (stat.S_ISBLK, "block device"), (stat.S_ISDIR, "folder"),
                       (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "special file"
