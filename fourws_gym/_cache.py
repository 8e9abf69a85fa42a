"""Guard against stale numba caches.

numba's ``cache=True`` keys a compiled function on its own source file only: when a
callee in another file changes (the kernel's parameter layout, say), a caller loaded from
the cache still runs the old, inlined callee. Before anything compiled is imported, this
hashes the sources of the compiled modules and, when the hash differs from the one the
cache was built with, deletes the package's cached machine code so that it is rebuilt.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
_SOURCES = ("fastmath.py", "tires.py", "kernel.py", "envs/path.py", "envs/core.py")
_STAMP = _ROOT / "__pycache__" / "numba_sources.sha256"


def _digest() -> str:
    h = hashlib.sha256()
    for name in _SOURCES:
        h.update(name.encode())
        h.update((_ROOT / name).read_bytes())
    return h.hexdigest()


def guard_numba_cache() -> None:
    try:
        digest = _digest()
        if _STAMP.exists() and _STAMP.read_text() == digest:
            return
        for pattern in ("*.nbi", "*.nbc"):
            for f in _ROOT.rglob(f"__pycache__/{pattern}"):
                f.unlink(missing_ok=True)
        _STAMP.parent.mkdir(exist_ok=True)
        _STAMP.write_text(digest)
    except OSError:  # read-only install: numba then recompiles in memory as needed
        pass
