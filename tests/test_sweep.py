"""A sweep of bad input over every public entry point (complementing ``test_misuse.py`` and
the per-module tests, whose cases are not repeated here).

Each case of :data:`BAD` is (entry point, input, exception type, regex naming the field and
the rule); :data:`ACCEPTED` lists inputs that look odd but are legitimate, each with the
reason, and they must run and give finite results. The entry points are the functions of
:data:`ENTRIES`: the env's arguments and reset options, single and vector env actions, the
SB3 adapter, ``simulate`` / ``derivatives``, ``VehicleParams``, the tyres and ``.tir``
files, ``agents.box.minimize``, ``agents.load_policy`` and every ``fourws`` sub-command
(whose bad input must end in one line on stderr and exit status 2, raised here as
:class:`CLIError` with that line).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import re
import shlex
from collections.abc import Mapping
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym as F
from fourws_gym import CalspanTire, LinearTire, MagicFormulaTire
from fourws_gym.envs.curve import FourWSCurveEnv

REF = F.VehicleParams.reference()
MF = MagicFormulaTire.pacejka_205_60r15()
SHIPPED_TIR = Path(F.__file__).parent / "data" / "pacejka_205_60R15.tir"
GOOD_TIR = (Path(F.__file__).parent / "data" / "pacejka_205_60R15.tir").read_text()
ID = "FourWS-Curve-v0"


class CLIError(Exception):
    """A ``fourws`` command that exited with status 2; the message is its last stderr line."""


# --- entry points: each takes (input, tmp_path) and returns what it produced --------------
def _make(kw, _):
    env = gym.make(ID, **kw)
    out = [env.reset(seed=0)]
    out += [env.step(np.zeros(2)) for _ in range(3)]
    return out


def _reset(options, _):
    return gym.make(ID).reset(seed=0, options=options)


def _reset_seed(seed, _):
    return gym.make(ID).reset(seed=seed)


def _step(action, _):
    env = FourWSCurveEnv()
    env.reset(seed=0)
    return env.step(action)


def _vec(**kw):
    return gym.make_vec(ID, vectorization_mode="vector_entry_point", **{"num_envs": 2, **kw})


def _vec_make(kw, _):
    return _vec(**kw).reset(seed=0)


def _vec_step(actions, _):
    vec = _vec()
    vec.reset(seed=0)
    return vec.step(actions)


def _vec_reset(spec, _):
    seed, options = spec
    return _vec().reset(seed=seed, options=options)


def _native(kw, _):
    from fourws_gym.sb3 import NativeVecEnv

    return NativeVecEnv(**{"env": ID, "n_envs": 2, **kw}).reset()


def _native_call(call, _):
    from fourws_gym.sb3 import NativeVecEnv

    venv = NativeVecEnv(ID, n_envs=2, seed=0)
    venv.reset()
    return call(venv)


def _simulate(kw, _):
    return F.simulate(REF, **{"t_end": 0.5, **kw}).beta


def _derivatives(kw, _):
    kw = dict(kw)
    state = kw.pop("state", {})
    return F.derivatives(REF, state, **{"delta_f": 0.02, **kw})


def _params(kw, _):
    return dataclasses.replace(REF, **kw).C_F


def _tyre(call, _):
    return call()


def _tir(body, tmp_path):
    path = tmp_path / "t.tir"
    if isinstance(body, bytes):
        path.write_bytes(body)
    elif isinstance(body, str):
        path.write_text(body)
    else:  # a path relative to tmp_path
        path = tmp_path / body[0]
    return dataclasses.astuple(MagicFormulaTire.from_tir(path))


def _sumsq(x):
    return float(np.sum(x**2))


def _minimize(kw, _):
    from agents.box import minimize

    res = minimize(**{"fun": _sumsq, "bounds": [(-1.0, 1.0)] * 2, "seed": 0, **kw})
    return res.x, res.fun


ENVS = {
    "curve": lambda: gym.make(ID),
    "delta_r": lambda: gym.make(ID, action_mode="delta_r"),
    "cartpole": lambda: gym.make("CartPole-v1"),
    "vector": lambda: _vec(),
    "int": lambda: 5,
}


def _load_policy(spec, tmp_path):
    from agents import load_policy

    name, env = spec
    env = ENVS[env]()
    obs = np.zeros((16,), np.float32)
    pol = load_policy(str(name).format(tmp=tmp_path) if isinstance(name, str) else name, env)
    return pol.predict(obs if not hasattr(env, "num_envs") else np.zeros((2, 16), np.float32))[0]


#: A run's record as ``fourws train`` writes it (the fields --from-run --ship reads).
RUN_RECORD = {"command": "fourws train --algo ppo --seed 7", "algo": "ppo",
              "env_id": "FourWS-CurveRandom-v0", "seed": 7, "train_env_seed": 7000,
              "n_timesteps": 5, "n_envs": 1, "normalize": False, "env_kwargs": {},
              "eval_env_kwargs": {}, "hyperparams": {}, "versions": {}, "git_commit": None,
              "wall_time_s": 1.0, "steps_per_s": 5.0, "final_eval": {},
              "obs_normalization": None}  # fmt: skip


def _cli_files(tmp_path):
    import json

    (tmp_path / "corrupt.zip").write_bytes(b"not a zip")
    (tmp_path / "bad.yml").write_text("FourWS-CurveRandom-v0: [1,\n")
    (tmp_path / "other.yml").write_text("Other-v0:\n  n_steps: 8\n")
    (tmp_path / "a_file").write_text("x" * 200)
    (tmp_path / "project5.yml").write_text("FourWS-CurveRandom-v0: {n_steps: 8}\nfourws: 5\n")
    from agents.rl import pretrained_dir

    (tmp_path / "badstats").mkdir(exist_ok=True)
    (tmp_path / "badstats" / "m.zip").write_bytes((pretrained_dir() / "ppo_seed0.zip").read_bytes())
    (tmp_path / "badstats" / "m.json").write_text('{"algo": "ppo", "obs_normalization": '
                                                  '{"mean": [0]}}')  # fmt: skip
    norm = dict(RUN_RECORD, obs_normalization={"mean": [0.0] * 16, "var": [1.0] * 16,
                                               "clip_obs": 10.0, "epsilon": 1e-8})  # fmt: skip
    hidden = dict(RUN_RECORD, env_kwargs={"observe_mu": False})
    lane = {"env_id": "FourWS-LaneChangeRandom-v0"}
    for run, text in (("run_hidden", json.dumps(hidden)),
                      ("run_hidden_lc", json.dumps(dict(hidden, **lane))),
                      ("run_told_lc", json.dumps(dict(RUN_RECORD, **lane))),
                      ("run_nozip", "{}"), ("run_badjson", "{bad"), ("run_list", "[]"),
                      ("run_ok", json.dumps(RUN_RECORD)), ("run_ckpt", json.dumps(RUN_RECORD)),
                      ("run_badnpz", json.dumps(RUN_RECORD)), ("run_norm", json.dumps(norm)),
                      ("done", "{}")):  # fmt: skip
        (tmp_path / run).mkdir(exist_ok=True)
        (tmp_path / run / "run.json").write_text(text)
    for run in ("run_ckpt", "run_badnpz", "run_norm"):
        (tmp_path / run / "checkpoints").mkdir(exist_ok=True)
        (tmp_path / run / "checkpoints" / "ppo_5_steps.zip").write_bytes(b"PK")
    (tmp_path / "run_badnpz" / "evaluations.npz").write_bytes(b"not an npz")
    np.savez(tmp_path / "run_norm" / "evaluations.npz", timesteps=[5], results=[[1.0]],
             ep_lengths=[[3]])  # fmt: skip
    (tmp_path / "done" / "final_model.zip").write_bytes(b"PK")
    (tmp_path / "partial" / "checkpoints").mkdir(parents=True, exist_ok=True)
    (tmp_path / "partial" / "best_model.zip").write_bytes(b"PK")
    (tmp_path / "partial" / "notes.txt").write_text("the user's own file")


#: Put before a case's own train flags (the last occurrence wins): an input the command
#: accepts by mistake trains one rollout, not a whole run.
TRAIN_GUARD = ["--timesteps", "1", "--eval-episodes", "1", "--no-progress", "--no-tensorboard",
               "--out", "{tmp}/run"]  # fmt: skip


def _cli(argv, tmp_path):
    from experiments.cli import main

    _cli_files(tmp_path)
    if argv[:1] == ["train"]:
        argv = ["train", *TRAIN_GUARD, *argv[1:]]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            return main([a.format(tmp=tmp_path) for a in argv])
        except SystemExit as e:
            lines = err.getvalue().strip().splitlines()
            if e.code == 2 and lines:
                raise CLIError(lines[-1]) from None
            raise


ENTRIES = {f.__name__.lstrip("_"): f for f in (
    _make, _reset, _reset_seed, _step, _vec_make, _vec_step, _vec_reset, _native, _native_call,
    _simulate, _derivatives, _params, _tyre, _tir, _minimize, _load_policy, _cli,
)}  # fmt: skip

NAN, INF = float("nan"), float("inf")

# (entry, input, exception, regex); the regex names the field and the rule.
BAD = [
    # gym.make(...) arguments (test_misuse / test_env hold the others)
    ("make", {"dt": 0.1}, ValueError, r"dt must be <= 0.05"),
    ("make", {"n_newton": 1.5}, TypeError, r"n_newton must be an integer"),
    ("make", {"k1f": -1.0}, ValueError, r"k1f must be > 0"),
    ("make", {"driver_omega": 0.0}, ValueError, r"driver_omega must be > 0"),
    ("make", {"driver_zeta": 10.0}, ValueError, r"driver_zeta must be <= 5"),
    ("make", {"k1r_range": (1.0, 0.0)}, ValueError, r"k1r_range must have low <= high"),
    ("make", {"k2r_range": 5}, TypeError, r"k2r_range must be a \(low, high\) pair"),
    ("make", {"delta_r_max_deg": 45.0}, ValueError, r"delta_r_max_deg must be <= 30"),
    ("make", {"delta_r_rate_deg": 0.0}, ValueError, r"delta_r_rate_deg must be > 0"),
    ("make", {"w_beta": 1e307}, ValueError, r"w_beta must be <= 1000000.0"),
    ("make", {"speed": 1.0, "dt": 0.05, "control_period": 0.05}, ValueError,
     r"speed 1 m/s needs dt <= 0.0\d+ s for a stable RK4 step"),
    ("make", {"w_beta": 0.0, "w_drag": 0.0, "w_rate": 0.0}, ValueError,
     r"reward weights must not all be zero"),
    ("make", {"beta_scale_deg": 0.0}, ValueError, r"beta_scale_deg must be > 0"),
    ("make", {"term_clip": 0.0}, ValueError, r"term_clip must be > 0"),
    ("make", {"band": 0.0}, ValueError, r"band must be > 0"),
    ("make", {"beta_max_deg": 90.0}, ValueError, r"beta_max_deg must be < 90"),
    ("make", {"preview_distances": (5.0, 5.0)}, ValueError, r"preview_distances must be two"),
    ("make", {"preview_distances": (-1.0, 5.0)}, ValueError, r"preview_distances\[0\] must be >="),
    ("make", {"radius_range": (5.0, 100.0)}, ValueError, r"radius_range\[0\] must be >= 10"),
    ("make", {"max_lateral_acc": 2.0}, ValueError, r"max_lateral_acc must be <= 1"),
    ("make", {"limit_share": 1.5}, ValueError, r"limit_share must be <= 1"),
    ("make", {"limit_share": 0.5, "max_lateral_acc": 0.7}, ValueError, r"limit_demand must be < max_lateral_acc where limit_share > 0 \(no draw lies between them\), got limit_demand = 0.75, max_lateral_acc = 0.7$"),
    ("make", {"arc_angle_deg": 400.0}, ValueError, r"arc_angle_deg must be <= 360"),
    ("make", {"arc_angle_deg": 0.0}, ValueError, r"arc_angle_deg must be > 0"),
    ("make", {"entry": -1.0}, ValueError, r"entry must be >= 0"),
    ("make", {"direction": 0}, ValueError, r"direction must be 'left', 'right', 1 or -1"),
    ("make", {"speed": True}, TypeError, r"speed must be a real number"),
    ("make", {"transition": "30"}, TypeError, r"transition must be a real number"),
    ("make", {"speed": INF}, ValueError, r"speed must be finite"),
    ("make", {"k2f": NAN}, ValueError, r"k2f must be finite"),
    ("make", {"preview_time": -1.0}, ValueError, r"preview_time must be >= 0"),
    ("make", {"road_mu_factor": 3.0}, ValueError, r"road_mu_factor must be <= 2"),
    ("make", {"driver_lag": 10.0}, ValueError, r"driver_lag must be <= 5"),
    ("make", {"control_period": 1.0}, ValueError, r"driver_lag must be >= 1.0"),
    ("make", {"randomize": True, "speed_range": (30.0, 35.0), "radius_range": (60.0, 61.0),
              "mu_range": (0.5, 0.5), "max_lateral_acc": 0.01}, ValueError,
     r"randomisation ranges admit no scenario whose peak steady demand \(lateral acceleration / \(mu g\), on the course.s slipperiest patch\) is <= max_lateral_acc: "),
    ("make", {"max_episode_steps": 0}, ValueError, r"max_episode_steps.* positive"),
    # reset(options=...) and reset(seed=...)
    ("reset", "fast", TypeError, r"options must be a dict"),
    ("reset", [("speed", 20.0)], TypeError, r"options must be a dict"),
    ("reset", {"speed": None}, TypeError, r"options: speed must be a real number"),
    ("reset", {1: 2}, TypeError,
     r"reset option names must be strings \(this env's: direction, mu, radius, speed\), got 1"),
    ("reset", {"mu": NAN}, ValueError, r"options: mu must be finite"),
    ("reset", {"direction": 0}, ValueError, r"options: direction must be 'left', 'right'"),
    ("reset", {"radius": 50.0}, ValueError,
     r"options: speed\^2 x curvature = 12.5 m/s\^2 exceeds what"),
    ("reset_seed", -1, gym.error.Error, r"Seed must be greater or equal to zero"),
    ("reset_seed", 1.5, gym.error.Error, r"Seed must be a python integer"),
    ("reset_seed", np.int64(3), gym.error.Error, r"Seed must be a python integer"),
    # single env actions (test_misuse holds the non-numeric ones)
    ("step", np.zeros((1, 2), np.float32), ValueError, r"action must be 2 real numbers \(shape"),
    ("step", 0.5, ValueError, r"action must be 2 real numbers"),
    # vector env: arguments, actions, reset
    ("vec_make", {"num_envs": 0}, ValueError, r"num_envs must be an integer >= 1"),
    ("vec_make", {"num_envs": 1.5}, TypeError, r"num_envs must be an integer"),
    ("vec_make", {"num_envs": True}, TypeError, r"num_envs must be an integer"),
    ("vec_make", {"speed": 99.0}, ValueError, r"speed must be <= 60"),
    ("vec_make", {"spede": 3}, TypeError, r"unknown env argument\(s\): spede"),
    ("vec_make", {"render_mode": "rgb_array"}, ValueError, r"the vector env does not render"),
    ("vec_step", np.zeros(2), ValueError, r"actions must have shape \(2, 2\), got \(2,\)"),
    ("vec_step", np.zeros((2, 2, 1)), ValueError, r"actions must have shape \(2, 2\)"),
    ("vec_step", None, ValueError, r"actions must be real numbers .* got dtype object"),
    ("vec_step", np.array([[1j, 0], [0, 0]]), ValueError, r"actions must be real .*complex"),
    ("vec_step", np.array([[INF, 0.0], [0.0, 0.0]]), ValueError, r"actions must be finite"),
    ("vec_reset", ([0], None), ValueError, r"seed list must have 2 entries, got 1"),
    ("vec_reset", (1.5, None), TypeError, r"seed must be an integer or a list of integers"),
    ("vec_reset", ([-1, 0], None), gym.error.Error, r"Seed must be greater or equal to zero"),
    ("vec_reset", (0, {"speed": 20.0}), ValueError,
     r"the vector env's reset options are \{'scenarios': \[one dict .* got key\(s\) speed"),
    ("vec_reset", (0, {"scenarios": [{}]}), ValueError,
     r"options\['scenarios'\] must be a list of 2 entries \(one per car\)"),
    ("vec_reset", (0, {"scenarios": [{}, 3]}), TypeError,
     r"options\['scenarios'\]\[1\] must be a dict or None, got 3"),
    ("vec_reset", (0, {"scenarios": [None, {"speed": -1.0}]}), ValueError,
     r"options: speed must be"),
    ("vec_make", {"num_threads": 0}, ValueError, r"num_threads must be an integer >= 1"),
    ("vec_make", {"num_threads": 2.0}, TypeError, r"num_threads must be an integer"),
    ("vec_make", {"simd": 1}, TypeError, r"simd must be True or False"),
    ("vec_make", {"simd": True, "tire": "calspan"}, ValueError,
     r"simd=True runs Model III with Magic Formula tyres on both axles and n_newton=1"),
    ("vec_make", {"num_threads": 2, "model": "II"}, ValueError,
     r"num_threads=2 needs the SIMD path"),
    # the SB3 adapter (fourws_gym/sb3.py)
    ("native", {"env": "CartPole-v1"}, TypeError, r"env must be a fourws-gym id"),
    ("native", {"env": 5}, TypeError, r"env must be a fourws-gym id or a FourWSVectorEnv"),
    ("native", {"env": "Nope-v0"}, gym.error.NameNotFound, r"Environment `Nope` doesn't exist"),
    ("native", {"n_envs": 0}, ValueError, r"num_envs must be an integer >= 1"),
    ("native", {"seed": -1}, ValueError, r"seed must be an integer >= 0 or None"),
    ("native", {"seed": "x"}, ValueError, r"seed must be an integer >= 0 or None"),
    ("native", {"spede": 1}, TypeError, r"unknown env argument\(s\): spede"),
    ("native_call", lambda v: v.step(np.zeros(2)), ValueError,
     r"actions must have shape \(2, 2\), got shape \(2,\)"),
    ("native_call", lambda v: v.step(None), ValueError, r"actions must be real numbers"),
    ("native_call", lambda v: v.step(np.full((2, 2), NAN)), ValueError, r"actions must be finite"),
    ("native_call", lambda v: (v.set_options({"speed": 20.0}), v.reset()), ValueError,
     r"the native vector env takes no reset options"),
    ("native_call", lambda v: v.env_method("reset", indices=[0]), ValueError,
     r"env_method: the cars share one configuration; use indices=None"),
    ("native_call", lambda v: v.set_attr("x", 1, indices=[1]), ValueError,
     r"set_attr: the cars share one configuration"),
    # simulate() and derivatives()
    ("simulate", {"speed": "25"}, TypeError, r"speed must be a real number"),
    ("simulate", {"speed": -5.0}, ValueError, r"speed must be > 0"),
    ("simulate", {"t_end": INF}, ValueError, r"t_end must be finite and >= 0"),
    ("simulate", {"t_end": 1e7}, ValueError, r"t_end / dt = .* steps exceeds MAX_STEPS"),
    ("simulate", {"delta_r": "x"}, TypeError, r"delta_r must be a number or a callable of time"),
    ("simulate", {"delta_r": lambda t: 1e9 * t}, ValueError,
     r"delta_r must stay within \+-1.5708 rad"),
    ("simulate", {"mu": -1.0}, ValueError, r"mu must be > 0"),
    ("simulate", {"x0": "abc"}, ValueError, r"x0 must be 7 finite values"),
    ("simulate", {"x0": {"V": "x"}}, TypeError, r"x0\['V'\] must be a real number"),
    ("derivatives", {"n_newton": True}, TypeError, r"n_newton must be an integer >= 1"),
    ("derivatives", {"n_newton": 0}, ValueError, r"n_newton must be an integer >= 1"),
    ("derivatives", {"delta_f": "x"}, TypeError, r"delta_f must be a number \(rad\)"),
    ("derivatives", {"delta_r": True}, TypeError, r"delta_r must be a number \(rad\)"),
    ("derivatives", {"delta_f": lambda t: 0.1}, TypeError, r"delta_f must be a number \(rad\)"),
    ("derivatives", {"delta_f": np.array([0.1])}, TypeError, r"delta_f must be a number"),
    ("derivatives", {"delta_f": 2.0}, ValueError, r"delta_f must stay within \+-1.5708 rad"),
    ("derivatives", {"state": {"V": "x"}}, TypeError, r"state\['V'\] must be a real number"),
    ("derivatives", {"state": "abc"}, ValueError, r"state must be 7 finite values"),
    ("derivatives", {"speed": 0.0}, ValueError, r"speed must be > 0"),
    # VehicleParams
    ("params", {"m": True}, TypeError, r"VehicleParams.m must be a real number"),
    ("params", {"track_f": -1.0}, ValueError, r"VehicleParams.track_f must be > 0"),
    ("params", {"steering_ratio": 0.0}, ValueError, r"VehicleParams.steering_ratio must be > 0"),
    ("params", {"g": 0.0}, ValueError, r"VehicleParams.g must be > 0"),
    ("params", {"D_f": -1.0}, ValueError, r"VehicleParams.D_f must be > 0"),
    ("params", {"tire_front": "x"}, TypeError, r"VehicleParams.tire_front must be a Tire"),
    ("params", {"h_f": 10.0}, ValueError, r"must lie above the roll axis \(h_ra > 0\)"),
    # tyres
    ("tyre", lambda: LinearTire(True), TypeError, r"LinearTire.C_alpha must be a real number"),
    ("tyre", lambda: MF.lateral_force("x", 4000.0), TypeError, r"alpha must be real numbers"),
    ("tyre", lambda: MF.cornering_stiffness(-5.0), ValueError, r"fz must be >= 0 \(a normal"),
    ("tyre", lambda: MagicFormulaTire.from_tir(None), TypeError, r"path must be a .tir file"),
    ("tyre", lambda: MagicFormulaTire.from_tir(SHIPPED_TIR, symmetric="x"), TypeError,
     r"symmetric must be True or False"),
    ("tyre", lambda: MagicFormulaTire.pacejka_205_60r15().from_tir(5), TypeError,
     r"path must be a .tir file's path"),
    ("tyre", lambda: LinearTire(0.0), ValueError, r"LinearTire.C_alpha must be > 0"),
    ("tyre", lambda: dataclasses.replace(MF, FNOMIN=0.0), ValueError,
     r"MagicFormulaTire.FNOMIN must be > 0"),
    ("tyre", lambda: dataclasses.replace(MF, PCY1=-1.0), ValueError,
     r"MagicFormulaTire.PCY1 must be > 0"),
    ("tyre", lambda: dataclasses.replace(MF, PDY1=0.0), ValueError,
     r"PDY1 and PKY1 must be non-zero"),
    ("tyre", lambda: dataclasses.replace(MF, PDY1=NAN), ValueError,
     r"MagicFormulaTire.PDY1 must be finite"),
    ("tyre", lambda: dataclasses.replace(MF, LMUY="1"), TypeError,
     r"MagicFormulaTire.LMUY must be a real number"),
    ("tyre", lambda: dataclasses.replace(CalspanTire.szostak_155sr13(), C1=-1.0), ValueError,
     r"CalspanTire.C1 must be >= 0"),
    ("tyre", lambda: dataclasses.replace(CalspanTire.szostak_155sr13(), A0=NAN), ValueError,
     r"CalspanTire.A0 must be finite"),
    ("tyre", lambda: MF.cornering_stiffness(NAN), ValueError, r"fz must be finite"),
    # .tir files
    ("tir", "", ValueError, r"t.tir: missing required key\(s\) FNOMIN, PCY1"),
    ("tir", "[MDI_HEADER]\nFILE_TYPE = 'tir'\n", ValueError, r"missing required key\(s\)"),
    ("tir", GOOD_TIR.replace("FNOMIN                   = 4000", "FNOMIN = -4000"), ValueError,
     r"MagicFormulaTire.FNOMIN must be > 0.0, got -4000"),
    ("tir", GOOD_TIR.replace("FNOMIN                   = 4000", "FNOMIN = nan"), ValueError,
     r"t.tir:\d+: key FNOMIN has non-finite value"),
    ("tir", "[VERTICAL]\nFNOMIN = 4000 $ caf\xe9\n".encode("latin-1"), ValueError,
     r"t.tir: not a text .tir file"),
    ("tir", ("missing.tir",), FileNotFoundError, r"missing.tir"),
    ("tir", (".",), IsADirectoryError, r"Is a directory"),
    # agents.box.minimize (test_box holds the bounds, x0 and most option checks)
    ("minimize", {"fun": lambda x: "a"}, ValueError, r"fun must return a real number, got 'a'"),
    ("minimize", {"fun": lambda x: None}, ValueError, r"fun must return a real number, got None"),
    ("minimize", {"constraints": [lambda x: "a"]}, ValueError,
     r"constraints\[0\] must return real numbers"),
    ("minimize", {"constraints": 5}, TypeError, r"constraints must be a callable or a sequence"),
    ("minimize", {"args": 5}, TypeError, r"args must be a tuple"),
    ("minimize", {"seed": "x"}, ValueError, r"seed must be None, an integer >= 0 or a numpy"),
    ("minimize", {"seed": -1}, ValueError, r"seed must be None, an integer >= 0"),
    ("minimize", {"polish": "yes"}, TypeError, r"polish must be True or False"),
    ("minimize", {"combined": "yes"}, TypeError, r"combined must be True or False"),
    ("minimize", {"x0": ["a", "b"]}, ValueError, r"x0 must be an array of 2 real numbers"),
    ("minimize", {"maxiter": -1}, ValueError, r"maxiter must be an integer >= 0"),
    ("minimize", {"maxfev": 2.5}, ValueError, r"maxfev must be an integer >= 1"),
    ("minimize", {"k": True}, ValueError, r"k must be an integer >= 3"),
    ("minimize", {"tol": NAN}, ValueError, r"tol must be a finite number >= 0"),
    ("minimize", {"alpha": "x"}, ValueError, r"alpha must be a real number > 1"),
    ("minimize", {"delta": 0.7}, ValueError, r"delta must be < 0.5"),
    ("minimize", {"guin_decay": 0}, ValueError, r"guin_decay must be a finite number > 0"),
    ("minimize", {"restart_shrink": 0}, ValueError, r"restart_shrink must be a finite number > 0"),
    ("minimize", {"restart_draws": 0}, ValueError, r"restart_draws must be an integer >= 1"),
    ("minimize", {"max_restarts": -1}, ValueError, r"max_restarts must be an integer >= 0"),
    ("minimize", {"max_retract": 0}, ValueError, r"max_retract must be an integer >= 1"),
    ("minimize", {"bound_jitter": -1}, ValueError, r"bound_jitter must be a finite number >= 0"),
    ("minimize", {"rfak": -1}, ValueError, r"rfak must be a finite number >= 0"),
    ("minimize", {"forget": INF}, ValueError, r"forget must be a finite number >= 0"),
    ("minimize", {"xtol": -1}, ValueError, r"xtol must be a finite number >= 0"),
    ("minimize", {"atol": -1}, ValueError, r"atol must be a finite number >= 0"),
    ("minimize", {"callback": 5}, TypeError, r"callback must be callable or None"),
    ("minimize", {"progress": 5}, TypeError, r"progress must be callable or None"),
    ("minimize", {"fun": lambda x: INF}, ValueError, r"fun must return a finite value"),
    # agents.load_policy
    ("load_policy", (None, "curve"), ValueError, r"unknown controller 'None'; valid: box"),
    ("load_policy", ("", "curve"), ValueError, r"unknown controller ''; valid: box"),
    ("load_policy", ("ppo:99", "curve"), ValueError,
     r"unknown controller 'ppo:99'; valid: .*ppo_seed0"),
    ("load_policy", ("{tmp}", "curve"), ValueError, r"unknown controller .*or the path of an SB3"),
    ("load_policy", ("{tmp}/none.zip", "curve"), FileNotFoundError, r"no such model: .*none.zip"),
    ("load_policy", ("ppo", "cartpole"), ValueError, r"spaces \(16,\)/\(2,\) do not match the"),
    ("load_policy", ("box", "cartpole"), TypeError, r"expected a fourws-gym env"),
    ("load_policy", ("ppo", "delta_r"), ValueError, r"trained with action_mode='gains', the env"),
    ("load_policy", ("ppo", "int"), TypeError, r"env must be a Gymnasium env or vector env, got"),
    # the fourws command line: one line on stderr, exit status 2
]  # fmt: skip
# Sub-commands: (command line, the error it must print); run as ``fourws <line>``.
CLI_BAD = [
    ('', 'the following arguments are required: command'),
    ('fly', "argument command: invalid choice: 'fly'"),
    ('train --env Nope-v0', "argument --env: invalid choice: 'Nope-v0'"),
    ('train --algo dqn', "argument --algo: invalid choice: 'dqn'"),
    ('train --algo ppo --backend gpu', "argument --backend: invalid choice: 'gpu'"),
    ('train --algo ppo --num-env-runners 2', '--num-env-runners needs --backend rllib'),
    ('train --algo ppo --backend rllib --num-env-runners -1', "argument --num-env-runners: must be an integer >= 0, got '-1'"),
    ('train --algo ppo --backend rllib --num-envs-per-env-runner 0', "argument --num-envs-per-env-runner: must be an integer > 0, got '0'"),
    ('train --backend rllib --from-run x', '--from-run is for the SB3 backend; --backend rllib trains only'),
    ('train', '--algo is required \\(ppo or sac\\)'),
    ('train --algo ppo --hyperparams n_stepz=5', "--hyperparams: unknown hyperparameter 'n_stepz' for ppo; valid: batch_size, .*n_steps"),
    ('train --algo sac --hyperparams n_epochs=5', "unknown hyperparameter 'n_epochs' for sac; valid: .*train_freq"),
    ('train --algo ppo --hyperparams seed=3', '--hyperparams: seed is set by the command line \\(--seed\\)'),
    ('train --algo ppo --hyperparams n_steps', "--hyperparams: expected key=value, got 'n_steps'"),
    ("train --algo ppo --hyperparams 'n_steps=[1,'", "--hyperparams 'n_steps=\\[1,': the value is not valid YAML"),
    ('train --algo ppo --hyperparams n_steps=abc', "hyperparameter n_steps='abc': must be an integer > 0"),
    ('train --algo ppo --hyperparams batch_size=0', 'hyperparameter batch_size=0: must be an integer > 0'),
    ('train --algo ppo --hyperparams gamma=high', "hyperparameter gamma='high': must be a real number"),
    ('train --algo ppo --hyperparams ent_coef=auto', "hyperparameter ent_coef='auto': must be a real number$"),
    ("train --algo sac --hyperparams 'train_freq=[2,hour]'", "hyperparameter train_freq=.*: must be an integer or \\[n, 'step' \\| 'episode'\\]"),
    ('train --algo ppo --hyperparams learning_rate=lin_x', "hyperparameter learning_rate='lin_x'"),
    ("train --algo ppo --hyperparams 'policy_kwargs=dict(net_arch=[64'", 'hyperparameter policy_kwargs=.*was never closed'),
    ('train --algo ppo --hyperparams normalize=3', 'hyperparameter normalize=3: must be true, false or a dict'),
    ("train --algo ppo --hyperparams 'normalize=dict(norm_obs=5)'", "hyperparameter normalize='dict\\(norm_obs=5\\)': norm_obs must be true or false, got 5"),
    ("train --algo ppo --hyperparams 'normalize=dict(gamma=0.9)'", "hyperparameter normalize=.*'gamma' is not a VecNormalize argument here; valid: norm_obs, norm_reward, clip_obs, clip_reward, epsilon"),
    ("train --algo ppo --hyperparams 'normalize=dict(clip_obs=-1)'", "hyperparameter normalize=.*clip_obs must be a finite number > 0, got -1"),
    ("train --algo ppo --hyperparams-file '{tmp}/project5.yml'", "--hyperparams-file .*project5.yml: fourws must be a mapping of env ids to settings \\(vec_env\\), got 5"),
    ('train --record-nominal box_gains', "--record-nominal box_gains: no shipped agent 'box_gains' \\(have \\[.*'ppo_seed0'"),
    ("tune --algo ppo --trials 1 --out '{tmp}/o' --storage 'sqlite:///{tmp}/a_file'", "--storage .*a_file: cannot open it \\(DatabaseError: \\(sqlite3.DatabaseError\\) file is not a database\\)$"),
    ("evaluate --out '{tmp}/ev' --controllers '{tmp}/badstats/m.zip'", "--controllers .*m.zip: .*m.zip: the record's obs_normalization lacks var, clip_obs, epsilon \\(it needs mean, var, clip_obs, epsilon\\)"),
    ('train --algo ppo --hyperparams vec_env=gpu', "hyperparameter vec_env='gpu': must be native, dummy or subproc"),
    ("train --algo ppo --out '{tmp}/o' --hyperparams policy=Foo", 'PPO refused the hyperparameters: Policy Foo unknown'),
    ('train --algo ppo --env-kwargs spede=3', "--env-kwargs: unknown env argument\\(s\\): spede \\(did you mean 'speed'\\?\\); valid \\(documented in fourws_gym.envs.curve.FourWSCurveEnv's docstring\\): model, tire"),
    ('train --algo ppo --env-kwargs speed=300', '--env-kwargs: speed must be <= 60.0, got 300'),
    ('train --algo ppo --env-kwargs =3', "--env-kwargs: expected key=value, got '=3'"),
    ("train --algo ppo --hyperparams-file '{tmp}/none.yml'", '--hyperparams-file .*none.yml: no such file'),
    ("train --algo ppo --hyperparams-file '{tmp}'", '--hyperparams-file .*: is a folder, not a file'),
    ("train --algo ppo --hyperparams-file '{tmp}/bad.yml'", '--hyperparams-file .*bad.yml: not valid YAML'),
    ("train --algo ppo --hyperparams-file '{tmp}/other.yml'", "other.yml: no mapping of hyperparameters for 'FourWS-CurveRandom-v0' \\(has Other-v0\\)"),
    ("train --algo ppo --out '{tmp}/a_file'", '--out .*a_file: is a file, not a folder'),
    ('train --checkpoint 5', '--checkpoint needs --from-run RUN_DIR'),
    ("train --algo ppo --out '{tmp}/a_file/sub'", '--out .*a_file/sub: cannot create this folder'),
    ("train --from-run '{tmp}'", '--from-run needs --ship NAME'),
    ("train --from-run '{tmp}/none' --ship ppo_seed7", '--from-run .*none/run.json: no such file'),
    ("train --from-run '{tmp}/run_badjson' --ship ppo_seed7", '--from-run .*run.json: not a valid run record'),
    ("train --from-run '{tmp}/run_nozip' --ship ../x", "--ship '../x': a shipped agent is named <algo>\\[-residual\\|-told\\]\\[-<family>\\]_seed<seed> after the run it comes from, the name agents.load_policy and fourws evaluate --controllers resolve \\(<family>: curve, splitmu, lanechange, obstacle\\)$"),
    ("train --from-run '{tmp}/run_nozip' --ship ppo_seed7", "--from-run .*run_nozip/run.json: not a valid run record \\(no command, algo, env_id, seed, "),
    ("train --from-run '{tmp}/run_list' --ship ppo_seed7", "--from-run .*run_list/run.json: not a valid run record \\(no command, algo"),
    ("train --from-run '{tmp}/run_ok' --ship mytest", "--ship 'mytest': a shipped agent is named <algo>\\[-residual\\|-told\\]\\[-<family>\\]_seed<seed> after the run it comes from, the name"),
    ("train --from-run '{tmp}/run_ok' --ship ppo_seed0", "--ship 'ppo_seed0': a shipped agent is named <algo>\\[-residual\\|-told\\]\\[-<family>\\]_seed<seed> after the run it comes from \\(here ppo\\[-<family>\\]_seed7\\)"),
    ("train --from-run '{tmp}/run_ok' --ship sac_seed7", "\\(here ppo\\[-<family>\\]_seed7\\)"),
    ("train --from-run '{tmp}/run_ok' --ship ppo_seed7", "--from-run .*run_ok: the run has no final_model.zip"),
    ("train --from-run '{tmp}/run_ok' --ship ppo-told-curve_seed7", "--ship 'ppo-told-curve_seed7': the curve's told-mu agents are named ppo_seed<seed>; -told names another family's \\(splitmu, lanechange, obstacle\\)$"),
    ("train --from-run '{tmp}/run_ok' --ship ppo-curve_seed7", "--ship 'ppo-curve_seed7': the run was trained with mu told: name it ppo_seed7$"),
    ("train --from-run '{tmp}/run_hidden' --ship ppo_seed7", "--ship 'ppo_seed7': the run was trained with mu hidden \\(observe_mu=false\\): name it ppo-curve_seed7$"),
    ("train --from-run '{tmp}/run_hidden_lc' --ship ppo-told-lanechange_seed7", "--ship 'ppo-told-lanechange_seed7': the run was trained with mu hidden \\(observe_mu=false\\): name it ppo-lanechange_seed7$"),
    ("train --from-run '{tmp}/run_told_lc' --ship ppo-lanechange_seed7", "--ship 'ppo-lanechange_seed7': the run was trained with mu told: name it ppo-told-lanechange_seed7$"),
    ("train --from-run '{tmp}/run_ok' --ship ppo-lanechange_seed7", "--ship 'ppo-lanechange_seed7': the run trained on FourWS-CurveRandom-v0, not on the lanechange family \\(FourWS-LaneChange-v0 or FourWS-LaneChangeRandom-v0\\); name it ppo-curve_seed7$"),
    ("train --algo ppo --env FourWS-LaneChangeRandom-v0 --seed 7 --ship ppo_seed7", "--ship 'ppo_seed7': the run trained on FourWS-LaneChangeRandom-v0, not on the curve family \\(FourWS-Curve-v0 or FourWS-CurveRandom-v0\\); name it ppo-lanechange_seed7$"),
    ("train --from-run '{tmp}/run_ok' --ship ppo_seed7 --checkpoint 5", "--checkpoint 5: no .*run_ok/checkpoints/ppo_5_steps.zip; the run has \\[\\]"),
    ("train --from-run '{tmp}/run_ckpt' --ship ppo_seed7 --checkpoint 5", "--checkpoint 5: the run has no .*run_ckpt/evaluations.npz"),
    ("train --from-run '{tmp}/run_badnpz' --ship ppo_seed7 --checkpoint 5", "--checkpoint 5: .*run_badnpz/evaluations.npz is not a run's evaluations file"),
    ("train --from-run '{tmp}/run_norm' --ship ppo_seed7 --checkpoint 5", "--checkpoint 5: the run normalises its observations but its checkpoint has no statistics of its own \\(ppo_5_steps.json or ppo_vecnormalize_5_steps.pkl\\)"),
    ("train --algo ppo --out '{tmp}/done'", "--out .*done: holds a finished run: final_model.zip, run.json; pass --overwrite to replace it, or choose another --out$"),
    ("train --algo ppo --out '{tmp}/partial'", "--out .*partial: holds a partial run \\(no run.json: it was killed or failed\\): best_model.zip, checkpoints; pass --overwrite"),
    ("train --algo ppo --ship mytest", "--ship 'mytest': a shipped agent is named <algo>\\[-residual\\|-told\\]\\[-<family>\\]_seed<seed>"),
    ("train --algo ppo --seed 7 --ship ppo_seed0", "--ship 'ppo_seed0': .*\\(here ppo\\[-<family>\\]_seed7\\)"),
    ("train --algo sac --ship sac_seed0", "--ship sac_seed0: .*agents/pretrained/sac_seed0.zip is a shipped agent already; pass --overwrite to replace it"),
    ("train --algo ppo --residual box-oracle", "--residual: residual base 'box-oracle': the oracle reads the scenario, which no agent may; choose a law of the observation$"),
    ("train --algo ppo --residual nope", "--residual: residual base 'nope' is not a classical controller; valid: box, box-scheduled, state-feedback, "),
    ("train --algo ppo --residual state-feedback --residual-scale 0", "--residual: residual scale must be in \\(0, 1\\], got 0.0$"),
    ("train --algo ppo --residual state-feedback --residual-scale nan", "--residual: residual scale must be in \\(0, 1\\], got nan$"),
    ("train --algo ppo --residual-scale 0.5", "--residual-scale needs --residual BASE$"),
    ("train --algo ppo --residual state-feedback --env-kwargs action_mode=gains", "--residual state-feedback: the base law acts with action_mode='delta_r', the env_kwargs set action_mode='gains'$"),
    ("train --algo ppo --seed 7 --residual state-feedback --ship ppo_seed7", "--ship 'ppo_seed7': the run trains a residual agent \\(--residual\\): name it ppo-residual-curve_seed7$"),
    ("train --algo ppo --seed 7 --ship ppo-residual-curve_seed7", "--ship 'ppo-residual-curve_seed7': the run is not a residual agent's \\(no --residual\\): drop '-residual'$"),
    ("train --algo ppo --backend rllib --residual state-feedback", "--residual trains with SB3 or SBX \\(--backend sb3 or sbx\\), not rllib$"),
    ('train --record-nominal ppo_seed9', "--record-nominal ppo_seed9: no shipped agent 'ppo_seed9' \\(have \\[.*'ppo_seed0'"),
    ('tune --algo dqn --trials 2', "argument --algo: invalid choice: 'dqn'"),
    ('tune --trials 2', 'the following arguments are required: --algo'),
    ('tune --algo ppo', 'the following arguments are required: --trials'),
    ('tune --algo ppo --trials 1 --pruner mean', "argument --pruner: invalid choice: 'mean'"),
    ("tune --algo ppo --trials 1 --out '{tmp}/o' --storage study.db", "--storage 'study.db': expected a database URL such as sqlite:///path/study.db"),
    ("tune --algo sac --trials 1 --out '{tmp}/o' --hyperparams n_epochs=3", "--hyperparams: unknown hyperparameter 'n_epochs' for sac"),
    ("tune --algo sac --trials 1 --out '{tmp}/o' --hyperparams gamma=0.9 batch_size=64 learning_rate=0.001 train_freq=1 gradient_steps=1 tau=0.01 'policy_kwargs=dict(net_arch=[8])'", '--hyperparams fixes every searched hyperparameter; nothing to search'),
    ("tune --algo ppo --trials 1 --out '{tmp}/o' --env-kwargs spede=3", "--env-kwargs: unknown env argument\\(s\\): spede"),
    ("tune --algo ppo --trials 1 --out '{tmp}/a_file'", '--out .*a_file: is a file, not a folder'),
    ('optimize --problem all4', 'argument --problem: invalid choice'),
    ('headroom --scenario moon', "argument --scenario: invalid choice: 'moon'"),
    ("headroom --knots 1 --out '{tmp}/h'", '--knots must be >= 2, got 1$'),
    ('headroom --generations 0', 'argument --generations: must be an integer > 0'),
    ('headroom --mode angles', "argument --mode: invalid choice: 'angles'"),
    ("headroom --out '{tmp}/a_file'", '--out .*a_file: is a file, not a folder'),
    ('beta-gate --n-test 0', 'argument --n-test: must be an integer > 0'),
    ("beta-gate --out '{tmp}/a_file'", '--out .*a_file: is a file, not a folder'),
    ("optimize --out '{tmp}/a_file'", '--out .*a_file: is a file, not a'),
    ("reproduce --out '{tmp}/a_file/sub'", '--out .*: cannot create this'),
    ("evaluate --out '{tmp}/ev' --seeds 7", '--seeds 7: no shipped ppo agent of that seed \\(have 0, 1, 2\\)'),
    ("evaluate --out '{tmp}/a_file'", '--out .*a_file: is a file'),
    ("evaluate --out '{tmp}/ev' --controllers ppo_seed0 --seeds 1", "--controllers ppo_seed0: seed 0 is not among --seeds 1"),
    ("evaluate --out '{tmp}/ev' --controllers pid", "--controllers: unknown controller 'pid'; valid: box, .* or the path of an SB3 .zip"),
    ("evaluate --out '{tmp}/ev' --controllers '{tmp}/none.zip'", '--controllers .*none.zip: no such file'),
    ("evaluate --out '{tmp}/ev' --controllers '{tmp}/corrupt.zip'", '--controllers .*corrupt.zip: .*not a readable SB3 model file'),
    ("compare --out '{tmp}/a_file'", '--out .*a_file: is a file'),
    ("lanechange --out '{tmp}/a_file'", '--out .*a_file: is a file'),
    ("evaluate --scenario obstacle --n-test 3 --out '{tmp}/ev'", '--n-test: not used by --scenario obstacle \\(the pass-speed search runs its own speeds'),
    ("evaluate --scenario obstacle --robustness --out '{tmp}/ev'", '--robustness: not used by --scenario obstacle'),
    ("compare --scenario obstacle --workers 2 --out '{tmp}/ev'", '--workers: not used by --scenario obstacle'),
]  # fmt: skip
BAD += [("cli", shlex.split(line), CLIError, rx) for line, rx in CLI_BAD]

# Counts on the command line: (sub-command, flag, bad value, the rule argparse states).
BAD_COUNTS = [
    ("train", "--timesteps", "-5", "> 0"), ("train", "--timesteps", "0", "> 0"),
    ("train", "--n-envs", "0", "> 0"), ("train", "--seed", "1000", "in [0, 1000)"),
    ("train", "--seed", "-1", "in [0, 1000)"), ("train", "--eval-freq", "0", "> 0"),
    ("train", "--eval-episodes", "-1", "> 0"), ("train", "--checkpoint-freq", "x", "> 0"),
    ("train", "--checkpoint", "0", "> 0"), ("tune", "--trials", "0", "> 0"),
    ("tune", "--timesteps", "-3", "> 0"), ("tune", "--n-evaluations", "0", "> 0"),
    ("tune", "--seed", "1000", "in [0, 1000)"), ("optimize", "--seed", "-1", ">= 0"),
    ("reproduce", "--seed", "x", ">= 0"), ("evaluate", "--n-test", "-1", ">= 0"),
    ("evaluate", "--test-seed", "-3", ">= 0"), ("evaluate", "--seeds", "-1", ">= 0"),
    ("compare", "--n-test", "-2", ">= 0"),
    ("lanechange", "--n-test", "-2", ">= 0"),
]  # fmt: skip
BAD += [
    ("cli", [cmd, flag, v], CLIError,
     rf"argument {flag}: must be an integer {re.escape(rule)}, got '{re.escape(v)}'$")
    for cmd, flag, v, rule in BAD_COUNTS
]  # fmt: skip

# (entry, input, why it is accepted); each must run and give finite results.
ACCEPTED = [
    ("make", {"k1r_range": (0.0, 0.0)}, "a fixed k1r: action[0] then has no effect"),
    ("make", {"max_episode_steps": -1}, "Gymnasium's -1: no TimeLimit (the path's end truncates)"),
    ("make", {"speed": 60.0, "radius": 10_000.0}, "the limits of speed and radius"),
    ("make", {"speed": 3.0, "radius": 10.0}, "the smallest radius, at a speed it can carry"),
    ("make", {"mu": 0.05, "speed": 5.0}, "the lowest friction, at a speed it can carry"),
    ("make", {"arc_angle_deg": 360.0, "entry": 0.0, "transition": 0.0}, "a full circle"),
    ("make", {"dt": 1e-4}, "500 RK4 substeps per control step"),
    ("make", {"k1r_range": (-1e6, 1e6)}, "the rear angle is limited to delta_r_max_deg anyway"),
    ("make", {"band": 1e6, "beta_scale_deg": 1e-300}, "reward terms are clipped at term_clip"),
    ("reset", {"speed": np.float32(25.0)}, "numpy scalars are real numbers"),
    ("reset", {}, "no option: the env's own scenario"),
    ("reset_seed", 2**70, "any Python int >= 0 seeds numpy's generator"),
    ("reset_seed", True, "bool is an int (seed 1) for Gymnasium"),
    ("step", (0, 0), "a sequence of ints"),
    ("step", np.array([0, 0], np.uint8), "an integer array"),
    ("step", np.array([1e300, -1e300]), "out-of-range actions are clipped to [-1, 1]"),
    ("step", [np.float64(0.0), np.int8(1)], "numpy scalars"),
    ("step", range(2), "a sequence of two ints"),
    ("vec_step", [[0, 0], [0, 0]], "nested lists of ints"),
    ("vec_step", np.full((2, 2), 1e300), "clipped to [-1, 1]"),
    ("vec_reset", ([None, None], None), "unseeded cars"),
    ("vec_reset", (0, {"scenarios": [None, {"speed": 20.0, "mu": 0.7}]}),
     "one car's scenario set, the other's drawn"),
    ("native_call", lambda v: v.step(np.zeros(4)), "n_envs x 2 values in any shape"),
    ("native_call", lambda v: (v.seed(np.int64(3)), v.reset()), "numpy integer seeds"),
    ("simulate", {"t_end": 0.0}, "one sample: the initial state"),
    ("simulate", {"t_end": 0.001}, "t_end rounds to whole steps (here 0)"),
    ("simulate", {"x0": {"V": 0.1}}, "x0 by name; missing fields are 0"),
    ("derivatives", {"delta_f": np.float32(0.05)}, "numpy scalars"),
    ("tyre", lambda: dataclasses.replace(MF, PEY1=5.0).lateral_force(0.2, 4000.0),
     "MF 5.2 clamps the curvature factor E at 1 (Pacejka 2006)"),
    ("tir", GOOD_TIR.replace("\n", "\r\n"), "Windows line ends"),
    ("tir", GOOD_TIR.replace(" = ", "\t=\t"), "tabs around '='"),
    ("tir", GOOD_TIR.lower(), ".tir keys and sections are case-insensitive"),
    ("tir", "\ufeff" + GOOD_TIR, "a UTF-8 byte-order mark before the first line is skipped"),
    ("minimize", {"seed": np.random.default_rng(0)}, "a numpy Generator"),
    ("minimize", {"args": [], "polish": None}, "a list of extra arguments; polish from variant"),
    ("load_policy", ("PPO", "curve"), "names are case-insensitive"),
    ("load_policy", ("Box", "vector"), "classical controllers drive the vector env too"),
    ("cli", ["evaluate", "--controllers", "2ws", "--n-test", "0", "--no-figures", "--out",
             "{tmp}/ev"], "no test scenario: the nominal curve only"),
    ("cli", ["evaluate", "--controllers", "ppo_seed1", "SAC", "--n-test", "0", "--no-figures",
             "--out", "{tmp}/ev"], "a shipped agent by its file name; names in any case"),
]  # fmt: skip


def _ids(cases):
    return [f"{c[0]}-{i}-{re.sub(r' at 0x[0-9a-f]+', '', str(c[1]))[:40]}"
            for i, c in enumerate(cases)]  # fmt: skip


@pytest.mark.parametrize("entry, value, exc, match", BAD, ids=_ids(BAD))
def test_bad_input_is_refused_with_a_clear_error(entry, value, exc, match, tmp_path):
    with pytest.raises(exc, match=match):
        ENTRIES[entry](value, tmp_path)


def _floats(x):
    """Every float in a nest of tuples, lists, dicts and arrays."""
    if isinstance(x, Mapping):
        return [f for v in x.values() for f in _floats(v)]
    if isinstance(x, list | tuple):
        return [f for v in x for f in _floats(v)]
    if isinstance(x, np.ndarray) and x.dtype.kind in "fiub":
        return x.astype(float).ravel().tolist()
    if isinstance(x, int | float | np.number) and not isinstance(x, bool):
        return [float(x)]
    return []


@pytest.mark.parametrize("entry, value, why", ACCEPTED, ids=_ids(ACCEPTED))
def test_accepted_odd_input_runs_and_is_finite(entry, value, why, tmp_path):
    out = _floats(ENTRIES[entry](value, tmp_path))
    assert out and all(math.isfinite(v) for v in out), why


def test_every_entry_point_and_sub_command_is_swept():
    from experiments.cli import COMMANDS

    assert {c[0] for c in BAD} == set(ENTRIES)
    assert {c[1][0] for c in BAD if c[0] == "cli" and c[1]} >= set(COMMANDS)
    assert len({(c[0], repr(c[1])) for c in BAD}) == len(BAD)  # no case twice


# --- the command line's help and names --------------------------------------------------------
@pytest.mark.parametrize("command", ["", "optimize", "reproduce", "train", "tune", "evaluate",
                                     "compare", "headroom", "beta-gate",
                                     "lanechange"])  # fmt: skip
def test_every_sub_command_help_exits_0(command, capsys):
    from experiments.cli import COMMANDS, main

    assert command == "" or command in COMMANDS
    with pytest.raises(SystemExit) as e:
        main([*([command] if command else []), "--help"])
    assert e.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: fourws {command}".rstrip())


def test_help_covers_every_sub_command():
    from experiments.cli import COMMANDS

    cases = test_every_sub_command_help_exits_0.pytestmark[0].args[1]
    assert set(cases) == {"", *COMMANDS}


def test_evaluate_accepts_every_controller_name_its_error_lists(tmp_path):
    from agents.rl import shipped_agents, shipped_groups, valid_names
    from experiments import evaluate as E

    with pytest.raises(CLIError) as e:
        _cli(["evaluate", "--out", "{tmp}/ev", "--controllers", "pid"], tmp_path)
    listed = re.search(r"valid: (.*) or the path of", str(e.value)).group(1).split(", ")
    assert listed == valid_names() and set(shipped_agents()) <= set(listed)
    for name in listed:
        agents = E.expand_controllers([name])
        if name in ("ppo", "sac", *shipped_groups()):  # every shipped seed of the group
            assert [a.name for a in agents] == shipped_agents(name)
            assert {a.controller for a in agents} == {name}
            continue
        (agent,) = agents
        if name in shipped_agents():  # its algorithm's row, its seed
            group, seed = name.rsplit("_seed", 1)
            assert (agent.controller, agent.name, agent.seed) == (group, name, int(seed))
        else:
            assert (agent.controller, agent.name, agent.seed) == (name, name, None)
    # one agent named twice is evaluated once
    assert [a.name for a in E.expand_controllers(["ppo", "ppo_seed0", "PPO_SEED0", "2ws",
                                                  "2WS"], seeds=[0])] == ["ppo_seed0", "2ws"]


# --- faults: result files are written whole or not at all -------------------------------------
def test_a_ctrl_c_during_a_result_write_comes_after_the_file_is_whole(tmp_path):
    """A signal that lands inside a writer (torch's zip writer broke on one with an error of
    its own) waits until the file is written and in place."""
    import os
    import signal

    from experiments import atomic

    def fill(f):
        f.write(b"first half, ")
        os.kill(os.getpid(), signal.SIGINT)
        f.write(b"second half")

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            atomic.write(tmp_path / "result.bin", fill)
    finally:
        signal.signal(signal.SIGINT, old)
    assert (tmp_path / "result.bin").read_bytes() == b"first half, second half"
    assert not list(tmp_path.glob(atomic.TEMP_GLOB))


def test_a_result_file_is_whole_after_a_failure_or_a_kill_in_its_write(tmp_path):
    import os
    import subprocess
    import sys

    from experiments import atomic

    path = tmp_path / "final_model.zip"
    atomic.write_bytes(path, b"old run")

    def half(f):
        f.write(b"new run, half written")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic.write(path, half)
    assert path.read_bytes() == b"old run" and sorted(os.listdir(tmp_path)) == [path.name]
    # SIGKILL in the middle of the write (as a kill during the final save)
    code = ("import os, signal, sys; from experiments import atomic\n"
            "def half(f):\n    f.write(b'new'); f.flush(); os.kill(os.getpid(), signal.SIGKILL)\n"
            f"atomic.write({str(path)!r}, half)\n")  # fmt: skip
    root = Path(__file__).resolve().parent.parent
    r = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, check=False)
    assert r.returncode == -9, r.stderr
    assert path.read_bytes() == b"old run"
    (left,) = set(os.listdir(tmp_path)) - {path.name}  # a temporary file no reader takes
    assert re.fullmatch(r"\.final_model\.zip\..*\.tmp", left)
    # the folder then holds a partial run for train: its outputs include that file
    from experiments import train as T

    assert any(Path(left).match(pat) for pat in T.RUN_OUTPUTS)
    atomic.write_json(tmp_path / "r.json", {"x": float("nan"), "y": [1.5, float("inf")]})
    assert (tmp_path / "r.json").read_text().split() == ['{', '"x":', 'null,', '"y":', '[',
                                                         '1.5,', 'null', ']', '}']  # fmt: skip
    assert oct((tmp_path / "r.json").stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    import os

    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_overwrite_clears_only_a_runs_outputs(tmp_path):
    from experiments import train as T

    _cli_files(tmp_path)
    out = T.run_folder(tmp_path / "partial", overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert T.run_folder(tmp_path / "partial") == out  # now empty of outputs: accepted


def test_ship_with_a_bad_name_writes_nothing(tmp_path, monkeypatch):
    from experiments import train as T

    _cli_files(tmp_path)
    (tmp_path / "run_ok" / "final_model.zip").write_bytes(b"PK")
    monkeypatch.setattr(T, "PRETRAINED_DIR", tmp_path / "pretrained")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    for name in ("mytest", "ppo_seed0", "sac_seed7"):
        with pytest.raises(CLIError, match=rf"--ship '{name}': a shipped agent is named"):
            _cli(["train", "--from-run", "{tmp}/run_ok", "--ship", name, "--checkpoint", "5"],
                 tmp_path)  # fmt: skip
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_interrupted_train_leaves_a_partial_run_that_a_new_train_refuses(tmp_path, sig):
    """Ctrl-C (SIGINT to the process group) or SIGTERM during training: one line, status
    130 / 143, no run.json, whole checkpoints; a new train into the folder is refused until
    --overwrite, which starts afresh."""
    import json
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    argv = ["--algo", "ppo", "--seed", "3", "--timesteps", "1000000", "--n-envs", "2",
            "--hyperparams", "n_steps=32", "batch_size=64", "n_epochs=1", "--eval-freq", "64",
            "--eval-episodes", "1", "--checkpoint-freq", "64", "--no-progress",
            "--no-tensorboard", "--env-kwargs", "max_episode_steps=40", "--out", str(out)]
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", "train", *argv], cwd=root,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 300
    while not list(out.glob("checkpoints/ppo_*_steps.zip")):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no checkpoint: {proc.communicate()}")
        time.sleep(0.1)
    signum = getattr(signal, sig)
    if sig == "SIGINT":
        os.killpg(proc.pid, signum)  # Ctrl-C: the whole process group
    else:
        os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=120)
    lines = err.strip().splitlines()
    assert proc.returncode == 128 + signum, err
    assert lines[-1] == (f"fourws: interrupted ({sig}); {out} holds the partial run (no "
                         "run.json); fourws train --overwrite starts it again")  # fmt: skip
    assert not any("Traceback" in line for line in lines), err
    assert not (out / "run.json").exists()
    from agents import load_policy

    for ckpt in out.glob("checkpoints/ppo_*_steps.zip"):  # whole files, each with its record
        assert json.loads(ckpt.with_suffix(".json").read_text())["seed"] == 3
        load_policy(ckpt, gym.make("FourWS-CurveRandom-v0"))
    if sig != "SIGINT":
        return
    with pytest.raises(CLIError, match=r"holds a partial run \(no run.json: it was killed or "
                                       r"failed\): best_model.json, best_model.zip, "
                                       r"checkpoints, evaluations.npz; pass --overwrite"):
        _cli(["train", *argv], tmp_path)
    short = [*argv, "--timesteps", "64", "--checkpoint-freq", "1000", "--overwrite"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert _cli(["train", *short], tmp_path) == 0
    assert not list(out.glob("checkpoints/*"))  # the old run's checkpoints are gone
    rec = json.loads((out / "run.json").read_text())
    assert rec["n_timesteps"] == 64
    ev = np.load(out / "evaluations.npz")
    assert ev["timesteps"].tolist() == [64]
    assert rec["best_eval_mean_return"] == pytest.approx(ev["results"].mean(axis=1).max())


def _interrupted_script(script: str, stdout: str) -> None:
    """Run ``script`` (a command through ``guarded``) in a fresh interpreter: it ends as
    interrupted, in one line on stderr, status 130, having printed ``stdout``."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60, cwd=Path(__file__).resolve().parents[1])  # fmt: skip
    assert done.returncode == 130
    assert done.stderr.strip() == "fourws: interrupted (SIGINT)"
    assert done.stdout.strip() == stdout


