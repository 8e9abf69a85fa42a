"""Guard against stale numba caches.

numba's ``cache=True`` keys a compiled function on its own source file only: when a
callee in another file changes (the kernel's parameter layout, say), a caller loaded from
the cache still runs the old, inlined callee. Before anything compiled is imported, this
hashes each compiled module together with the modules it calls into (:data:`_DEPENDS`)
and deletes the cached machine code of exactly the modules whose hash changed, so that
they, and only they, are rebuilt (an edit of the env's step does not recompile the
physics kernel).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
#: Each compiled module and the compiled modules it calls (its cached code inlines them).
_DEPENDS = {
    "fastmath.py": (),
    "tires.py": ("fastmath.py",),
    "kernel.py": ("fastmath.py", "tires.py"),
    "envs/path.py": ("fastmath.py",),
    "envs/core.py": ("fastmath.py", "tires.py", "kernel.py", "envs/path.py"),
}
_SOURCES = tuple(_DEPENDS)
_STAMP = _ROOT / "__pycache__" / "numba_sources.json"


def _digests() -> dict[str, str]:
    """Per compiled module: the hash of its source and of the sources it depends on."""
    raw = {name: (_ROOT / name).read_bytes() for name in _SOURCES}
    out = {}
    for name, deps in _DEPENDS.items():
        h = hashlib.sha256()
        for dep in (*deps, name):
            h.update(dep.encode())
            h.update(raw[dep])
        out[name] = h.hexdigest()
    return out


def _cache_files(name: str):
    """The cached index and code files of compiled module ``name`` (numba's naming:
    ``<stem>.<function>-<line>.py<ver>[.<n>].nb[ic]`` beside the source)."""
    src = _ROOT / name
    for pattern in (f"{src.stem}.*.nbi", f"{src.stem}.*.nbc"):
        yield from (src.parent / "__pycache__").glob(pattern)


_NOTIFIED: set = set()
_QUIET = [0]


def is_compiled(dispatcher) -> bool:
    """Whether the compiled entry ``dispatcher`` (numba, ``cache=True``) runs without
    compiling: it has machine code in this process or in numba's cache, wherever numba keeps
    it (``NUMBA_CACHE_DIR`` included). (A function that numba cannot cache counts as
    compiled: nothing can be done for it ahead of its first call.)"""
    index = getattr(getattr(getattr(dispatcher, "_cache", None), "_cache_file", None),
                    "_index_path", None)  # fmt: skip
    return index is None or bool(dispatcher.signatures) or os.path.exists(index)


@contextlib.contextmanager
def quiet():
    """No first-compile notices inside: for code that builds envs only to ask which entries
    they would compile (:func:`is_compiled`), not to run them."""
    _QUIET[0] += 1
    try:
        yield
    finally:
        _QUIET[0] -= 1


def first_compile_notice(dispatcher, what: str, seconds: int) -> bool:
    """One line on stderr where the compiled entry ``dispatcher`` has no machine code yet
    (:func:`is_compiled`): it compiles on its first call, once per machine. Says it once per
    process (and never inside :func:`quiet`); returns whether it did."""
    if _QUIET[0] or dispatcher in _NOTIFIED or is_compiled(dispatcher):
        return False
    _NOTIFIED.add(dispatcher)
    print(f"fourws-gym: compiling {what} for this machine (first run only; about {seconds} s "
          "on 2 cores)...", file=sys.stderr, flush=True)  # fmt: skip
    return True


def guard_numba_cache() -> list[str]:
    """Delete the cached code of every compiled module whose sources changed since the
    cache was written; returns their names (the modules that will compile on first use)."""
    try:
        new = _digests()
        try:
            old = json.loads(_STAMP.read_text())
        except (OSError, ValueError):
            old = {}
        stale = [name for name in _SOURCES if old.get(name) != new[name]]
        for name in stale:
            for f in _cache_files(name):
                f.unlink(missing_ok=True)
        if stale:
            _STAMP.parent.mkdir(exist_ok=True)
            _STAMP.write_text(json.dumps(new, indent=1))
        return stale
    except OSError:  # read-only install: numba then recompiles in memory as needed
        return []
