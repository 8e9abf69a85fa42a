"""Which machine code runs: the one home of the package's compiled-code machinery.

- :mod:`fourws_gym.compiled.stepper`: the :class:`~fourws_gym.compiled.stepper.Stepper` of
  an env's cars (the Magic Formula or the generic form of each entry, ahead-of-time or
  numba's JIT, SIMD blocks, threads or car by car), the course builder's and
  :func:`fourws_gym.simulate`'s entries, compiling ahead and the first-compile notices;
- :mod:`fourws_gym.compiled.aot`: the ahead-of-time build of the install and its record;
- :mod:`fourws_gym.compiled.cache`: numba's cache of the compiled modules (the stale-cache
  guard, the first compile's preparations, the in-memory fallback).

The compiled code itself lives in :mod:`fourws_gym.kernel` (the physics),
:mod:`fourws_gym.tires`, :mod:`fourws_gym.fastmath`, :mod:`fourws_gym.envs.path` and
:mod:`fourws_gym.envs.task` (the task).
"""
