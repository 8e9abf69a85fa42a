"""numba's cache of the package (fourws_gym.compiled.cache): importing the package compiles and
deletes nothing; the stale-cache guard acts at the first compile, in the directory numba
caches in (NUMBA_CACHE_DIR included); with no writable cache anywhere it compiles in memory.

Each test runs a copy of the package in a subprocess, with a cache of its own."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from numba.core.caching import UserProvidedCacheLocator

import fourws_gym
from fourws_gym.compiled import cache as _cache

PKG = Path(fourws_gym.__file__).resolve().parent
#: One Magic Formula wheel of the reference car, through the kernel (kernel.py inlines the
#: tyre of tires.py): its lateral force F.
WHEEL = """
import fourws_gym as F, fourws_gym.kernel as K
P = K.pack_params(F.VehicleParams.reference())
print(repr(K._wheel(P, 0, False, 0.5, 0.1, 20.0, 0.02, 0.0, 0.0, 100.0, 100.0, 1.0)[2]))
"""


@pytest.fixture
def copy(tmp_path):
    """A copy of the package's sources (no caches, no ahead-of-time build) under tmp_path."""
    dst = tmp_path / "src" / "fourws_gym"
    shutil.copytree(PKG, dst, ignore=shutil.ignore_patterns("__pycache__", "_aot*"))
    return dst


def _run(code, copy, **env):
    """``python -c code`` on the copy (numba's JIT alone), with ``env`` set."""
    base = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    env = {**base, "FOURWS_AOT": "0", "PYTHONPATH": str(copy.parent), **env}
    done = subprocess.run([sys.executable, "-c", code], cwd=copy.parent, env=env,
                          capture_output=True, text=True, timeout=900)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done


def _numba_dir(cache_dir, source):
    """Where numba caches the functions of ``source`` under NUMBA_CACHE_DIR=cache_dir."""
    return Path(cache_dir) / UserProvidedCacheLocator.get_suitable_cache_subpath(str(source))


def test_importing_the_package_compiles_and_deletes_nothing(copy, tmp_path):
    cache = tmp_path / "cache"
    stale = {}
    for name in ("tires.py", "kernel.py", "envs/task.py"):  # cached code of no sources' hash
        folder = _numba_dir(cache, copy / name)
        folder.mkdir(parents=True, exist_ok=True)
        stale[name] = folder / f"{Path(name).stem}.planted-1.py311.nbi"
        stale[name].write_bytes(b"stale")
    code = """
import json, sys
from numba.core.dispatcher import Dispatcher
import fourws_gym
from fourws_gym import fastmath, kernel, tires
from fourws_gym.compiled import cache as _cache
from fourws_gym.envs import path, task
mods = (fastmath, tires, kernel, task, path)
every = [v for m in mods for v in vars(m).values() if isinstance(v, Dispatcher)]
print(json.dumps({"dispatchers": len(every), "compiled": [d.__name__ for d in every
                  if d.signatures], "dirs": _cache.cache_dirs()}))
"""
    out = json.loads(_run(code, copy, NUMBA_CACHE_DIR=str(cache)).stdout)
    assert out["dispatchers"] > 40 and out["compiled"] == []
    assert all(f.exists() for f in stale.values())  # (import deleted nothing)
    assert out["dirs"] == {
        str(_numba_dir(cache, copy / "tires.py")): ["fastmath.py", "kernel.py", "tires.py"],
        str(_numba_dir(cache, copy / "envs/task.py")): ["envs/path.py", "envs/task.py"],
    }
    assert not list(copy.rglob("*.nbi"))  # (nothing beside the sources: numba's cache dir)


