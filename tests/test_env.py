"""FourWS-Curve-v0: API contracts, determinism, robustness, termination, vector env."""

import pickle

import gymnasium as gym
import numba as nb
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import fourws_gym  # noqa: F401  (registers the envs)
from fourws_gym import kernel as K
from fourws_gym.compiled import aot
from fourws_gym.envs import task

IDS = ["FourWS-Curve-v0", "FourWS-CurveRandom-v0"]


def rollout(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    rewards, flags = [], []
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        rows.append(obs)
        rewards.append(r)
        flags.append((te, tr))
        if te or tr:
            obs, _ = env.reset()
            rows.append(obs)
    return np.array(rows), np.array(rewards), flags


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", ["gains", "delta_r"])
def test_env_checkers(env_id, mode):
    env = gym.make(env_id, action_mode=mode)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (16,)
    _, r, te, tr, info = env.step(env.action_space.sample())
    assert type(r) is float and type(te) is bool and type(tr) is bool
    assert set(info["rewards"]) == {"beta", "drag", "error", "rate"}
    assert r == pytest.approx(sum(info["rewards"].values()))
    for key in ("beta", "F_yx", "lateral_error", "delta_f", "delta_r", "a_y"):
        assert np.isfinite(info[key])


def test_same_seed_same_trajectory():
    actions = np.random.default_rng(1).uniform(-1, 1, (400, 2)).astype(np.float32)
    a = rollout(gym.make("FourWS-CurveRandom-v0"), actions, seed=7)
    b = rollout(gym.make("FourWS-CurveRandom-v0"), actions, seed=7)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    c = rollout(gym.make("FourWS-CurveRandom-v0"), actions, seed=8)
    assert c[0].shape != a[0].shape or not np.array_equal(c[0], a[0])


def test_path_resampled_only_when_the_scenario_changes():
    """reset keeps the sampled path when (radius, direction) repeat and resamples it
    otherwise: an env that drove another curve first equals a fresh one."""
    actions = np.random.default_rng(2).uniform(-1, 1, (60, 2)).astype(np.float32)
    used = gym.make("FourWS-Curve-v0").unwrapped
    used.reset(seed=0, options={"radius": 80.0, "direction": "right"})
    path_80 = used._PATH.copy()
    used.reset(options={"radius": 80.0, "direction": "right"})
    np.testing.assert_array_equal(used._PATH, path_80)  # reused as is
    used.reset(options={"radius": 100.0, "direction": "left"})
    fresh = gym.make("FourWS-Curve-v0").unwrapped
    fresh.reset(seed=0)
    n = int(fresh._B[task.B_NPATH])
    assert int(used._B[task.B_NPATH]) == n
    np.testing.assert_array_equal(used._PATH[:, :n], fresh._PATH[:, :n])
    for a in actions:
        o1, r1, *_ = used.step(a)
        o2, r2, *_ = fresh.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_no_nan_over_10000_random_steps():
    env = gym.make("FourWS-CurveRandom-v0", action_mode="delta_r")
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.5, 1.5, (10_000, 2)).astype(np.float32)
    actions[::7] = np.sign(actions[::7])  # bang-bang stretches
    obs, _ = env.reset(seed=0)
    episodes = 0
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        assert np.all(np.abs(obs) <= task.OBS_CLIP)
        if te or tr:
            for k in ("episode_rms_beta", "episode_drag_work", "episode_max_abs_e_y"):
                assert np.isfinite(info[k])
            episodes += 1
            obs, _ = env.reset()
    assert episodes > 10


def test_leaving_the_band_terminates_with_penalty():
    env = gym.make("FourWS-Curve-v0", action_mode="delta_r", driver="kinematic")
    env.reset(seed=0)
    for _ in range(400):
        _, r, te, tr, info = env.step(np.array([1.0, 0.0], np.float32))  # rear 5 deg left
        if te or tr:
            break
    assert te and not tr
    assert info["termination"] == "band_exit"
    assert abs(info["lateral_error"]) > 1.5
    assert info["episode_max_abs_e_y"] > 1.5
    assert r < sum(info["rewards"].values()) - 1.0  # the termination penalty


def test_two_ws_with_kinematic_driver_understeers_out_of_the_band():
    """The open-loop kinematic driver (MODEL.md §7) asks the car for the path's
    curvature; the understeering reference car runs wide and leaves the band on the arc."""
    env = gym.make("FourWS-Curve-v0", action_mode="delta_r", driver="kinematic")
    env.reset(seed=0)
    while True:
        _, _, te, tr, info = env.step(np.zeros(2, np.float32))
        if te or tr:
            break
    assert info["termination"] == "band_exit" and info["lateral_error"] < -1.5  # outside
    assert info["s"] > 60.0  # past the entry straight and transition


