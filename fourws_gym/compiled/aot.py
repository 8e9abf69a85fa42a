"""Ahead-of-time compiled entries: the compiled entries of the envs and of ``simulate``,
built into an extension module by the install, so that a first run does not compile.

numba compiles a kernel on its first call (``cache=True`` keeps the machine code for later
processes), so a fresh install would wait for the compiler before its first ``env.step``
(``docs/PERFORMANCE.md`` gives the times).
The install (``pip install -e .``: ``setup.py`` runs this file) compiles the entries of
:data:`EXPORTS` ahead of time with numba's ``pycc`` into ``fourws_gym/compiled/_aot*.so``, for this
machine's CPU (on a CPU with AVX-512, the SIMD step a second time in 512-bit vectors:
:data:`WIDE`), and writes beside it what it was built from (``_aot.json``: the compiled
modules' source hashes, the numba, llvmlite, numpy and Python versions, the CPU name and
features, numba's code-generation settings, and each module's file name and content hash).

:func:`entry` returns the ahead-of-time function in place of a numba dispatcher where
that record equals this process's (:func:`record`): the same sources, compiler and target
give the same LLVM input and the same code generation, hence the same bits
(``tests/test_aot.py`` compares every export with its dispatcher over whole episodes).
Anywhere else (an edited source, another numba, another CPU, a build that failed, or
``FOURWS_AOT=0``) it returns the dispatcher, which compiles on its first call;
:func:`status` says which and why.

Before a module is loaded (its machine code mapped and run), its file's sha256 is checked
against the record (about 2 ms): a module changed, truncated or patched since the build is
not loaded, nor is any module of an invalid record (not a JSON object of the record's
fields, with ``modules`` the name -> file and hash of each); the dispatchers serve instead,
and one line on stderr says why.

Each export is compiled with its dispatcher's own options (``error_model``, ``fastmath``,
numba's reference counting off where its ``njit`` turns it off), as the JIT compiles it, not
with pycc's defaults. The SIMD step releases the GIL (:data:`NOGIL`): the vector env's
``num_threads`` > 1 runs it on Python threads, each over its own blocks. Not exported: numba's
threaded SIMD step (``parallel=True`` needs numba's threading layer, which ``pycc`` does
not build in), which serves, compiled on its first call, where the build is not in use.

The ahead-of-time functions do not check their arguments' types, as the dispatchers do:
they are called with the envs' own buffers (``tests/test_aot.py`` checks their types
against :func:`_signatures`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

_HERE = Path(__file__).resolve().parent
#: The record of what the extension modules were built from, beside them.
STAMP = _HERE / "_aot.json"
#: The extension module of every export (``fourws_gym.compiled._aot``), built with the JIT's exact
#: CPU features.
MODULE = "_aot"
#: The second module, on a CPU with AVX-512: the SIMD step alone (:data:`WIDE_EXPORTS`),
#: built with 512-bit vectors preferred (LLVM's ``-prefer-256-bit``, its callees included),
#: which the JIT cannot do per function (numba sets the CPU features per process: the
#: single-car step is 1.5-2x slower so). Per car the same operations in the same order, in
#: wider lanes: the same bits (tests/test_aot.py).
WIDE, WIDE_FEATURES = "_aot_wide", ",-prefer-256-bit"
WIDE_EXPORTS = (("fourws_gym.envs.task", "env_step_blocks"),)
#: The exports that release the GIL (numba's ``nogil``): the SIMD step, which the vector env
#: runs on several Python threads (``num_threads`` > 1). The others hold it, as their
#: dispatchers do (a release and a take-back on every call of a single env's step).
NOGIL = (("fourws_gym.envs.task", "env_step_blocks"),)


#: The exported entries, (module, function) -> the kind of its signature
#: (:func:`_signatures`). Each is exported under its function's name.
EXPORTS = {
    ("fourws_gym.envs.task", "env_step_info"): "step_info",
    ("fourws_gym.envs.task", "env_step_info_mf"): "step_info",
    ("fourws_gym.envs.task", "env_step_batch"): "batch",
    ("fourws_gym.envs.task", "env_step_batch_mf"): "batch",
    ("fourws_gym.envs.task", "env_step_blocks"): "blocks",
    ("fourws_gym.envs.task", "env_run"): "run",
    ("fourws_gym.envs.task", "env_run_mf"): "run",
    ("fourws_gym.envs.path", "build_path"): "path",
    ("fourws_gym.kernel", "integrate"): "integrate",
}


def _signatures() -> dict:
    """The numba signature of each kind of :data:`EXPORTS`: the argument types the package's
    callers pass (its own buffers; ``tests/test_aot.py`` checks them on real calls)."""
    from numba import types as t

    from ..envs.layout import INFO_FIELDS

    f8, f4, i8, b1 = t.float64, t.float32, t.int64, t.boolean

    def arr(dtype, ndim):
        return t.Array(dtype, ndim, "C")

    # B, C, PATH, P, W, out, obs (fourws_gym.envs.task: one car's rows and work arrays)
    car = (arr(f8, 1), arr(f8, 1), arr(f8, 2), arr(f8, 1), arr(f8, 2), arr(f8, 1), arr(f4, 1))
    cars = (arr(f8, 2), arr(f8, 1), arr(f8, 3), arr(f8, 1))  # BB, C, PATHS, P: a vector env
    run = t.Tuple((i8, f8, f8, f8))  # steps, min F_yx, sum F_yx, max |beta|
    return {
        "step_info": t.UniTuple(f8, len(INFO_FIELDS))(*car, f8, f8, t.boolean),
        # W, out, OBS, ACT, HOLD, INFO, at; ZZ, OUTS, OBS, ACT, HOLD, INFO, at
        "batch": t.none(*cars, arr(f8, 2), arr(f8, 1), arr(f4, 2), arr(f8, 2), arr(b1, 1),
                        arr(f8, 2), i8),
        "blocks": t.none(*cars, arr(f8, 2), arr(f8, 2), arr(f4, 2), arr(f8, 2), arr(b1, 1),
                         arr(f8, 2), i8),
        "run": run(*car, f8, f8, i8),  # ... act0, act1, max_steps
        "path": i8(arr(f8, 2), arr(f8, 1), arr(f8, 1), f8),  # PATH, SB, KB, ds -> samples
        # model, x0, df0, dr0, DF, DR, U, mu, P, h, XS, OUTS (simulate())
        "integrate": t.none(i8, arr(f8, 1), f8, f8, arr(f8, 2), arr(f8, 2), f8, f8,
                            arr(f8, 1), f8, arr(f8, 2), arr(f8, 2)),  # fmt: skip
    }


def record() -> dict:
    """What an ahead-of-time build made in this process would be built from: the compiled
    modules' source hashes (with the modules they call), this file's (the exports and their
    signatures), the compiler's versions and settings and the CPU. The build stores it;
    :func:`entry` loads the build only where it equals this."""
    import llvmlite
    import llvmlite.binding as ll
    import numba
    import numpy

    from .cache import digests

    cfg = numba.config
    return {
        "sources": digests(),
        "exports": hashlib.sha256(Path(__file__).read_bytes()).hexdigest(),  # (this file)
        "python": sys.version.split()[0],
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "numpy": numpy.__version__.split(".")[0],  # the C API the module is built against
        "cpu": cfg.CPU_NAME or ll.get_host_cpu_name(),
        "features": cfg.CPU_FEATURES if cfg.CPU_FEATURES is not None
        else ll.get_host_cpu_features().flatten(),
        "opt": str(cfg.OPT),
        "fastmath": bool(getattr(cfg, "FASTMATH", False)),
    }


_STATE: dict = {}


def digest(path: str | os.PathLike) -> str:
    """The sha256 (hex) of the file at ``path``: a module's content hash in the record."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _module_files(built) -> tuple[dict, str]:
    """The modules of the record ``built`` (the parsed ``_aot.json``), name -> (file, sha256),
    in :data:`WIDE`, :data:`MODULE` order; or, for an invalid record, {} and why."""
    bad = f"invalid record {STAMP.name}"
    if not isinstance(built, dict):
        return {}, f"{bad} (a JSON {type(built).__name__}, not an object)"
    if "modules" not in built:
        return {}, (f'{bad} (no "modules": the modules built and their content hashes; '
                    "`pip install -e .` rebuilds it)")  # fmt: skip
    mods = built["modules"]
    rule = 'must map each module\'s name to {"file": its file name, "sha256": its hash}'
    if isinstance(mods, list) and all(isinstance(m, str) for m in mods):
        return {}, (f'{bad} ("modules" {rule}; got the names alone, {mods!r:.80}, as a record '
                    "from before content hashes: `pip install -e .` rebuilds it)")  # fmt: skip
    if not isinstance(mods, dict) or not mods or not set(mods) <= {MODULE, WIDE}:
        return {}, f'{bad} ("modules" {rule}, of {MODULE} and {WIDE}; got {mods!r:.80})'
    out = {}
    for name in (WIDE, MODULE):
        if name not in mods:
            continue
        m = mods[name]
        file = m.get("file") if isinstance(m, dict) else None
        sha = m.get("sha256") if isinstance(m, dict) else None
        if not (isinstance(file, str) and Path(file).name == file and file.startswith(name + ".")
                and file.endswith(tuple(EXTENSION_SUFFIXES)) and isinstance(sha, str)
                and len(sha) == 64 and set(sha) <= set("0123456789abcdef")):  # fmt: skip
            return {}, f'{bad} ("modules" {rule}; got {name}: {m!r:.120})'
        out[name] = (file, sha)
    return out, ""


