"""What afc-mj writes, and where: atomic files, the output folder's lock, plain names, and
MuJoCo's log kept out of the working folder.

Atomic output: write under a temporary name in the same folder, then rename. A crash or a
signal leaves either the previous file or the complete new one, never half. The temporary
name is ``.<name>.afc-mj-<random>.tmp`` (a video being encoded: ``.<name>.afc-mj-<pid>.mp4``),
a pattern no user file is likely to have, so the stale-temp cleanup of a rerun removes only
afc-mj's own.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TEMP_INFIX = ".afc-mj-"  # every temporary file afc-mj makes: .<name>.afc-mj-<random>.tmp
TEMP_GLOB = f".*{TEMP_INFIX}*"
LOCK_NAME = ".afc-mj.lock"  # the output folder's lock file (FolderLock)

# A name that becomes a file or folder name: letters, digits, "_", "-", "." (not first),
# at most 64 characters; so never "..", a separator, an absolute path or a hidden file.
_PLAIN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def is_plain_name(name) -> bool:
    """The one plain-name rule: every name a file gives that becomes part of a path (plant,
    controller, task, study metric...) must pass it, or be refused."""
    return isinstance(name, str) and _PLAIN.fullmatch(name) is not None


def is_temp_name(name: str) -> bool:
    """True for the names of afc-mj's own temporary files (module docstring)."""
    return name.startswith(".") and name.endswith((".tmp", ".mp4")) and TEMP_INFIX in name


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TEMP_INFIX}", suffix=".tmp", dir=path.parent)
    try:  # from here on, whatever happens (a signal's SystemExit too) removes the temp file
        os.close(fd)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file open()'s usual mode
        yield Path(tmp)
        os.replace(tmp, path)
    except OSError as err:  # name the file being written (a full disk names none)
        Path(tmp).unlink(missing_ok=True)
        if err.filename is None or str(err.filename) == tmp:
            raise OSError(err.errno, err.strerror or str(err), str(path)) from None
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove the temporary files (:data:`TEMP_GLOB`) a killed earlier command left under
    ``folder``; a user's own ``*.tmp`` stays. The removed paths."""
    gone = []
    for tmp in Path(folder).rglob(TEMP_GLOB):
        if tmp.is_file() and is_temp_name(tmp.name):
            tmp.unlink(missing_ok=True)
            gone.append(tmp)
    return gone


def is_path(text: str) -> bool:
    """The one rule for NAME_OR_TOML arguments (plants, studies, suites, controllers): text
    ending in ``.toml`` or holding a path separator is a path, anything else a bundled name."""
    return text.endswith(".toml") or "/" in text or "\\" in text


class FolderLocked(RuntimeError):
    """Another process holds the output folder's lock (one-line message naming it)."""


class FolderLock:
    """An OS lock (``fcntl.flock``, exclusive, not waiting) on ``folder/.afc-mj.lock``, held
    from :meth:`acquire` until :meth:`release` or the process ends (the OS drops it then, so
    a killed command never leaves a stale lock). The file holds the holder's pid and command
    for the message the next one gets."""

    def __init__(self, folder: str | Path):
        self.path = Path(folder) / LOCK_NAME
        self._file = None

    def acquire(self, what: str = "afc-mj") -> FolderLock:
        """Take the lock (the folder must exist); raise :class:`FolderLocked` if held."""
        if self._file is not None:
            return self
        f = open(self.path, "a+")  # noqa: SIM115 (held until release)
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            f.seek(0)
            holder = " ".join(f.read().split()) or "another process"
            f.close()
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise FolderLocked(f"{self.path.parent}: --out: another afc-mj command is writing to "
                               f"this folder ({holder}); wait for it to end, or use another "
                               "folder") from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()}: {what}\n")
        f.flush()
        self._file = f
        return self

    def release(self) -> None:
        if self._file is not None:
            self._file.seek(0)
            self._file.truncate()
            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None

    @property
    def held(self) -> bool:
        return self._file is not None


_QUIET = [False]


def quiet_mujoco() -> None:
    """Keep MuJoCo's log out of the working folder: its default warning handler prints and
    appends to ``MUJOCO_LOG.TXT`` in the current folder. afc-mj's plants read MuJoCo's warning
    counters instead (a fault names the warning), so the handler is replaced by one that
    drops the text. Called by every entry point (the CLI, the Python API's spec loaders, the
    study and suite workers, the renderer, the Gymnasium environment); idempotent."""
    if _QUIET[0]:
        return
    import mujoco

    mujoco.set_mju_user_warning(lambda msg: None)
    _QUIET[0] = True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