def test_preview_driver_keeps_2ws_car_in_band():
    env = gym.make("FourWS-Curve-v0", action_mode="delta_r", driver="preview")
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, te, tr, info = env.step(np.zeros(2, np.float32))
        steps += 1
        if te or tr:
            break
    assert tr and not te
    assert info["episode_max_abs_e_y"] < 1.0
    assert info["s"] >= env.unwrapped.course.length


def test_actions_are_clipped_and_nan_rejected():
    env = gym.make("FourWS-Curve-v0")
    env.reset(seed=0)
    o1, r1, *_ = env.step(np.array([5.0, -7.0], np.float32))
    env.reset(seed=0)
    o2, r2, *_ = env.step(np.array([1.0, -1.0], np.float32))
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match="2 real numbers"):
        env.step(np.array([0.5], np.float32))


@pytest.mark.parametrize(
    "kwargs,exc,match",
    [
        ({"speed": -1.0}, ValueError, "speed must be >= 1.0"),
        ({"model": "IV"}, ValueError, "model must be one of"),
        ({"tire": "slick"}, ValueError, "tire must be one of"),
        ({"dt": 0.0}, ValueError, "dt must be > 0"),
        ({"control_period": 0.033}, ValueError, "whole multiple of dt"),
        ({"mu": float("nan")}, ValueError, "mu must be finite"),
        ({"radius": 20.0}, ValueError, "exceeds what the road can carry"),
        ({"action_mode": "torque"}, ValueError, "action_mode must be one of"),
        ({"driver": "human"}, ValueError, "driver must be one of"),
        ({"w_beta": -1.0}, ValueError, "w_beta must be >= 0"),
        ({"speed_range": (30.0, 20.0)}, ValueError, "low <= high"),
        ({"params": {"m": 1}}, TypeError, "params must be a VehicleParams"),
        ({"speeed": 25.0}, TypeError, "unknown env argument"),
        ({"render_mode": "ascii"}, ValueError, "render_mode"),
    ],
)
def test_invalid_config(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        gym.make("FourWS-Curve-v0", **kwargs)


def test_reset_options_and_scenario():
    env = gym.make("FourWS-Curve-v0")
    _, info = env.reset(seed=0, options={"speed": 20.0, "mu": 0.8, "direction": "right"})
    assert info["scenario"] == {"speed": 20.0, "radius": 100.0, "mu": 0.8, "direction": -1}
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"wind": 3.0})
    with pytest.raises(ValueError, match="speed"):
        env.reset(options={"speed": -3.0})


def test_right_hand_curve_mirrors_left():
    a = gym.make("FourWS-Curve-v0", direction="left", action_mode="delta_r")
    b = gym.make("FourWS-Curve-v0", direction="right", action_mode="delta_r")
    a.reset(seed=0)
    b.reset(seed=0)
    for k in range(60):
        act = np.array([0.3 * np.sin(0.1 * k), 0.0], np.float32)
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(-act)
        mirrored = np.array([-1] * 14 + [1, 1], np.float32)  # U and mu keep their sign
        np.testing.assert_allclose(ob, oa * mirrored, atol=1e-5)
        assert rb == pytest.approx(ra, rel=1e-9, abs=1e-12)


def test_episode_statistics_match_step_infos():
    env = gym.make("FourWS-Curve-v0", driver="preview")
    env.reset(seed=0)
    betas, drag, ey = [], [], []
    T = env.unwrapped.config.vehicle.control_period
    while True:
        _, _, te, tr, info = env.step(np.array([0.4, 0.0], np.float32))
        betas.append(info["beta"])
        drag.append(max(0.0, -info["F_yx"]) * 25.0 * T)
        ey.append(abs(info["lateral_error"]))
        if te or tr:
            break
    assert info["episode_rms_beta"] == pytest.approx(np.sqrt(np.mean(np.square(betas))), rel=1e-9)
    assert info["episode_drag_work"] == pytest.approx(sum(drag), rel=1e-9)
    assert info["episode_max_abs_e_y"] == pytest.approx(max(ey), rel=1e-12)


@pytest.mark.parametrize("model", ["I", "II"])
def test_other_models_run(model):
    env = gym.make("FourWS-Curve-v0", model=model, driver="preview")
    env.reset(seed=0)
    for _ in range(50):
        obs, r, te, tr, _ = env.step(np.zeros(2, np.float32))
    assert np.all(np.isfinite(obs)) and not te