def _import(files: dict) -> tuple[list, str]:
    """The modules ``files`` (name -> (file, sha256), beside :data:`STAMP`), each loaded
    only once its content hash is the recorded one; or [] and why not."""
    import importlib.util

    for file, sha in files.values():
        path = STAMP.parent / file
        try:
            got = digest(path)
        except OSError as e:
            return [], f"{file} does not read ({e.strerror or e})"
        if got != sha:
            return [], (f"{file} does not match its record ({STAMP.name}: sha256 {sha[:12]}..., "
                        f"the file {got[:12]}...): changed since the build")  # fmt: skip
    modules = []
    for name, (file, _) in files.items():
        try:
            spec = importlib.util.spec_from_file_location(f"{__package__}.{name}",
                                                          STAMP.parent / file)  # fmt: skip
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            sys.modules[spec.name] = module
        except ImportError as e:
            return [], f"a module does not load ({e})"
        modules.append(module)
    return modules, ""


def _load() -> list:
    """The extension modules usable here, the wide one first (empty where none is); and
    why not (cached). One line on stderr where the record or a module is damaged."""
    if "modules" not in _STATE:
        modules, why, damaged, text = [], "", False, None
        try:
            text = None if os.environ.get("FOURWS_AOT", "1") == "0" else STAMP.read_text()
        except OSError:
            why = f"not built ({STAMP.name} absent: `pip install -e .` builds it)"
        if text is None and not why:
            why = "turned off (FOURWS_AOT=0)"
        elif text is not None:
            try:
                built = json.loads(text)
            except ValueError as e:
                built, why = None, f"invalid record {STAMP.name} (not JSON: {e})"
            now = record() if isinstance(built, dict) else {}
            diff = [k for k in now if built.get(k) != now[k]]
            if diff:  # (a build of other sources, say: no module of it is read)
                why = (f"built from other {', '.join(diff)} than this process's "
                       "(`pip install -e .` rebuilds it)")  # fmt: skip
            else:
                files, why = _module_files(built) if not why else ({}, why)
                modules, why = _import(files) if files else ([], why)
                damaged = not modules
        _STATE["modules"], _STATE["why"] = modules, why
        if damaged:
            print(f"fourws-gym: {status()}", file=sys.stderr, flush=True)
    return _STATE["modules"]


