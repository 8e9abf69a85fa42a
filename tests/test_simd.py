"""The batched SIMD path (kernel.step_block, the vector env's blocks of cars) against the
single-car step: the same bits, whatever the other cars of a block do, on one or two
threads; and the configurations it leaves to the single-car path."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from fourws_gym import VehicleParams
from fourws_gym import kernel as K
from fourws_gym.envs import ENVS, task
from fourws_gym.tires import MagicFormulaTire

H, N_SUB = 0.005, 10


def _rows(Z, name, k=1):
    return Z[K.BLOCK_ROW[name] : K.BLOCK_ROW[name] + k * K.BLOCK].reshape(k, K.BLOCK)


def _cars(rng, n):
    """States and inputs over the kernel's range: spinning, rolled beyond pi/4 (the long
    path of fcos), headings of many turns, lifted wheels, low friction."""
    X = np.zeros((n, K.N_STATE))
    X[:, K.S_V] = rng.uniform(-3, 3, n)
    X[:, K.S_P] = rng.uniform(-0.5, 0.5, n)
    X[:, K.S_R] = rng.uniform(-0.6, 0.6, n)
    X[:, K.S_PHI] = rng.uniform(-0.1, 0.1, n)
    X[:, K.S_PHI][:3] = (0.9, -0.95, 0.3)
    X[:, K.S_X], X[:, K.S_Y] = rng.uniform(-500, 500, (2, n))
    X[:, K.S_PSI] = rng.uniform(-40, 40, n)
    DF, DR = rng.uniform(-0.15, 0.15, n), rng.uniform(-0.09, 0.09, n)
    return X, DF, DR, rng.uniform(8, 40, n), rng.uniform(0.3, 1.0, n)


def _step_block(P, X, DF, DR, U, MU, steps):
    Z = np.zeros(K.BLOCK_LEN)
    _rows(Z, "V", K.N_STATE)[:] = X.T
    for name, v in (("delta_f", DF), ("delta_r", DR), ("U", U), ("mu", MU)):
        _rows(Z, name)[0] = v
    for _ in range(steps):
        K.step_block(Z, P, H, N_SUB)
    return _rows(Z, "V", K.N_STATE).T.copy(), _rows(Z, K.OUTPUT_FIELDS[0], K.N_OUT).T.copy()


def _step_cars(P, X, DF, DR, U, MU, steps):
    X = X.copy()
    OUT = np.zeros((len(X), K.N_OUT))
    W = np.zeros((5, K.N_STATE))
    for i in range(len(X)):
        for _ in range(steps):
            K.step(3, X[i], DF[i], DR[i], U[i], MU[i], P, H, N_SUB, W, OUT[i])
    return X, OUT


@pytest.mark.parametrize(
    "car",
    [
        VehicleParams.reference(),
        VehicleParams.from_name("vw_vanagon"),
        dataclasses.replace(  # different front / rear data, the asymmetric MF terms on
            VehicleParams.reference(), tire_rear=MagicFormulaTire.pacejka_205_60r15(False)
        ),
    ],
    ids=["bmw_320i", "vw_vanagon", "asymmetric_rear_mf"],
)
def test_step_block_equals_step_bit_for_bit(car):
    P = K.pack_params(car)
    assert K.batch_supported(3, P)
    args = _cars(np.random.default_rng(1), K.BLOCK)
    lifted = []
    for steps in (1, 40):
        Xb, Ob = _step_block(P, *args, steps)
        Xs, Os = _step_cars(P, *args, steps)
        np.testing.assert_array_equal(Xb, Xs)
        np.testing.assert_array_equal(Ob, Os)
        lifted.append(Ob[:, K.O_LIFT].sum())
    assert 0 < lifted[0] < K.BLOCK  # some cars lifted a wheel, some did not


def test_a_block_column_depends_on_its_car_only():
    """Cars permuted among the columns, and one car's state NaN: every other car's bits
    are unchanged."""
    P = K.pack_params(VehicleParams.reference())
    X, DF, DR, U, MU = _cars(np.random.default_rng(2), K.BLOCK)
    Xb, Ob = _step_block(P, X, DF, DR, U, MU, 3)
    perm = np.random.default_rng(3).permutation(K.BLOCK)
    Xp, Op = _step_block(P, X[perm], DF[perm], DR[perm], U[perm], MU[perm], 3)
    np.testing.assert_array_equal(Xp, Xb[perm])
    np.testing.assert_array_equal(Op, Ob[perm])
    X2 = X.copy()
    X2[5, K.S_V] = np.nan
    Xn, On = _step_block(P, X2, DF, DR, U, MU, 3)
    assert np.isnan(Xn[5, K.S_V])
    keep = np.arange(K.BLOCK) != 5
    np.testing.assert_array_equal(Xn[keep], Xb[keep])
    np.testing.assert_array_equal(On[keep], Ob[keep])


def _vec(env_id, n, **kw):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def _rollout(env, seed, steps, n):
    """Every step's results and the cars' rows, under seeded random actions."""
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)[0]]
    for _ in range(steps):
        obs, rew, term, trunc, info = env.step(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
        out += [obs, rew, term, trunc, env.unwrapped._BB.copy()]
        out += [info[k] for k in sorted(info) if k != "rewards"]
        out += [info["rewards"][k] for k in sorted(info["rewards"])]
    return out


@pytest.mark.parametrize("env_id", list(ENVS))
def test_vector_env_simd_equals_car_by_car(env_id):
    """Every registered id (nominal and randomised scenarios), across episode ends: the
    SIMD blocks give the car-by-car step's observations, rewards, flags, info and rows."""
    n = K.BLOCK + 5  # two blocks, the second with unused columns
    simd, cars = _vec(env_id, n), _vec(env_id, n, simd=False)
    assert simd.unwrapped.simd and not cars.unwrapped.simd
    a, b = _rollout(simd, 4, 120, n), _rollout(cars, 4, 120, n)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    ends = sum(int(np.sum(x)) for x in a[3::9] + a[4::9])  # (term, trunc of each step)
    assert ends >= 1 or env_id.endswith("-v0") and "Random" not in env_id


