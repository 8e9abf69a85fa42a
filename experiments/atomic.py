"""Result files written whole or not at all.

Every file a ``fourws`` command leaves as a result (models, statistics, records, tables) is
written by :func:`write` to a temporary file in the destination's folder, flushed and
fsynced, then renamed over the destination with :func:`os.replace` (atomic on POSIX and
Windows within one file system), and the folder is fsynced. A kill at any moment leaves
either the old file or the new one, never a truncated one; what may be left is a
temporary file named ``.<name>.<random>.tmp`` (:data:`TEMP_GLOB`), which no reader takes
for a result. Ctrl-C and SIGTERM wait for a write to end (:func:`experiments.checks.signals_held`):
raised inside a writer (torch's zip writer), they could break it with an error of its own.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from experiments.checks import signals_held

#: The names of the temporary files :func:`write` may leave behind after a kill.
TEMP_GLOB = ".*.tmp"


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # a platform without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write(path: str | Path, fill: Callable[[IO[bytes]], Any]) -> Path:
    """Write ``path`` atomically: ``fill(f)`` writes the content to ``f`` (a binary file
    opened in ``path``'s folder), which then replaces ``path``. On an exception in ``fill``
    the temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    with signals_held():  # (a Ctrl-C or SIGTERM in a writer, e.g. torch's, can break it)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            os.chmod(tmp, 0o666 & ~_umask())  # (mkstemp's 0600): the mode open() would give
            with os.fdopen(fd, "wb") as f:
                fill(f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _fsync_dir(path.parent)
    return path


def write_bytes(path: str | Path, data: bytes) -> Path:
    return write(path, lambda f: f.write(data))


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode())


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def write_json(path: str | Path, obj: Any) -> Path:
    """``obj`` as indented JSON, a NaN or an infinity written as ``null`` (JSON has
    neither)."""
    return write_text(path, json.dumps(_finite(obj), indent=2, allow_nan=False))


def write_pickle(path: str | Path, obj: Any) -> Path:
    return write(path, lambda f: pickle.dump(obj, f))


def save_model(model, path: str | Path) -> Path:
    """An SB3 (or SBX) model's ``save`` into ``path``, atomically."""
    return write(path, model.save)


def copy(src: str | Path, dst: str | Path) -> Path:
    """Copy the file ``src`` to ``dst`` atomically."""
    with open(src, "rb") as s:
        return write(dst, lambda f: shutil.copyfileobj(s, f))


def move_into(tmp: str | Path, path: str | Path) -> Path:
    """Rename the finished file ``tmp`` (in ``path``'s folder) over ``path``, after an
    fsync of its content: for files that a library writes itself (``np.savez``)."""
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(Path(path).parent)
    return Path(path)