def status() -> str:
    """One line: whether the entries run ahead-of-time compiled code here, or why not."""
    modules = _load()
    if modules:
        wide = any(m.__name__.endswith(WIDE) for m in modules)
        return (f"ahead-of-time compiled entries in use ({len(EXPORTS)} entries"
                + ("; the SIMD step in 512-bit vectors)" if wide else ")"))  # fmt: skip
    return f"ahead-of-time compiled entries not in use: {_STATE['why']}; numba compiles them"


def entry(dispatcher):
    """The ahead-of-time compiled form of the numba dispatcher ``dispatcher`` where it is
    one of :data:`EXPORTS` and the build is usable here (module docstring), else
    ``dispatcher`` itself. The two take the same arguments and give the same bits."""
    py = getattr(dispatcher, "py_func", None)
    if py is None or (py.__module__, py.__name__) not in EXPORTS:
        return dispatcher
    for module in _load():
        fn = getattr(module, py.__name__, None)
        if fn is not None:
            return fn
    return dispatcher


def _wide_cpu() -> bool:
    """Whether this CPU has 512-bit vectors (AVX-512) for :data:`WIDE` to prefer."""
    import llvmlite.binding as ll

    return "+avx512f" in ll.get_host_cpu_features().flatten().split(",")


def build(out_dir: str | os.PathLike, name: str = MODULE) -> Path:
    """Compile the exports of module ``name`` (:data:`MODULE`: all of :data:`EXPORTS`;
    :data:`WIDE`: :data:`WIDE_EXPORTS`) ahead of time into ``out_dir``, for this machine's
    CPU with the features numba's JIT uses in this process (for :data:`WIDE`, a process
    started with ``NUMBA_CPU_FEATURES`` set to them plus :data:`WIDE_FEATURES`: :func:`main`
    does it). Takes a minute or two on 2 cores; numba's pycc needs a C compiler."""
    import importlib
    import tempfile

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _pycc_settings() as (CC, options):
        from . import cache

        cache.prepare()  # (what the JIT's first compile does: the Magic Formula's signature)
        sigs = _signatures()
        cc = CC(name)
        cc.target_cpu = "host"
        for module, fn in WIDE_EXPORTS if name == WIDE else EXPORTS:
            dispatcher = getattr(importlib.import_module(module), fn)
            options[dispatcher.py_func] = dispatcher, (module, fn) in NOGIL
            cc.export(fn, sigs[EXPORTS[module, fn]])(dispatcher.py_func)
        with tempfile.TemporaryDirectory() as tmp:
            cc.output_dir = tmp
            cc.compile()
            (built,) = Path(tmp).glob(f"{name}.*")
            target = out / (name + EXTENSION_SUFFIXES[0])  # (the name the record gives it)
            built.replace(target)
    return target


