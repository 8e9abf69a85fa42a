"""numba's cache of the package's compiled functions: the stale-cache guard, the first
compile's preparations, the in-memory fallback and the first-run notices.

numba's ``cache=True`` keys a compiled function on its own source file only: when a
callee in another file changes (the kernel's parameter layout, say), a caller loaded from
the cache still runs the old, inlined callee. The guard (:func:`guard_numba_cache`) hashes
each compiled module together with the package files it imports (:func:`depends`, read
from the sources) and deletes
the cached machine code of exactly the modules whose hash changed, so that they, and only
they, are rebuilt (an edit of the env's step does not recompile the physics kernel). It
does so in the directory numba caches each module in, wherever that is (beside the source,
under ``NUMBA_CACHE_DIR``, or numba's user-wide cache: numba's own locator says), and keeps
the hashes of the code cached there beside it (:data:`STAMP_NAME`).

Importing the package deletes and compiles nothing. The package's compiled functions are
made with this module's :func:`njit` (numba's, with the package's caching; numba itself
and every other function's caching are untouched): before the first of them compiles, or
loads from the cache, in a process (:func:`prepare`), the guard runs, then what the
modules registered with :func:`before_first_compile` (the Magic Formula's one signature,
:mod:`fourws_gym.tires`). Where numba finds no writable cache directory for a module (a
read-only install, and no writable ``NUMBA_CACHE_DIR`` or user cache), its functions
compile in memory, in every process, and one line on stderr says so at the first compile.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import inspect
import json
import os
import sys
import threading
from pathlib import Path

import numba
from numba.core.caching import NullCache

_ROOT = Path(__file__).resolve().parents[1]
#: The modules that choose and cache compiled code and hold none (this package,
#: :mod:`fourws_gym.compiled`): not a compiled module's dependency (an edit of them
#: recompiles nothing).
_MACHINERY = frozenset(f"compiled/{p.name}" for p in Path(__file__).parent.glob("*.py"))
#: The record of the source hashes of the code cached in a cache directory, in it.
STAMP_NAME = "numba_sources.json"


def _imports(rel: str, text: str) -> set[str]:
    """The package's files (relative paths) that the package file ``rel`` imports, at module
    level or in a function: relative imports and ``fourws_gym.*`` ones; a package's
    ``__init__`` is not counted (it re-exports), its submodules are."""
    pkg = Path(rel).parent.parts
    out = set()

    def add(parts):
        for cand in ("/".join(parts) + ".py", "/".join(parts) + "/__init__.py"):
            if (_ROOT / cand).is_file():
                if not cand.endswith("__init__.py"):
                    out.add(cand)
                return True
        return False

    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(pkg[: len(pkg) - (node.level - 1)])
            elif (node.module or "").split(".")[0] == "fourws_gym":
                base = []
            else:
                continue
            mod = [*base, *(node.module or "").split(".")] if node.module else base
            if node.level == 0:
                mod = mod[1:]  # (the package itself)
            for a in node.names:  # a submodule, or a name of the module
                if not add([*mod, a.name]):
                    add(mod)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "fourws_gym":
                    add(a.name.split(".")[1:])
    return out


def _compiles(text: str) -> bool:
    """Whether a module's source compiles functions with numba (calls ``njit`` / ``jit``)."""
    return any((isinstance(n, ast.Attribute) and n.attr in ("njit", "jit"))
               or (isinstance(n, ast.Name) and n.id in ("njit", "jit"))
               for n in ast.walk(ast.parse(text)))  # fmt: skip


@functools.cache
def depends() -> dict[str, tuple[str, ...]]:
    """Each compiled module (a package file that compiles with numba: :func:`_compiles`)
    and the package files its cached code may depend on: every file it imports, directly or
    through another (the callees numba inlines, the layouts it reads), :data:`_MACHINERY`
    left out. Read from the sources (their imports), once per process, at the first compile
    or cache load (about 60 ms)."""
    texts = {}
    for path in sorted(_ROOT.rglob("*.py")):
        if "__pycache__" not in path.parts:
            texts[path.relative_to(_ROOT).as_posix()] = path.read_text()
    compiled = [rel for rel, text in texts.items()
                if rel not in _MACHINERY and "jit" in text and _compiles(text)]  # fmt: skip
    graph: dict[str, set[str]] = {}
    out = {}
    for rel in compiled:
        seen: set[str] = set()
        todo = [rel]
        while todo:
            name = todo.pop()
            if name not in graph:
                graph[name] = _imports(name, texts[name]) - _MACHINERY
            for dep in graph[name] - seen - {rel}:
                seen.add(dep)
                todo.append(dep)
        out[rel] = tuple(sorted(seen))
    return out


def digests() -> dict[str, str]:
    """Per compiled module: the hash of its source and of the sources it depends on
    (:func:`depends`)."""
    graph = depends()
    raw = {name: (_ROOT / name).read_bytes()
           for name in {*graph, *(d for deps in graph.values() for d in deps)}}  # fmt: skip
    out = {}
    for name, deps in graph.items():
        h = hashlib.sha256()
        for dep in (*deps, name):
            h.update(dep.encode())
            h.update(raw[dep])
        out[name] = h.hexdigest()
    return out


def _cache_files(folder: str | os.PathLike, name: str):
    """The cached index and code files of compiled module ``name`` in cache directory
    ``folder`` (numba's naming: ``<stem>.<function>-<line>.py<ver>[.<n>].nb[ic]``)."""
    stem = Path(name).stem
    for pattern in (f"{stem}.*.nbi", f"{stem}.*.nbc"):
        yield from Path(folder).glob(pattern)


