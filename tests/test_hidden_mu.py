"""The hidden-mu information setting (``observe_mu=False``): the observation's ``mu`` entry is
the nominal constant whatever the road, every other entry and the physics are the told-mu
env's bit for bit, the single and the vector env (SIMD blocks and car by car) agree, and
the flag is checked by name. The default (``observe_mu=True``) observes the scenario's mu."""

import gymnasium as gym
import numpy as np
import pytest

import fourws_gym  # noqa: F401
from fourws_gym import kernel as K
from fourws_gym.envs import layout
from fourws_gym.envs.config import EnvConfig

MU = layout.OBS_INDEX["mu"]
OTHERS = np.arange(layout.N_OBS) != MU
SPLIT = "FourWS-CurveSplitMuRandom-v0"  # mu per scenario and a low-friction patch


def _episode(env, seed, actions, options=None):
    """Observations, rewards and the infos of one episode under ``actions`` (cycled)."""
    obs, _ = env.reset(seed=seed, options=options)
    out = {"obs": [obs], "reward": [], "beta": [], "F_yx": [], "mu": [], "a_y": []}
    for k in range(10_000):
        obs, reward, term, trunc, info = env.step(actions[k % len(actions)])
        out["obs"].append(obs)
        out["reward"].append(reward)
        for key in ("beta", "F_yx", "mu", "a_y"):
            out[key].append(info[key])
        if term or trunc:
            break
    return {k: np.array(v) for k, v in out.items()}


def _packed(env) -> float:
    """The env's packed flag ``C[C_OBSMU]``."""
    return env.unwrapped.config.pack(env.unwrapped.params)[layout.C_OBSMU]


def _actions(seed, n=40):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 2)).astype(np.float32)


def test_the_default_observes_the_scenarios_mu():
    cfg = EnvConfig()
    assert cfg.observation.observe_mu is True and cfg.flat()["observe_mu"] is True
    for mu in (0.55, 0.9):
        env = gym.make("FourWS-Curve-v0", mu=mu)
        obs, _ = env.reset(seed=0)
        assert _packed(env) == 1.0
        assert obs[MU] == np.float32(mu / layout.OBS_SCALES[MU])


