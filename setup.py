"""The install's one step beyond pyproject.toml: build the ahead-of-time compiled entries
(``fourws_gym/aot.py``) for this machine, so that a first run does not compile.

A failed build (no C compiler, say) leaves the package working: numba then compiles the
entries on their first call, as it does without the build. ``FOURWS_AOT=0`` skips it.
"""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


class BuildPyAOT(build_py):
    """``build_py``, then ``python fourws_gym/aot.py DIR``: into the sources for an
    editable install (where the package is imported from), else into the build tree."""

    def run(self):
        super().run()
        if os.environ.get("FOURWS_AOT", "1") == "0":
            return
        editable = getattr(self, "editable_mode", False)
        out = ROOT / "fourws_gym" if editable else Path(self.build_lib) / "fourws_gym"
        print("fourws-gym: compiling the kernels ahead of time for this machine (1-2 min; "
              "nothing where they are up to date)",
              file=sys.stderr, flush=True)  # fmt: skip
        with tempfile.TemporaryDirectory() as cache:  # (numba's JIT cache: not the sources')
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            done = subprocess.run([sys.executable, str(ROOT / "fourws_gym" / "aot.py"), str(out)],
                                  env=env, check=False)  # fmt: skip
        if done.returncode:
            print("fourws-gym: the ahead-of-time build failed (see above); numba compiles the "
                  "kernels on first use instead", file=sys.stderr, flush=True)  # fmt: skip


setup(cmdclass={"build_py": BuildPyAOT})