#: (module, numba's cache object) of each compiled function of the package (:func:`njit`).
_CACHES: list[tuple[str, object]] = []
#: Modules compiled in memory (no writable cache directory), and why.
_IN_MEMORY: dict[str, str] = {}
_FIRST: list = []
_LOCK = threading.RLock()
_RUN = {"guard": False, "started": False, "done": False}


def _module_of(py_func) -> str | None:
    """The package-relative path of the source of ``py_func`` (None: not the package's)."""
    try:
        path = Path(inspect.getfile(py_func)).resolve()
        return path.relative_to(_ROOT).as_posix()
    except (TypeError, ValueError, OSError):
        return None


def _hook(cache, name: str) -> None:
    """Make numba's cache object ``cache`` of a function of module ``name`` run
    :func:`prepare` before its first load (numba looks in the cache before compiling)."""
    load = cache.load_overload

    def load_overload(sig, target_context):
        prepare()
        return load(sig, target_context)

    cache.load_overload = load_overload
    _CACHES.append((name, cache))


def njit(*, cache: bool = True, **options):
    """numba's ``njit(**options)`` for the package's compiled functions (its decorator, with
    keyword options alone). With ``cache`` (the default) the dispatcher caches its machine
    code where numba's own locator says (beside the source, under ``NUMBA_CACHE_DIR`` or in
    numba's user-wide cache), runs :func:`prepare` before its first compile or cache load,
    and, where numba finds no writable cache directory, compiles in memory instead of
    failing at the decorator. Only the dispatchers made here are touched: numba's classes,
    and every other function's caching, stay numba's own."""

    def decorate(fn):
        dispatcher = numba.njit(**options)(fn)
        if cache:
            name = _module_of(fn) or fn.__module__
            try:
                dispatcher.enable_caching()
            except RuntimeError as e:  # (numba: "cannot cache function ...: no locator")
                dispatcher._cache = NullCache()
                _IN_MEMORY.setdefault(name, str(e))
            _hook(dispatcher._cache, name)
        return dispatcher

    return decorate


def before_first_compile(fn) -> None:
    """Run ``fn()`` in :func:`prepare`: before the first compile of the package's code."""
    _FIRST.append(fn)


def prepare() -> None:
    """Once per process, before the first of the package's compiled functions compiles or
    loads from the cache: :func:`guard_numba_cache`, a line on stderr where some compile in
    memory, then the functions of :func:`before_first_compile` (which may compile: their
    compiles come back here and pass)."""
    if _RUN["done"]:
        return
    with _LOCK:
        if _RUN["started"]:  # (done, or this thread's own compiles below)
            return
        _RUN["started"] = True
        try:
            _guard_once()
            if _IN_MEMORY:
                folders = sorted({str(Path(n).parent) for n in _IN_MEMORY})
                print(f"fourws-gym: numba has no writable cache directory for "
                      f"{', '.join(('fourws_gym/' + f).rstrip('/.') for f in folders)} "
                      "(a read-only install, no writable NUMBA_CACHE_DIR): compiling in "
                      "memory, in every process", file=sys.stderr, flush=True)  # fmt: skip
            for fn in _FIRST:
                fn()
        finally:
            _RUN["done"] = True


def cache_dirs() -> dict[str, list[str]]:
    """Each directory numba caches the package's compiled code in (in this process: its
    locator's choice, ``NUMBA_CACHE_DIR`` included), with the modules cached there."""
    out: dict[str, set[str]] = {}
    for name, cache in _CACHES:
        folder = getattr(cache, "cache_path", None)
        if folder is not None and name in depends():
            out.setdefault(str(folder), set()).add(name)
    return {k: sorted(v) for k, v in out.items()}


def guard_numba_cache() -> list[str]:
    """Delete the cached code of every compiled module whose sources changed since the
    cache was written, in each directory of :func:`cache_dirs`; returns their names (the
    modules that will compile on first use). A directory where that fails keeps its files,
    and this process's functions of those modules compile in memory."""
    try:
        new = digests()
    except OSError:  # (sources not readable: nothing to compare with; numba's own stamps)
        return []
    stale_all: set[str] = set()
    for folder, names in cache_dirs().items():
        stamp = Path(folder) / STAMP_NAME
        try:
            old = json.loads(stamp.read_text())
        except (OSError, ValueError):
            old = {}
        old = old if isinstance(old, dict) else {}
        stale = [name for name in names if old.get(name) != new[name]]
        if not stale:
            continue
        stale_all.update(stale)
        try:
            for name in stale:
                for f in _cache_files(folder, name):
                    f.unlink(missing_ok=True)
            tmp = stamp.with_name(f"{STAMP_NAME}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps({**old, **{n: new[n] for n in names}}, indent=1))
            tmp.replace(stamp)
        except OSError:  # (stale files that stay: not read by this process)
            for name, cache in _CACHES:
                if name in stale and getattr(cache, "cache_path", None) == folder:
                    cache.disable()
    return sorted(stale_all)


def _guard_once() -> None:
    with _LOCK:
        if not _RUN["guard"]:
            _RUN["guard"] = True
            guard_numba_cache()


_NOTIFIED: set = set()
_QUIET = [0]


def is_compiled(dispatcher) -> bool:
    """Whether the compiled entry ``dispatcher`` runs without compiling: an ahead-of-time
    compiled function (not a numba dispatcher), or a dispatcher with machine code in this
    process or in numba's cache, wherever numba keeps it (``NUMBA_CACHE_DIR`` included;
    the cache guarded first: :func:`guard_numba_cache`)."""
    from numba.core.dispatcher import Dispatcher

    if not isinstance(dispatcher, Dispatcher):
        return True
    if dispatcher.signatures:
        return True
    _guard_once()
    index = getattr(getattr(dispatcher._cache, "_cache_file", None), "_index_path", None)
    return index is not None and os.path.exists(index)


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
