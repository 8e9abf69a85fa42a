"""The first-run notice: each compiled entry says, once, when it has no cached machine code."""

import os

import gymnasium as gym
import numba as nb
import numpy as np

import fourws_gym  # noqa: F401  (registers the envs)
from fourws_gym.compiled import cache as _cache
from fourws_gym.envs import task


@nb.njit(cache=True)
def _never_called(x):  # (never compiled: no cached machine code anywhere)
    return x + 1


def test_an_uncompiled_entry_says_so_once(capsys):
    assert _cache.first_compile_notice(_never_called, "the test's function", 7)
    err = capsys.readouterr().err
    assert err == ("fourws-gym: compiling the test's function for this machine (first run "
                   "only; about 7 s on 2 cores)...\n")  # fmt: skip
    assert not _cache.first_compile_notice(_never_called, "the test's function", 7)
    assert capsys.readouterr().err == ""
    assert not _never_called.signatures  # it only looked


def test_a_compiled_or_cached_entry_is_silent(capsys, numba_only):
    env = gym.make("FourWS-Curve-v0").unwrapped
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    capsys.readouterr()
    step = env.compiled_entries()["reset"]
    assert step is task.env_step_info_mf
    assert not _cache.first_compile_notice(step, "the env's step", 20)
    gym.make("FourWS-Curve-v0")  # the env's own check, on its entry
    assert capsys.readouterr().err == ""
    # where the notice looks: the index file numba wrote (or loaded) for the entry
    assert os.path.exists(step._cache._cache_file._index_path)


@nb.njit(cache=True)
def _never_called_either(x):  # (as _never_called)
    return x - 1


def test_is_compiled_and_quiet(capsys, numba_only):
    assert not _cache.is_compiled(_never_called_either)
    with _cache.quiet():  # (an env built only to ask which entries it runs)
        assert not _cache.first_compile_notice(_never_called_either, "the test's function", 7)
        with _cache.quiet():
            pass
        assert not _cache.first_compile_notice(_never_called_either, "the test's function", 7)
    assert capsys.readouterr().err == ""
    assert _cache.first_compile_notice(_never_called_either, "the test's function", 7)
    assert "compiling the test's function" in capsys.readouterr().err
    env = gym.make("FourWS-Curve-v0").unwrapped
    env.reset(seed=0)
    assert _cache.is_compiled(env.compiled_entries()["reset"])
    assert env.pending_compiles() == {}