@pytest.mark.parametrize("env_id", ["FourWS-Curve-v0", SPLIT, "FourWS-LaneChangeRandom-v0"])
def test_hidden_mu_reads_the_nominal_constant_and_the_rest_is_the_told_envs(env_id):
    """Over whole episodes of scenarios of different mu (and, on the split-mu curve, a patch
    along the road): the mu entry is MU_NOMINAL at every step, while the road's mu in info
    varies; every other entry, the reward and the physics equal the told env's bit for bit."""
    told = gym.make(env_id)
    hidden = gym.make(env_id, observe_mu=False)
    assert _packed(hidden) == 0.0
    nominal = np.float32(layout.MU_NOMINAL / layout.OBS_SCALES[MU])
    assert layout.MU_NOMINAL == 1.0 and nominal == 1.0
    road_mus, told_mus = set(), set()
    for seed in range(3):
        options = {"mu": (0.55, 0.75, 0.95)[seed]} if "Random" not in env_id else None
        a = _episode(told, seed, _actions(seed), options)
        b = _episode(hidden, seed, _actions(seed), options)
        assert len(b["reward"]) > 5
        np.testing.assert_array_equal(b["obs"][:, MU], nominal)
        np.testing.assert_array_equal(a["obs"][:, OTHERS], b["obs"][:, OTHERS])
        for key in ("reward", "beta", "F_yx", "mu", "a_y"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        told_mus.update(a["obs"][:, MU].tolist())
        road_mus.update(b["mu"].tolist())
    assert len(told_mus) == 3  # (the told env observes each scenario's own mu)
    assert len(road_mus) >= 3  # (the road's mu: per scenario, and on SPLIT a patch)


def test_the_split_mu_patch_is_not_announced():
    """On the split-mu curve the road's mu drops on the patch (info) but the hidden mu
    entry does not move."""
    env = gym.make("FourWS-CurveSplitMu-v0", observe_mu=False)
    ep = _episode(env, 0, [np.zeros(2, np.float32)])
    assert ep["mu"].min() == pytest.approx(0.5 * ep["mu"].max())
    assert np.all(ep["obs"][:, MU] == 1.0)


@pytest.mark.parametrize("simd", [True, False])
def test_single_env_equals_vector_env_with_hidden_mu(simd):
    """Each car of the vector env (the SIMD blocks, >= 16 cars, or car by car) gives the
    single env's observations, rewards, beta and F_yx, bit for bit, up to its episode end."""
    n = K.BLOCK // 2 + 4
    vec = gym.make_vec(SPLIT, num_envs=n, vectorization_mode="vector_entry_point",
                       simd=simd, observe_mu=False)  # fmt: skip
    assert vec.unwrapped.simd is simd  # (the path under test)
    single = gym.make(SPLIT, observe_mu=False)
    acts = _actions(7, n)
    obs, _ = vec.reset(seed=0)
    mus = vec.unwrapped.scenarios["mu"]
    assert len(set(mus.tolist())) == n  # (every car its own road)
    rows = {"obs": [obs], "reward": [], "beta": [], "F_yx": [], "end": []}
    for _ in range(200):
        obs, reward, term, trunc, info = vec.step(acts)
        for key, v in (("obs", obs), ("reward", reward), ("beta", info["beta"]),
                       ("F_yx", info["F_yx"]), ("end", term | trunc)):  # fmt: skip
            rows[key].append(v)
    rows = {k: np.array(v) for k, v in rows.items()}
    ended = 0
    for i in range(n):
        ep = _episode(single, i, [acts[i]])
        steps = len(ep["reward"])
        ends = np.flatnonzero(rows["end"][:, i])
        if ends.size:
            assert ends[0] + 1 == steps
            ended += 1
        m = min(steps, 200)
        np.testing.assert_array_equal(rows["obs"][: m + 1, i], ep["obs"][: m + 1])
        for key in ("reward", "beta", "F_yx"):
            np.testing.assert_array_equal(rows[key][:m, i], ep[key][:m], err_msg=key)
    assert np.all(rows["obs"][:, :, MU] == 1.0)
    assert ended >= 1


@pytest.mark.parametrize("bad", [0, 1, "False", None, 0.0])
def test_observe_mu_must_be_a_bool(bad):
    with pytest.raises(TypeError, match=f"observe_mu must be True or False, got {bad!r}"):
        gym.make("FourWS-Curve-v0", observe_mu=bad)
    with pytest.raises(TypeError, match="observe_mu must be True or False"):
        EnvConfig.from_kwargs(config={"observation": {"observe_mu": bad}})


def test_the_observation_section_by_config_and_its_fields_by_name():
    env = gym.make("FourWS-Curve-v0", config={"observation": {"observe_mu": False}})
    assert env.unwrapped.config.observation.observe_mu is False
    assert _packed(env) == 0.0
    with pytest.raises(TypeError, match=r"unknown field\(s\) of config\['observation'\]: mu"):
        gym.make("FourWS-Curve-v0", config={"observation": {"mu": False}})
    with pytest.raises(TypeError, match="did you mean 'observe_mu'"):
        gym.make("FourWS-Curve-v0", observe_m=False)
    cfg = EnvConfig.from_kwargs(observe_mu=False)
    assert EnvConfig.from_kwargs(**cfg.flat()) == cfg


def test_the_oracles_shipped_gains_serve_the_hidden_setting():
    """Constant gains act without reading the observation: the oracle's cache key, and so
    its shipped per-scenario gains, are the same whether mu is observed or not."""
    from agents.baselines import BoxOraclePolicy

    told = BoxOraclePolicy(gym.make("FourWS-CurveRandom-v0"))
    hidden = BoxOraclePolicy(gym.make("FourWS-CurveRandom-v0", observe_mu=False))
    assert hidden.config_key == told.config_key