def test_pickle_and_subprocvecenv_spawn():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = gym.make("FourWS-Curve-v0")
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    clone = pickle.loads(pickle.dumps(env))
    o1 = env.step(np.full(2, 0.2, np.float32))[0]
    o2 = clone.step(np.full(2, 0.2, np.float32))[0]
    np.testing.assert_array_equal(o1, o2)
    venv = SubprocVecEnv(
        [lambda: gym.make("fourws_gym:FourWS-CurveRandom-v0")] * 2, start_method="spawn"
    )
    try:
        venv.seed(3)
        obs = venv.reset()
        for _ in range(20):
            obs, r, done, infos = venv.step(np.zeros((2, 2), np.float32))
        assert obs.shape == (2, 16) and np.all(np.isfinite(obs))
    finally:
        venv.close()


def test_vector_env_equals_single_envs():
    n = 4
    kw = dict(max_episode_steps=1000)
    vec = gym.make_vec("FourWS-CurveRandom-v0", num_envs=n, vectorization_mode="vector_entry_point")
    ref = gym.vector.SyncVectorEnv([lambda: gym.make("FourWS-CurveRandom-v0", **kw)] * n)
    rng = np.random.default_rng(5)
    ov, _ = vec.reset(seed=11)
    orf, _ = ref.reset(seed=11)
    np.testing.assert_array_equal(ov, orf)
    ends = 0
    for _ in range(700):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        ov, rv, tv, trv, iv = vec.step(a)
        orf, rr, tr_, trr, ir = ref.step(a)
        np.testing.assert_allclose(ov, orf, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(rv, rr, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(tv, tr_)
        np.testing.assert_array_equal(trv, trr)
        ends += int(np.sum(tv | trv))
    assert ends >= 4  # autoreset exercised


def test_vector_env_same_step_autoreset():
    vec = gym.make_vec(
        "FourWS-Curve-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        autoreset_mode="same_step",
        action_mode="delta_r",
        driver="kinematic",
    )
    obs0, _ = vec.reset(seed=0)
    for _ in range(400):
        obs, r, te, tr, info = vec.step(np.ones((2, 2), np.float32))
        if np.any(te | tr):
            break
    assert "final_obs" in info and info["_final_obs"].all()
    np.testing.assert_array_equal(obs, obs0)  # reset within the step
    assert np.all(np.abs(info["final_obs"][:, 5]) > 1.0)  # e_y/1.5 beyond the band


def test_vector_env_rejects_bad_actions():
    vec = gym.make_vec("FourWS-Curve-v0", num_envs=3, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        vec.step(np.full((3, 2), np.nan))


def test_render_rgb_array_and_record_video(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = gym.make("FourWS-Curve-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2, np.float32))
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert frame.std() > 0
    env.close()
    rec = RecordVideo(gym.make("FourWS-Curve-v0", render_mode="rgb_array"), str(tmp_path),
                      episode_trigger=lambda e: True, disable_logger=True)  # fmt: skip
    rec.reset(seed=0)
    for _ in range(30):
        rec.step(np.zeros(2, np.float32))
    rec.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_numerical_trouble_ends_cleanly_and_work_buffers_cannot_leak():
    env = gym.make("FourWS-Curve-v0")
    u = env.unwrapped
    u._W[:] = np.nan  # garbage in the RK4 work buffer must never reach a state
    obs, _ = env.reset(seed=0)
    obs, r, te, tr, info = env.step(np.zeros(2, np.float32))
    assert np.all(np.isfinite(obs)) and np.isfinite(r) and not te
    u._B[0] = np.nan  # a non-finite state: ends the episode, says so, obs stays finite
    obs, r, te, tr, info = env.step(np.zeros(2, np.float32))
    assert te and info["termination"] == "numerical"
    assert np.all(np.isfinite(obs)) and np.isfinite(r) and r < 0
    for key in ("beta", "F_yx", "lateral_error", "a_y", "episode_rms_beta", "episode_drag_work"):
        assert np.isfinite(info[key]), key
    assert all(np.isfinite(v) for v in info["rewards"].values())
    obs, _ = env.reset(seed=0)
    assert np.all(np.isfinite(obs))


def test_step_info_block_is_the_rows_info_fields():
    """The compiled step returns exactly the row's INFO_FIELDS, in order."""
    env = gym.make("FourWS-Curve-v0").unwrapped
    env.reset(seed=0)
    values = task.env_step_info(env._B, env._C, env._PATH, env._P, env._W, env._out,
                                env._obs, 0.3, -0.2, False)  # fmt: skip
    assert len(values) == len(task.INFO_FIELDS)
    assert list(values) == env._B[task.B_INFO : task.B_INFO_END].tolist()
    assert task.INFO_FIELDS[0] == "beta" and task.INFO_FIELDS[-1] == "t"


def test_entry_picks_the_magic_formula_kernel_and_both_give_the_same_bits():
    """A Model III vehicle with Magic Formula tyres runs on the entries compiled for it alone
    (the kernel's MODEL_III_MF: no other model's or tyre's code); any other vehicle on the
    generic ones. On an MF vehicle both entries give the same bits, step after step."""
    def entries(**kw):  # the single env's and the car-by-car vector env's
        env = gym.make("FourWS-Curve-v0", **kw).unwrapped
        vec = gym.make_vec("FourWS-Curve-v0", num_envs=2, vectorization_mode="vector_entry_point",
                           simd=False, **kw).unwrapped  # fmt: skip
        return {**env.compiled_entries(rollout=True), **vec.compiled_entries()}

    # (through fourws_gym.compiled.aot: the ahead-of-time form where the install built it)
    mf = {"reset": task.env_step_info_mf, "rollout": task.env_run_mf,
          "cars": task.env_step_batch_mf}  # fmt: skip
    assert entries() == {part: aot.entry(fn) for part, fn in mf.items()}
    generic = {"reset": task.env_step_info, "rollout": task.env_run, "cars": task.env_step_batch}
    for kw in ({"model": "II"}, {"tire": "calspan"}, {"tire": "linear"}):
        assert entries(**kw) == {part: aot.entry(fn) for part, fn in generic.items()}, kw
    env = gym.make("FourWS-Curve-v0").unwrapped
    rows, obs = {}, {}
    for name in ("env_step_info", "env_step_info_mf"):
        env.reset(seed=3)
        fn = getattr(task, name)
        fn(env._B, env._C, env._PATH, env._P, env._W, env._out, env._obs, 0.0, 0.0, True)
        rng = np.random.default_rng(0)
        hist, ohist = [], []
        for _ in range(300):
            a0, a1 = rng.uniform(-1, 1, 2)
            fn(env._B, env._C, env._PATH, env._P, env._W, env._out, env._obs, a0, a1, False)
            hist.append(env._B.copy())
            ohist.append(env._obs.copy())
        rows[name], obs[name] = np.array(hist), np.array(ohist)
    np.testing.assert_array_equal(rows["env_step_info"], rows["env_step_info_mf"])
    np.testing.assert_array_equal(obs["env_step_info"], obs["env_step_info_mf"])
    assert np.abs(rows["env_step_info"][:, task.B_STATE + K.S_R]).max() > 0.05  # it turned


def test_the_step_calls_the_compiled_code_without_numbas_dispatch(monkeypatch):
    """With numba's dispatchers (no ahead-of-time build), the first reset resolves the step's
    entry to the machine code for the env's own buffers (the compiled overload's entry
    point, as the dispatcher would call it), and step() steps exactly as the dispatcher."""
    monkeypatch.setattr(aot, "_STATE", {"modules": [], "why": "off in this test"})
    fast, slow = (gym.make("FourWS-Curve-v0").unwrapped for _ in range(2))
    assert fast._step is fast._step_info is task.env_step_info_mf  # (before any reset)
    fast.reset(seed=4)
    slow.reset(seed=4)
    args = (fast._B, fast._C, fast._PATH, fast._P, fast._W, fast._out, fast._obs, 0.0, 0.0,
            False)  # fmt: skip
    sig = tuple(nb.typeof(a) for a in args)
    assert fast._step is task.env_step_info_mf.overloads[sig].entry_point
    slow._step = slow._step_info  # (the dispatcher, typing its arguments on every call)
    rng = np.random.default_rng(4)
    for _ in range(150):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = fast.step(a), slow.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1, i1) == (r2, te2, tr2, i2)
    assert not (te1 or tr1) and i1["s"] > 50.0  # (driven, within one episode)
    # arguments of other types than any compiled: the dispatcher itself (it types them)
    other = (fast._B.astype(np.float32), *args[1:])
    assert fast._stepper.direct_car(other[0], fast._PATH, fast._obs) is task.env_step_info_mf


def test_an_action_of_any_real_dtype_or_byte_order_is_read_as_its_values():
    """float32 and float64 arrays are read by tolist, other real dtypes, byte orders and
    sequences through np.asarray: the same two floats, the same step."""
    env = gym.make("FourWS-Curve-v0", action_mode="delta_r").unwrapped  # (read at once)
    forms = [np.array([0.5, -0.25], dt) for dt in ("<f8", "<f4", "f2", ">f8", ">f4", "g")]
    forms += [[0.5, -0.25], (np.float32(0.5), -0.25), np.array([0.5, -0.25])[::-1][::-1]]
    steps = []
    for a in forms:
        env.reset(seed=1)
        obs, r, te, tr, info = env.step(a)
        steps.append((obs.tolist(), r, te, tr, info))
    assert all(s == steps[0] for s in steps[1:])
    env.reset(seed=1)
    assert env.step(np.array([0.25, -0.25], np.float32))[4] != steps[0][4]  # (it reads a0)
