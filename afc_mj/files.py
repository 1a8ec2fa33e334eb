"""Atomic file output: write under a temporary name in the same folder, then rename.

A crash or a signal leaves either the previous file or the complete new one, never half.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file open()'s usual mode
    try:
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


def is_path(text: str) -> bool:
    """The one rule for NAME_OR_TOML arguments (plants, studies, suites, controllers): text
    ending in ``.toml`` or holding a path separator is a path, anything else a bundled name."""
    return text.endswith(".toml") or "/" in text or "\\" in text


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