def test_an_edit_of_a_callee_recompiles_its_callers_in_numba_cache_dir(copy, tmp_path):
    """The guard under NUMBA_CACHE_DIR: after a semantic edit of tires.py, the kernel's
    cached wheel (which inlines the tyre) is recompiled; the guard ran at the first compile
    (a planted stale file goes then, not at import)."""
    cache = tmp_path / "cache"
    kdir = _numba_dir(cache, copy / "kernel.py")
    kdir.mkdir(parents=True)
    planted = kdir / "kernel.planted-1.py311.nbi"
    planted.write_bytes(b"stale")
    check = (f"\nimport pathlib; assert not pathlib.Path({str(planted)!r}).exists()\n"
             "assert K._wheel.stats.cache_misses or K._wheel.stats.cache_hits\n")  # fmt: skip
    env = {"NUMBA_CACHE_DIR": str(cache)}
    f1 = float(_run(WHEEL + check, copy, **env).stdout)
    assert abs(f1) > 100.0  # (the wheel's force, N)
    assert json.loads((kdir / _cache.STAMP_NAME).read_text()).keys() == {
        "fastmath.py", "kernel.py", "tires.py"}  # fmt: skip
    src = (copy / "tires.py").read_text()
    old = "    return (F if on else 0.0), (dF if on else 0.0)\n"
    assert src.count(old) == 1
    (copy / "tires.py").write_text(src.replace(old, old.replace("(F if", "(2.0 * F if")))
    f2 = float(_run(WHEEL, copy, **env).stdout)
    assert f2 == pytest.approx(2.0 * f1, rel=1e-12)
    hits = WHEEL + "print(dict(K._wheel.stats.cache_hits), dict(K._wheel.stats.cache_misses))\n"
    again = _run(hits, copy, **env).stdout.splitlines()
    assert float(again[0]) == f2 and again[1].endswith("{}")  # (loaded, not compiled)
    assert not list(copy.rglob("*.nbi"))


def test_with_no_writable_cache_the_package_compiles_in_memory(copy, tmp_path):
    """No cache directory numba can write (here: numba's own locators limited to
    NUMBA_CACHE_DIR's, a folder no one can create, as on a read-only install): the import
    works, the functions compile in memory, one line says so, nothing is written."""
    env = {"NUMBA_CACHE_LOCATOR_CLASSES": "UserProvidedCacheLocator",
           "NUMBA_CACHE_DIR": "/proc/fourws-gym-cache"}  # fmt: skip
    assert not Path("/proc/fourws-gym-cache").exists()
    code = WHEEL + "from fourws_gym.compiled import cache\nprint(cache.cache_dirs())\n"
    done = _run(code, copy, **env)
    force, dirs = done.stdout.splitlines()
    assert abs(float(force)) > 100.0 and dirs == "{}"
    assert done.stderr.count("fourws-gym: numba has no writable cache directory for "
                             "fourws_gym, fourws_gym/envs (a read-only install, no writable "
                             "NUMBA_CACHE_DIR): compiling in memory, in every process\n") == 1
    assert not list(tmp_path.rglob("*.nbi")) and not list(tmp_path.rglob("*.nbc"))
    assert not Path("/proc/fourws-gym-cache").exists()


#: A user's own cached function, in a module of its own, beside the package's.
USER = """
import json, sys
import numba
from numba.core.dispatcher import Dispatcher
before = dict(vars(Dispatcher)), numba.njit
import fourws_gym, fourws_gym.compiled.stepper, fourws_gym.envs.vector
import fourws_gym.kernel as K
P = K.pack_params(fourws_gym.VehicleParams.reference())
K._wheel(P, 0, False, 0.5, 0.1, 20.0, 0.02, 0.0, 0.0, 100.0, 100.0, 1.0)  # (the package's)
sys.path.insert(0, sys.argv[1])
import user_code
print(json.dumps({"unchanged": (dict(vars(Dispatcher)), numba.njit) == before,
                  "value": user_code.twice(21.0),
                  "hits": sum(user_code.twice.stats.cache_hits.values())}))
"""


def test_a_users_cached_function_caches_where_numba_puts_it(copy, tmp_path):
    """Importing the package changes nothing of numba (its Dispatcher class is as numba
    made it), and a user's own ``@njit(cache=True)`` function caches in numba's normal
    place (no NUMBA_CACHE_DIR: the ``__pycache__`` beside its source), from where numba
    alone loads it in the next process."""
    user = tmp_path / "user"
    user.mkdir()
    (user / "user_code.py").write_text(
        "import numba\n\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    base = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    done = subprocess.run([sys.executable, "-c", USER, str(user)], cwd=copy.parent,
                          env={**base, "FOURWS_AOT": "0", "PYTHONPATH": str(copy.parent)},
                          capture_output=True, text=True, timeout=900)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == {"unchanged": True, "value": 42.0, "hits": 0}
    assert len(list((user / "__pycache__").glob("user_code.twice-*.nbi"))) == 1
    assert list((copy / "__pycache__").glob("kernel.*.nbi"))  # (the package's: its own place)
    alone = ("import json, sys; sys.path.insert(0, sys.argv[1]); import user_code\n"
             "user_code.twice(1.0); print(sum(user_code.twice.stats.cache_hits.values()))")
    again = subprocess.run([sys.executable, "-c", alone, str(user)], env=base,
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert again.returncode == 0 and again.stdout.strip() == "1", again.stderr
