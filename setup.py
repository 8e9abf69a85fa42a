"""The install's one step beyond pyproject.toml: build the ahead-of-time compiled entries
(``fourws_gym/compiled/aot.py``) for this machine, so that a first run does not compile.

A failed build (no C compiler, say) leaves the package working: numba then compiles the
entries on their first call, as it does without the build. ``FOURWS_AOT=0`` skips it.

pip shows a build's output only with ``-v`` or when it fails, so the build's start and end
(what it does, how long) also go to the terminal (``/dev/tty``) where there is one.
"""

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


def say(msg: str) -> None:
    """``msg`` on stderr (pip's ``-v`` and its log) and, where stderr is not the terminal
    (pip captures it), on the terminal itself."""
    print(msg, file=sys.stderr, flush=True)
    if sys.stderr.isatty():
        return
    try:
        with open("/dev/tty", "w") as tty:  # (no terminal: CI, a pipe, a detached process)
            tty.write(f"\n{msg}\n")
    except OSError:
        pass


class BuildPyAOT(build_py):
    """``build_py``, then ``python fourws_gym/compiled/aot.py DIR``: into the sources for an
    editable install (where the package is imported from), else into the build tree."""

    def run(self):
        super().run()
        if os.environ.get("FOURWS_AOT", "1") == "0":
            return
        editable = getattr(self, "editable_mode", False)
        out = (ROOT if editable else Path(self.build_lib)) / "fourws_gym" / "compiled"
        say("fourws-gym: compiling the kernels ahead of time for this CPU (numba pycc, "
            "fourws_gym/compiled/aot.py): 1-2 min, nothing where they are up to date; "
            "FOURWS_AOT=0 skips it")  # fmt: skip
        t0 = time.monotonic()
        with tempfile.TemporaryDirectory() as cache:  # (numba's JIT cache: not the sources')
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            build = ROOT / "fourws_gym" / "compiled" / "aot.py"
            done = subprocess.run([sys.executable, str(build), str(out)], env=env, check=False)
        if done.returncode:
            say("fourws-gym: the ahead-of-time build failed (pip install -v shows why); numba "
                "compiles the kernels on first use instead")  # fmt: skip
        else:
            say(f"fourws-gym: ahead-of-time build done in {time.monotonic() - t0:.0f} s")


setup(cmdclass={"build_py": BuildPyAOT})