def test_a_second_ctrl_c_after_an_interrupt_prints_no_traceback():
    """Once a command is interrupted it is ending: a Ctrl-C during its clean-up (here right
    after ``guarded`` returned, as an atexit handler would meet it) changes nothing."""
    script = (
        "import os, signal, sys, time\n"
        "from experiments.checks import guarded\n"
        "def fn(args):\n"
        "    raise KeyboardInterrupt\n"
        "rc = guarded(fn, None)\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "time.sleep(0.2)\n"
        "print('clean-up done', flush=True)\n"
        "sys.exit(rc)\n"
    )
    _interrupted_script(script, "clean-up done")


@pytest.mark.parametrize("then", ["returns", "checks"])
def test_a_ctrl_c_whose_exception_was_dropped_still_ends_the_command(then):
    """Python drops an exception raised where it cannot propagate (a weakref callback, a
    ``__del__``: "Exception ignored in ..."), here mimicked by code that swallows it: the
    command still ends as interrupted, at the next ``check_interrupted`` (a training's
    callback asks at every step) or when it returns."""
    script = (
        "import signal, sys\n"
        "from experiments.checks import check_interrupted, guarded\n"
        "class Held:\n"
        "    def __del__(self):\n"
        "        signal.raise_signal(signal.SIGINT)  # raised in __del__: Python drops it\n"
        "def fn(args):\n"
        "    Held()\n"
        f"    if {then == 'checks'!r}:\n"
        "        check_interrupted()\n"
        "        print('not reached', flush=True)\n"
        "    return 0\n"
        "sys.exit(guarded(fn, None))\n"
    )
    _interrupted_script(script, "")
