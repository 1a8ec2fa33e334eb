"""The project's compiled kernels: numba's ``njit`` with an on-disk cache that is never stale.

numba's own cache (``njit(cache=True)``) keys a function by its own source file only. The
fused loop (:mod:`afc_mj.run.fast`) and the batched engine (:mod:`afc_mj.run.batch_kernels`)
compile the laws of :mod:`afc_mj.control.kernels` into their loops, and constants of other
modules into both (``ON_SPHERE``, ``PARTITION_COND_MAX``, MuJoCo's warning numbers): with
numba's key, an edit of a law, or an upgrade of afc_mj, would leave the loops running the old
law from the cache. :func:`kernel` keys every cached kernel on the content of all of
:data:`KERNEL_SOURCES` as well, so any change of any of them recompiles every kernel
(``tests/test_jit_cache.py`` edits a law in a copy of the package and checks it).
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from numba import njit
from numba.core import caching

_ROOT = Path(__file__).resolve().parent

# Every module whose functions or constants a kernel compiles in (paths under afc_mj/).
# tests/test_jit_cache.py checks that each module defining a kernel, and each afc_mj module
# they import, is listed.
KERNEL_SOURCES = (
    "jit.py",
    "control/kernels.py",
    "control/projection.py",
    "control/compiled.py",
    "run/fast.py",
    "run/batch_kernels.py",
    "envs/vector_kernels.py",
    "physics/geometry.py",
    "physics/holonomic.py",
    "physics/mjcf.py",
    "physics/mjplant.py",
    "physics/readers.py",
    "physics/rolling.py",
    "protocols.py",
    "tasks.py",
    "run/loop.py",
    "run/recording.py",
)


@functools.cache
def sources_digest() -> str:
    """SHA-256 (hex) of the names and contents of :data:`KERNEL_SOURCES`, read once a process."""
    h = hashlib.sha256()
    for rel in KERNEL_SOURCES:
        h.update(rel.encode())
        h.update(b"\0")
        h.update((_ROOT / rel).read_bytes())
    return h.hexdigest()


class _KeyedStamp:
    """A numba cache locator whose freshness stamp adds :func:`sources_digest` to numba's own
    (the function's file): an index written under other sources is discarded, not reused."""

    def get_source_stamp(self):
        return (super().get_source_stamp(), sources_digest())


class _UserProvidedLocator(_KeyedStamp, caching.UserProvidedCacheLocator):
    """The folder of ``NUMBA_CACHE_DIR`` when it is set (numba's first choice too), keyed."""


class _InTreeLocator(_KeyedStamp, caching.InTreeCacheLocator):
    """numba's ``__pycache__`` next to the source, with the keyed stamp."""


class _UserWideLocator(_KeyedStamp, caching.UserWideCacheLocator):
    """numba's user-wide cache folder (a read-only install), with the keyed stamp."""


class _CacheImpl(caching.CompileResultCacheImpl):
    # numba's own order (CacheImpl._locator_classes) without its IPython and zip cases.
    _locator_classes = [_UserProvidedLocator, _InTreeLocator, _UserWideLocator]


class _FunctionCache(caching.FunctionCache):
    _impl_class = _CacheImpl


def kernel(**options):
    """``numba.njit(**options)`` with the keyed on-disk cache (module docstring).

    Used as ``@kernel()`` or ``@kernel(inline="always")``; ``cache`` is not an option (it is
    always on, keyed).
    """
    if "cache" in options:
        raise TypeError("kernel() caches always; do not pass cache")

    def wrap(fn):
        dispatcher = njit(**options)(fn)
        # What numba's Dispatcher.enable_caching() does, with the keyed cache instead of
        # numba's FunctionCache (numba has no public hook for a locator per function).
        dispatcher._cache = _FunctionCache(fn)
        return dispatcher

    return wrap