def export_flags(pycc_flags, dispatcher, nogil: bool):
    """The compiler flags of the export of numba's ``dispatcher``: its own (those its JIT
    compile uses: the error model, ``fastmath``, numba's reference counting off where its
    ``njit`` turns it off), pycc's for the build itself (``pycc_flags``: no machine code
    yet, the Python wrappers), and ``release_gil`` where ``nogil``."""
    flags = type(pycc_flags)()
    for name in ("no_compile", "no_cpython_wrapper", "no_cfunc_wrapper"):
        setattr(flags, name, getattr(pycc_flags, name))
    return dispatcher.targetdescr.options.parse_as_flags(
        flags, dict(dispatcher.targetoptions, nogil=nogil))  # fmt: skip


@contextlib.contextmanager
def _pycc_settings():
    """numba's ``pycc.CC`` and a dict ``options``, set for the build while inside (numba's
    own settings restored on the way out, so nothing outlives the build): the JIT's exact CPU
    features (pycc targets the CPU model's default features), and each export compiled with
    :func:`export_flags` (``options[py_func]`` is its dispatcher and whether it releases the
    GIL: :func:`build` fills it) in place of pycc's one set of flags for all (the Python
    error model, and numba's reference counting on: a meminfo allocated per array argument
    and increfs in the entry). With both, the JIT and pycc generate the same code, the same
    bits. numba has no public switch for either."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending deprecation notice
        import numba.pycc.compiler as pycc_compiler
        from numba.core.codegen import AOTCPUCodegen
        from numba.pycc import CC

    features, compile_extra = AOTCPUCodegen._customize_tm_features, pycc_compiler.compile_extra
    options: dict = {}

    def compile_export(typingctx, targetctx, func, args, return_type, flags, locals, **kwargs):
        return compile_extra(typingctx, targetctx, func, args, return_type,
                             export_flags(flags, *options[func]), locals, **kwargs)  # fmt: skip

    AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()
    pycc_compiler.compile_extra = compile_export
    try:
        yield CC, options
    finally:
        AOTCPUCodegen._customize_tm_features = features
        pycc_compiler.compile_extra = compile_extra


def main(argv: list[str]) -> int:
    """``python fourws_gym/compiled/aot.py OUT_DIR``: :data:`MODULE`, then on a CPU with AVX-512
    :data:`WIDE` (in a process of its own: ``--wide``), then their record, without importing
    the package's envs (the build environment has numba and numpy alone); nothing where
    ``OUT_DIR`` holds a build from these sources with this compiler, for this CPU."""
    wide = argv[:1] == ["--wide"]
    argv = argv[1:] if wide else argv
    if len(argv) != 1:
        print("usage: python fourws_gym/compiled/aot.py [--wide] OUT_DIR", file=sys.stderr)
        return 2
    import subprocess
    import time

    out = Path(argv[0])
    if wide:
        build(out, WIDE)
        return 0
    names = [MODULE, WIDE] if _wide_cpu() else [MODULE]
    want = record()
    try:
        old = json.loads((out / STAMP.name).read_text())
        files, why = _module_files(old)
        up_to_date = not why and {k: old.get(k) for k in want} == want and set(files) == set(
            names) and all(digest(out / f) == sha for f, sha in files.values())  # fmt: skip
    except (OSError, ValueError):
        up_to_date = False
    if up_to_date:  # (a reinstall, or another environment with this numba, on this CPU)
        print(f"fourws-gym: {', '.join(names)} up to date (built from these sources, this "
              "numba, for this CPU)")  # fmt: skip
        return 0
    t0 = time.perf_counter()
    (out / STAMP.name).unlink(missing_ok=True)  # (no record of the old modules, meanwhile)
    build(out, MODULE)
    if WIDE in names:
        env = dict(os.environ, NUMBA_CPU_FEATURES=want["features"] + WIDE_FEATURES)
        subprocess.run([sys.executable, __file__, "--wide", str(out)], env=env, check=True)
    suffix = EXTENSION_SUFFIXES[0]  # (build's)
    want["modules"] = {n: {"file": n + suffix, "sha256": digest(out / (n + suffix))}
                       for n in names}  # fmt: skip
    tmp = out / (STAMP.name + ".tmp")
    tmp.write_text(json.dumps(want, indent=1))
    tmp.replace(out / STAMP.name)
    print(f"fourws-gym: built {', '.join(names)} ({len(EXPORTS)} entries) in "
          f"{time.perf_counter() - t0:.0f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    # Run as a file: load the compiled modules without the package's __init__ (which
    # imports gymnasium): the package and its envs as bare namespaces over their folders.
    import types

    root = _HERE.parent
    for name, folder in (("fourws_gym", root), ("fourws_gym.envs", root / "envs"),
                         ("fourws_gym.compiled", _HERE)):  # fmt: skip
        mod = types.ModuleType(name)
        mod.__path__ = [str(folder)]
        sys.modules[name] = mod
    from fourws_gym.compiled import aot, cache

    with cache.quiet():  # (no first-compile notices: the build says what it builds)
        sys.exit(aot.main(sys.argv[1:]))
