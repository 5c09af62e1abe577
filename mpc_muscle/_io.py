"""Atomic file writing: results are never left half-written, nor their temp files behind.

A file is written to a temporary file in the same folder, flushed and fsync'ed, then moved
over the target with ``os.replace`` (atomic on POSIX and Windows): a crash leaves either the
old file or the new one. The temporary name carries the writer's process id
(``.<name>.<pid>.<random>.tmp``), so a later write removes the leftovers of writers that were
killed (SIGKILL leaves no chance to clean up) without touching those of live ones. Files get
the permissions ``0o666`` minus the umask, like ``open()`` would give (``mkstemp`` alone gives
0600, which hides results from colleagues).
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

_TMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[^.]+\.tmp$")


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
