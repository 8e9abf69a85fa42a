"""Ahead-of-time compiled entries: the compiled entries of the envs and of ``simulate``,
built into an extension module by the install, so that a first run does not compile.

numba compiles a kernel on its first call (``cache=True`` keeps the machine code for later
processes): on these machines 20-25 s before the first ``env.step`` of a fresh install.
The install (``pip install -e .``: ``setup.py`` runs this file) compiles the entries of
:data:`EXPORTS` ahead of time with numba's ``pycc`` into ``fourws_gym/_aot*.so``, for this
machine's CPU, and writes beside it what it was built from (``_aot.json``: the compiled
modules' source hashes, the numba, llvmlite, numpy and Python versions, the CPU name and
features, numba's code-generation settings).

:func:`entry` returns the ahead-of-time function in place of a numba dispatcher where
that record equals this process's (:func:`record`): the same sources, compiler and target
give the same LLVM input and the same code generation, hence the same bits
(``tests/test_aot.py`` compares every export with its dispatcher over whole episodes).
Anywhere else (an edited source, another numba, another CPU, a build that failed, or
``FOURWS_AOT=0``) it returns the dispatcher, which compiles on its first call as before;
:func:`status` says which and why.

Not exported: the threaded SIMD step (``parallel=True`` needs numba's threading layer,
which ``pycc`` does not build in), which compiles on its first call.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
#: The record of what the extension module was built from, beside it.
STAMP = _ROOT / "_aot.json"
#: The extension module's name (``fourws_gym._aot``).
MODULE = "_aot"


#: The exported entries, (module, function) -> the kind of its signature
#: (:func:`_signatures`). Each is exported under its function's name.
EXPORTS = {
    ("fourws_gym.envs.core", "env_step_info"): "step_info",
    ("fourws_gym.envs.core", "env_step_info_mf"): "step_info",
    ("fourws_gym.envs.core", "env_step_batch"): "batch",
    ("fourws_gym.envs.core", "env_step_batch_mf"): "batch",
    ("fourws_gym.envs.core", "env_step_blocks"): "blocks",
    ("fourws_gym.envs.core", "env_run"): "run",
    ("fourws_gym.envs.core", "env_run_mf"): "run",
    ("fourws_gym.envs.path", "build_path"): "path",
    ("fourws_gym.kernel", "integrate"): "integrate",
}


def _signatures() -> dict:
    """The numba signature of each kind of :data:`EXPORTS`: the argument types the package's
    callers pass (its own buffers; ``tests/test_aot.py`` checks them on real calls)."""
    from numba import types as t

    from .envs.core import INFO_FIELDS

    f8, f4, i8 = t.float64, t.float32, t.int64

    def arr(dtype, ndim):
        return t.Array(dtype, ndim, "C")

    # B, C, PATH, P, W, out, obs (fourws_gym.envs.core: one car's rows and work arrays)
    car = (arr(f8, 1), arr(f8, 1), arr(f8, 2), arr(f8, 1), arr(f8, 2), arr(f8, 1), arr(f4, 1))
    cars = (arr(f8, 2), arr(f8, 1), arr(f8, 3), arr(f8, 1))  # BB, C, PATHS, P: a vector env
    run = t.Tuple((i8, f8, f8, f8))  # steps, min F_yx, sum F_yx, max |beta|
    return {
        "step_info": t.UniTuple(f8, len(INFO_FIELDS))(*car, f8, f8, t.boolean),
        "batch": t.none(*cars, arr(f8, 2), arr(f8, 1), arr(f4, 2), arr(f8, 2)),  # W out OBS ACT
        "blocks": t.none(*cars, arr(f8, 2), arr(f8, 2), arr(f4, 2), arr(f8, 2)),  # ZZ OUTS ..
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

    from ._cache import _digests

    cfg = numba.config
    return {
        "sources": _digests(),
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


def _load():
    """The extension module where it is usable here, else None; and why (cached)."""
    if "module" not in _STATE:
        module, why = None, ""
        if os.environ.get("FOURWS_AOT", "1") == "0":
            why = "turned off (FOURWS_AOT=0)"
        else:
            try:
                built = json.loads(STAMP.read_text())
            except (OSError, ValueError):
                built = None
            if built is None:
                why = f"not built ({STAMP.name} absent: `pip install -e .` builds it)"
            else:
                now = record()
                diff = [k for k in now if built.get(k) != now[k]]
                if diff:
                    why = (f"built from other {', '.join(diff)} than this process's "
                           "(`pip install -e .` rebuilds it)")  # fmt: skip
                else:
                    try:
                        import importlib

                        module = importlib.import_module(f"{__package__}.{MODULE}")
                    except ImportError as e:
                        why = f"its module does not load ({e})"
        _STATE["module"], _STATE["why"] = module, why
    return _STATE["module"]


def status() -> str:
    """One line: whether the entries run ahead-of-time compiled code here, or why not."""
    if _load() is not None:
        return f"ahead-of-time compiled entries in use ({len(EXPORTS)} entries)"
    return f"ahead-of-time compiled entries not in use: {_STATE['why']}; numba compiles them"


def entry(dispatcher):
    """The ahead-of-time compiled form of the numba dispatcher ``dispatcher`` where it is
    one of :data:`EXPORTS` and the build is usable here (module docstring), else
    ``dispatcher`` itself. The two take the same arguments and give the same bits."""
    py = getattr(dispatcher, "py_func", None)
    if py is None or (py.__module__, py.__name__) not in EXPORTS:
        return dispatcher
    module = _load()
    return dispatcher if module is None else getattr(module, py.__name__)


def build(out_dir: str | os.PathLike) -> Path:
    """Compile :data:`EXPORTS` ahead of time into ``out_dir`` (the extension module and its
    record, :data:`STAMP`'s name), for this machine's CPU with the JIT's exact features.
    Takes a few minutes on 2 cores; numba's pycc needs a C compiler."""
    import importlib
    import tempfile
    import warnings

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending deprecation notice
        from numba.core.codegen import AOTCPUCodegen
        from numba.pycc import CC

    # pycc targets the CPU model's default features; the JIT uses the host's exact list.
    # Build with the JIT's, so that both generate the same code (the same bits).
    AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()
    sigs = _signatures()
    cc = CC(MODULE)
    cc.target_cpu = "host"
    for (module, name), kind in EXPORTS.items():
        cc.export(name, sigs[kind])(getattr(importlib.import_module(module), name).py_func)
    with tempfile.TemporaryDirectory() as tmp:
        cc.output_dir = tmp
        cc.compile()
        (built,) = Path(tmp).glob(f"{MODULE}*")
        target = out / built.name
        (out / STAMP.name).unlink(missing_ok=True)  # (no record of the old module, then)
        built.replace(target)
    (out / STAMP.name).write_text(json.dumps(record(), indent=1))
    return target


def _main(argv: list[str]) -> int:
    """``python fourws_gym/aot.py OUT_DIR``: :func:`build` without importing the package's
    envs (the build environment has numba and numpy alone); nothing where ``OUT_DIR``
    holds a build from these sources with this compiler, for this CPU."""
    if len(argv) != 1:
        print("usage: python fourws_gym/aot.py OUT_DIR", file=sys.stderr)
        return 2
    import time

    out = Path(argv[0])
    try:
        up_to_date = json.loads((out / STAMP.name).read_text()) == record() and any(
            out.glob(f"{MODULE}.*.so")
        )
    except (OSError, ValueError):
        up_to_date = False
    if up_to_date:  # (a reinstall, or another environment with this numba, on this CPU)
        print(f"fourws-gym: {MODULE} is up to date (built from these sources, this numba, "
              "for this CPU)")  # fmt: skip
        return 0
    t0 = time.perf_counter()
    path = build(out)
    print(f"fourws-gym: built {path.name} ({len(EXPORTS)} entries) in "
          f"{time.perf_counter() - t0:.0f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    # Run as a file: load the compiled modules without the package's __init__ (which
    # imports gymnasium): the package and its envs as bare namespaces over their folders.
    import types

    for name, folder in (("fourws_gym", _ROOT), ("fourws_gym.envs", _ROOT / "envs")):
        mod = types.ModuleType(name)
        mod.__path__ = [str(folder)]
        sys.modules[name] = mod
    from fourws_gym import aot

    sys.exit(aot._main(sys.argv[1:]))