def test_two_threads_equal_one_and_runs_are_deterministic():
    n = 3 * K.BLOCK - 7
    one = _rollout(_vec("FourWS-LaneChangeRandom-v0", n), 9, 80, n)
    two = _rollout(_vec("FourWS-LaneChangeRandom-v0", n, num_threads=2), 9, 80, n)
    again = _rollout(_vec("FourWS-LaneChangeRandom-v0", n), 9, 80, n)
    for x, y, z in zip(one, two, again, strict=True):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)


def test_the_single_cars_wheel_loops_are_one_pass_of_at_most_four_lanes():
    """The single-car step's loops over the four wheels (kernel._wheel_sums, the stages';
    kernel._wheel_outputs, the outputs at the final state) compile to SIMD vectors of at
    most 4 doubles on every CPU: a wider vector (8 lanes with AVX-512 on AMD) has its
    vector loop for 8 or more wheels, and the four wheels take its scalar remainder. (The
    optimised LLVM IR of functions that hold the loops alone.)"""
    import re

    import numba as nb

    from fourws_gym.fastmath import FM, NO_NRT

    @nb.njit(cache=False, error_model="numpy")
    def sums(P, V, r):
        return K._wheel_sums(P, None, V, r, 20.0, 0.05, 0.01, 2.0, 300.0, 250.0, 1.0)

    # (a dispatcher of its own, with the kernel's options, whose IR is not cached)
    outputs = nb.njit(cache=False, error_model="numpy", fastmath=FM, **NO_NRT)(
        K._wheel_outputs.py_func
    )
    P = K.pack_params(VehicleParams.reference())
    sums(P, 0.1, 0.2)
    out = np.zeros(K.N_OUT)
    outputs(P, None, 0.1, 0.2, 20.0, 0.05, 0.01, 2.0, 2.1, 0.1, 300.0, 250.0, 1.0, out)
    for fn in (sums, outputs):
        ir = fn.inspect_llvm(fn.signatures[0])
        lanes = {int(n) for n in re.findall(r"<(\d+) x double>", ir)}
        assert lanes and max(lanes) <= 4, (fn, lanes)
    want = np.zeros(K.N_OUT)  # the outputs, wheel by wheel (kernel._wheel_row)
    for j in range(4):
        alpha, Fy, Fz, _ = K._wheel_row(P, j, None, 0.1, 0.2, 20.0, 0.05, 0.01, 2.0, 2.1, 0.1,
                                        300.0, 250.0, 1.0)  # fmt: skip
        want[K.O_ALPHA + j], want[K.O_FY + j], want[K.O_FZ + j] = alpha, Fy, Fz
    np.testing.assert_array_equal(out, want)


def test_simd_step_shapes_and_dtypes():
    n = 5
    env = _vec("FourWS-CurveRandom-v0", n, num_threads=2)
    obs, _ = env.reset(seed=0)
    obs, rew, term, trunc, info = env.step(np.zeros((n, 2), np.float32))
    assert obs.shape == (n, task.N_OBS) and obs.dtype == np.float32
    assert rew.shape == (n,) and rew.dtype == np.float64
    assert term.dtype == bool and trunc.dtype == bool and term.shape == trunc.shape == (n,)
    assert info["beta"].shape == (n,) and info["termination"].dtype == np.int64
    assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)


