"""Argument checks shared by the ``fourws`` sub-commands.

Bad command-line input ends in one line on stderr and exit status 2, as argparse's own
errors do: argparse types for counts (:func:`int_at_least`), :func:`usage_error` for what
only the sub-command can check (keys of ``--hyperparams``, files, folders).
:func:`guarded` runs a sub-command: a :class:`CommandFailed` (a fault that is not a usage
error, such as a worker process that died) ends in one line and status 1; Ctrl-C
(SIGINT) and SIGTERM end it in one line and status 128 + the signal's number (130, 143),
after the sub-command's own clean-up.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn


class CommandFailed(Exception):
    """A sub-command's fault that is not the user's input: one line, exit status 1."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is (as Ctrl-C raises KeyboardInterrupt), so that
    the same clean-up runs."""

    signum = signal.SIGTERM


#: The signals a guarded sub-command received. Python drops an exception raised where it
#: cannot propagate (a weakref callback, a ``__del__``): a Ctrl-C that lands there is
#: printed as "Exception ignored" and lost, so long loops ask :func:`check_interrupted`.
_RECEIVED: list[int] = []


def _on_sigint(signum, frame):
    _RECEIVED.append(signum)
    raise KeyboardInterrupt


def _on_sigterm(signum, frame):
    _RECEIVED.append(signum)
    raise Terminated()


def check_interrupted() -> None:
    """Raise KeyboardInterrupt (:class:`Terminated` for SIGTERM) if the guarded sub-command
    received Ctrl-C or SIGTERM: for the loops of long commands (a training's callback), so
    that a signal whose first exception Python dropped still ends the command."""
    if _RECEIVED:
        raise Terminated() if _RECEIVED[-1] == signal.SIGTERM else KeyboardInterrupt()


@contextmanager
def signals_held() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) and SIGTERM for the block, and raise the last one received at its
    end, through the handler that was in place: for a step that a signal must not cut in
    two, such as starting a worker process (cut after the fork server forked it and before
    this process learned its pid, the worker would be nobody's to stop). In a thread other
    than the main one (where signal handlers cannot be set) the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda signum, frame: got.append(signum)) for s in sigs}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        if got:
            signal.raise_signal(got[-1])


def _quiet_unraisable(hook):
    """``sys.unraisablehook`` that drops the KeyboardInterrupt of a signal (recorded in
    :data:`_RECEIVED`, acted on by :func:`check_interrupted`) instead of printing it as an
    "Exception ignored" traceback; everything else goes to ``hook``."""

    def unraisable(info):
        if isinstance(info.exc_value, KeyboardInterrupt) and _RECEIVED:
            return
        hook(info)

    return unraisable


def _interrupted_line(e: BaseException | None, signum: int) -> int:
    name = signal.Signals(signum).name
    print(f"fourws: interrupted ({name})" + (f"; {e}" if e is not None and str(e) else ""),
          file=sys.stderr)  # fmt: skip
    return 128 + int(signum)


def guarded(fn: Callable[[Any], Any], args: Any) -> int:
    """``fn(args)``'s exit status, with the faults of a sub-command turned into one line on
    stderr (see the module docstring). SIGTERM raises :class:`Terminated` while ``fn``
    runs (in the main thread)."""
    main = threading.current_thread() is threading.main_thread()
    _RECEIVED.clear()
    old_hook = sys.unraisablehook
    sys.unraisablehook = _quiet_unraisable(old_hook)
    if main:
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
        old_int = signal.signal(signal.SIGINT, _on_sigint)
    try:
        code = int(fn(args) or 0)
        if _RECEIVED:  # (a signal whose exception Python dropped, and nothing asked after)
            return _interrupted_line(None, _RECEIVED[-1])
        return code
    except KeyboardInterrupt as e:
        if main:  # the command is ending: a second Ctrl-C during its clean-up changes nothing
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            old_int = signal.SIG_IGN
        return _interrupted_line(e, getattr(e, "signum", signal.SIGINT))
    except CommandFailed as e:
        print(f"fourws: error: {e}", file=sys.stderr)
        return 1
    finally:
        _RECEIVED.clear()  # (what the command received ends with it)
        sys.unraisablehook = old_hook
        if main:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if old_term is None else old_term)
            signal.signal(signal.SIGINT, signal.default_int_handler if old_int is None
                          else old_int)  # fmt: skip


def usage_error(message: str) -> NoReturn:
    """Print ``fourws: error: message`` on stderr and exit with status 2 (argparse's)."""
    print(f"fourws: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def int_at_least(minimum: int, below: int | None = None):
    """An argparse ``type``: an integer >= ``minimum`` (and < ``below``), else argparse's
    one-line error ``argument --flag: must be an integer > 0, got '-5'``."""
    if below is not None:
        rule = f"in [{minimum}, {below})"
    else:
        rule = "> 0" if minimum == 1 else f">= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum or (below is not None and value >= below):
            raise argparse.ArgumentTypeError(f"must be an integer {rule}, got {text!r}")
        return value

    parse.__name__ = f"integer {rule}"
    return parse


positive_int = int_at_least(1)
nonnegative_int = int_at_least(0)


def output_dir(path: str | Path, flag: str = "--out") -> Path:
    """Create the output folder ``path`` now (before any long computation) or fail."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        usage_error(f"{flag} {path}: is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        usage_error(f"{flag} {path}: cannot create this folder ({e.strerror or e})")
    return p


def read_text(path: str | Path, flag: str) -> str:
    """The text of the file ``path`` given by ``flag``, or a usage error naming it."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        usage_error(f"{flag} {path}: no such file")
    except IsADirectoryError:
        usage_error(f"{flag} {path}: is a folder, not a file")
    except (OSError, UnicodeDecodeError) as e:
        usage_error(f"{flag} {path}: cannot read it ({e})")