@pytest.mark.parametrize(
    "kw",
    [{"tire": "calspan"}, {"tire": "linear"}, {"model": "II"}, {"model": "I"}, {"n_newton": 2}],
    ids=lambda kw: "-".join(f"{k}={v}" for k, v in kw.items()),
)
def test_other_configurations_take_the_single_car_step(kw):
    n = 3
    env = _vec("FourWS-CurveRandom-v0", n, **kw)
    assert not env.unwrapped.simd
    obs, _ = env.reset(seed=1)
    for _ in range(5):
        obs, *_ = env.step(np.full((n, 2), 0.3, np.float32))
    assert np.all(np.isfinite(obs))
    with pytest.raises(ValueError, match="simd=True runs Model III with Magic Formula tyres"):
        _vec("FourWS-CurveRandom-v0", n, simd=True, **kw)
    with pytest.raises(ValueError, match="num_threads=2 needs the SIMD path"):
        _vec("FourWS-CurveRandom-v0", n, num_threads=2, **kw)


def test_small_vector_envs_step_car_by_car_unless_asked():
    """Under half a block of cars the default is the car-by-car step (a block's lanes cost
    about two cars); simd=True or threads take the blocks."""
    assert not _vec("FourWS-CurveRandom-v0", K.BLOCK // 2 - 1).unwrapped.simd
    assert _vec("FourWS-CurveRandom-v0", K.BLOCK // 2).unwrapped.simd
    assert _vec("FourWS-CurveRandom-v0", 1, simd=True).unwrapped.simd
    assert _vec("FourWS-CurveRandom-v0", 1, num_threads=2).unwrapped.simd


def test_simd_and_threads_arguments_are_checked():
    with pytest.raises(ValueError, match="num_threads must be an integer >= 1"):
        _vec("FourWS-Curve-v0", 2, num_threads=0)
    with pytest.raises(TypeError, match="num_threads must be an integer"):
        _vec("FourWS-Curve-v0", 2, num_threads=1.5)
    with pytest.raises(TypeError, match="simd must be True or False"):
        _vec("FourWS-Curve-v0", 2, simd="yes")
    with pytest.raises(ValueError, match="num_threads=2 needs the SIMD path"):
        _vec("FourWS-Curve-v0", 2, num_threads=2, simd=False)


@pytest.mark.parametrize(
    "controller, plant", [("box", None), ("box-oracle", None), ("2ws", "calspan")]
)
def test_evaluation_episodes_equal_single_env_episodes(controller, plant):
    """The harness's vector-env episodes (SIMD blocks; car by car on the CALSPAN plant)
    equal each scenario driven in its own single env, step for step."""
    from agents import load_policy
    from experiments import evaluate as E

    scenarios = E.test_scenarios(3) + [None]
    agent = E.expand_controllers([controller])[0]
    kw = E.plant_kwargs(plant) if plant else {}
    runs = E.run_episodes(agent, scenarios, E.RANDOM_ENV, traces=True, plant=kw)
    for sc, (metrics, trace) in zip(scenarios, runs, strict=True):
        env = gym.make(E.RANDOM_ENV, **kw)
        obs, _ = env.reset(seed=0, options=sc)
        pol = load_policy(controller, env)
        beta, reward = [], []
        while True:
            obs, r, term, trunc, info = env.step(pol.predict(obs, deterministic=True)[0])
            beta.append(info["beta"])
            reward.append(r)
            if term or trunc:
                break
        np.testing.assert_array_equal(trace["beta"], beta)
        np.testing.assert_array_equal(trace["reward"], reward)
        assert metrics["termination"] == info["termination"]


def test_sb3_adapter_takes_the_simd_path():
    from fourws_gym.sb3 import NativeVecEnv

    n = K.BLOCK
    fast = NativeVecEnv("FourWS-CurveRandom-v0", n_envs=n, seed=3, num_threads=2)
    cars = NativeVecEnv("FourWS-CurveRandom-v0", n_envs=n, seed=3, simd=False)
    assert fast.venv.unwrapped.simd and fast.venv.unwrapped.num_threads == 2
    assert not cars.venv.unwrapped.simd
    np.testing.assert_array_equal(fast.reset(), cars.reset())
    rng = np.random.default_rng(0)
    for _ in range(60):
        act = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        (oa, ra, da, ia), (ob, rb, db, ib) = fast.step(act), cars.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        assert [x["beta"] for x in ia] == [y["beta"] for y in ib]
