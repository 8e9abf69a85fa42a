"""Scenario families of the study: one :class:`Family` per manoeuvre in :data:`FAMILIES`.

A family names its nominal and randomised env ids, the keys of its scenarios, how many
held-out test scenarios it draws, its default controllers and the plants of its
robustness sets. Everything else (episodes, pairing, tables, figures) is the protocol's
(:mod:`experiments.study`), the same for every family. The band drawn in the figures is
read from the family's course (``Course.band_at``), and a scenario's stratum is its peak
steady-state lateral demand U^2 kappa_max / (mu g) (:func:`demand`) below or above
:data:`STRATUM_LIMIT`; a family's test set (:meth:`Family.test_set`) holds a third of its
scenarios above.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

import fourws_gym  # noqa: F401  (registers the envs)

TEST_SEED = 2_000_000
#: A scenario's stratum: its peak steady lateral demand U^2 kappa_max / (mu g) below or above.
STRATUM_LIMIT = 0.75
STRATA = ("below", "above")
STRATUM_TITLES = {"below": f"demand ≤ {STRATUM_LIMIT:g} μg",
                  "above": f"demand > {STRATUM_LIMIT:g} μg"}  # fmt: skip
#: Plants for the robustness sets: env arguments no controller was tuned or trained with.
PLANT_LABELS = {
    "calspan": "CALSPAN tyre instead of the Magic Formula",
    "heavy": "mass and yaw inertia +15 %",
    "low-mu": "road mu 20 % below the observed value",
}
#: Information settings: what the controllers observe, as env arguments, the study's primary
#: one first. "hidden-mu": the observation's mu entry is the nominal constant (what on-board
#: sensors and a beta estimator give); "told-mu": the road's mu is an observation element.
SETTINGS = {"hidden-mu": {"observe_mu": False}, "told-mu": {}}
SETTING_TITLES = {"hidden-mu": "μ hidden", "told-mu": "μ told"}


def setting_of(env_kwargs: dict[str, Any]) -> str:
    """The information setting that an agent recorded with env arguments ``env_kwargs`` was
    trained in: ``"hidden-mu"`` where they say ``observe_mu=False``, else ``"told-mu"``."""
    return "hidden-mu" if env_kwargs.get("observe_mu") is False else "told-mu"
#: The curve's controllers; the other families add their own laws and agents. ``ppo``: the
#: curve's PPO trained with mu told; ``ppo-curve`` / ``sac-curve``: PPO and the tuned SAC
#: trained with mu hidden (on the other families: transfer); ``ppo-<family>``: trained on that
#: family with mu hidden, ``ppo-told-<family>`` with mu told; ``ppo-residual-curve``: PPO's
#: correction of ``state-feedback`` (:mod:`agents.residual`), mu hidden (on the lane change,
#: ``ppo-residual-lanechange``, of ``box-scheduled-lanechange``). The ``sac`` agents
#: (mu told) and ``sac-lanechange`` are loadable but not the study's: their rear steer
#: chatters, its rate RMS above 1.5x their family's PPO's (docs/STUDY.md, "A fair SAC").
CURVE_CONTROLLERS = ("box", "box-scheduled", "state-feedback", "state-feedback-gated",
                     "box-oracle", "2ws",
                     "zero-sideslip", "ppo", "ppo-curve", "sac-curve",
                     "ppo-residual-curve")  # fmt: skip


def plant_kwargs(name: str) -> dict[str, Any]:
    """Env arguments of a robustness plant (:data:`PLANT_LABELS`)."""
    if name == "calspan":
        return {"tire": "calspan"}
    if name == "heavy":
        from dataclasses import replace

        car = fourws_gym.VehicleParams.reference()
        f = 1.15
        return {"params": replace(car, m=car.m * f, m_s=car.m_s * f, m_uf=car.m_uf * f,
                                  m_ur=car.m_ur * f, I_z=car.I_z * f)}  # fmt: skip
    if name == "low-mu":
        return {"road_mu_factor": 0.8}
    raise ValueError(f"unknown plant {name!r}; valid: {', '.join(PLANT_LABELS)}")


@dataclass(frozen=True)
class Family:
    """One scenario family of the study.

    name : the ``--scenario`` value (``curve``, ``splitmu``, ``lanechange``).
    title : the family's name in the results document.
    nominal_env, random_env : registered ids of its nominal and randomised envs.
    scenario_keys : the keys of its scenario dicts (``speed``, ``mu``, ``direction`` and
        the scenario's own), in file order.
    n_test : held-out test scenarios it draws by default.
    controllers : its default controllers (``fourws compare``).
    plants : the plants of its robustness sets (:data:`PLANT_LABELS`).
    tuned : controllers tuned by the study itself on the family's nominal scenario (a
        label -> the ``box`` method and budget, constant gains; e.g. ``box-lane``).
    nominal_title : the title of its nominal table.
    """

    name: str
    title: str
    nominal_env: str
    random_env: str
    scenario_keys: tuple[str, ...]
    n_test: int
    controllers: tuple[str, ...]
    plants: tuple[str, ...] = tuple(PLANT_LABELS)
    tuned: tuple[str, ...] = ()
    nominal_title: str = ""
    units: dict[str, str] = field(default_factory=lambda: {"speed": "speed_m_s",
                                                           "radius": "radius_m"})  # fmt: skip

    def nominal_scenario(self) -> dict[str, Any]:
        """The nominal scenario: ``<nominal_env>.reset(seed=0)``'s."""
        return gym.make(self.nominal_env).unwrapped.scenario_of(0)

    def test_scenarios(self, n: int | None = None, seed: int = TEST_SEED) -> list[dict]:
        """Scenarios drawn as a new user draws them: scenario i from
        ``<random_env>.reset(seed=seed + i)`` (without running the car)."""
        env = gym.make(self.random_env).unwrapped
        return [env.scenario_of(seed + i) for i in range(self.n_test if n is None else n)]

    def test_set(self, n: int | None = None, seed: int = TEST_SEED) -> list[tuple[int, dict]]:
        """The study's held-out test set: ``n`` (default :attr:`n_test`) (seed, scenario)
        pairs of ``<random_env>``, a third of them above :data:`STRATUM_LIMIT` mu g
        (:func:`stratified_scenarios` from ``seed``)."""
        return stratified_scenarios(self.random_env, self.n_test if n is None else n, seed)

    def course(self, scenario: dict[str, Any] | None = None):
        """The course of ``scenario`` (default: the nominal one)."""
        env = gym.make(self.nominal_env).unwrapped
        env.reset(seed=0, options=scenario) if scenario else env.reset(seed=0)
        return env.course

    def band_at(self, s, scenario: dict[str, Any] | None = None):
        """The half-width of the tolerance band at arc length ``s`` of ``scenario``'s course
        (default: the nominal one; m): the band the figures draw."""
        return self.course(scenario).band_at(s)

    def stratum(self, scenario: dict[str, Any]) -> str:
        """``"below"`` or ``"above"``: :func:`stratum` of ``scenario`` on this family's
        randomised env."""
        return stratum(self.random_env, scenario)


FAMILIES = {
    "curve": Family(
        "curve", "The curve", "FourWS-Curve-v0", "FourWS-CurveRandom-v0",
        ("speed", "radius", "mu", "direction"), 50, CURVE_CONTROLLERS,
        nominal_title="Nominal curve (U 25 m/s, R 100 m, μ 1)",
    ),
    "splitmu": Family(
        "splitmu", "The split-μ curve (μ × 0.5 from 20 m to 80 m)", "FourWS-CurveSplitMu-v0",
        "FourWS-CurveSplitMuRandom-v0", ("speed", "radius", "mu", "direction"), 30,
        ("box", "box-splitmu", "box-scheduled", "box-scheduled-splitmu", "state-feedback-splitmu",
         "box-oracle", "2ws", "zero-sideslip", "ppo", "ppo-curve", "sac-curve", "ppo-splitmu",
         "sac-splitmu", "ppo-told-splitmu"),
        nominal_title="Nominal split-μ curve (U 20 m/s, R 100 m, μ 1, × 0.5 on 20-80 m)",
    ),
    "lanechange": Family(
        "lanechange", "The ISO 3888-1 lane change", "FourWS-LaneChange-v0",
        "FourWS-LaneChangeRandom-v0", ("speed", "mu", "direction"), 30,
        ("2ws", "zero-sideslip", "box", "box-scheduled", "box-lane", "box-lanechange",
         "box-scheduled-lanechange", "state-feedback-lanechange", "box-oracle", "ppo",
         "ppo-curve", "sac-curve", "ppo-lanechange", "ppo-told-lanechange",
         "ppo-residual-lanechange"),
        tuned=("box-lane",),
        nominal_title="Nominal ISO 3888-1 lane change (80 km/h, μ 1)",
    ),
}  # fmt: skip
CURVE = FAMILIES["curve"]


def family(name: str) -> Family:
    """The family named ``name``; ValueError naming the valid ones."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(f"unknown scenario family {name!r}; valid: "
                         f"{', '.join(FAMILIES)}") from None  # fmt: skip


_SCENARIOS: dict[tuple, Any] = {}  # (env id, env arguments) -> the env's Scenario object


def demand(env_id: str, scenario: dict[str, Any], env_kwargs: dict | None = None) -> float:
    """The scenario's peak steady-state lateral demand U^2 kappa_max / (mu f g) on the course
    of ``env_id`` (the sharpest part of its path; mu the scenario's, f the least factor of
    the course's friction patches, 1 without any; ``Scenario.demand``, as the randomised
    distributions bound it by ``max_lateral_acc``)."""
    key = (env_id, repr(sorted((env_kwargs or {}).items())))
    if key not in _SCENARIOS:
        env = gym.make(env_id, **(env_kwargs or {})).unwrapped
        _SCENARIOS[key] = env.scenario_class(env.config, env.params)
    return float(_SCENARIOS[key].demand(scenario))


def stratum(env_id: str, scenario: dict[str, Any]) -> str:
    """``"below"`` or ``"above"``: the scenario's :func:`demand` against
    :data:`STRATUM_LIMIT`."""
    return "above" if demand(env_id, scenario) > STRATUM_LIMIT else "below"


def stratified_scenarios(
    env_id: str,
    n: int,
    seed: int = TEST_SEED,
    env_kwargs: dict | None = None,
    upper_share: float = 1 / 3,
    max_draws: int = 100_000,
) -> list[tuple[int, dict[str, Any]]]:
    """A stratified test set: ``n`` (seed, scenario) pairs of ``env_id`` made with
    ``env_kwargs`` (e.g. ``max_lateral_acc=0.9``), scenario of seed ``seed + j`` drawn as
    ``reset(seed=seed + j)`` would, taken in seed order until ``round(upper_share * n)`` of
    them lie above :data:`STRATUM_LIMIT` mu g and the rest at or below it (the others
    skipped). ValueError when ``max_draws`` draws do not fill a stratum (the distribution
    does not reach it)."""
    if not 0.0 <= upper_share <= 1.0:
        raise ValueError(f"upper_share must be in [0, 1], got {upper_share!r}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n!r}")
    env = gym.make(env_id, **(env_kwargs or {})).unwrapped
    scn = env.scenario_class(env.config, env.params)
    want = {"above": round(upper_share * n)}
    want["below"] = n - want["above"]
    got: dict[str, list] = {"below": [], "above": []}
    for j in range(max_draws):
        if all(len(got[k]) == want[k] for k in STRATA):
            break
        sc = env.scenario_of(seed + j)
        k = "above" if scn.demand(sc) > STRATUM_LIMIT else "below"
        if len(got[k]) < want[k]:
            got[k].append((seed + j, sc))
    for k in STRATA:
        if len(got[k]) < want[k]:
            raise ValueError(
                f"{env_id} with {env_kwargs or {}}: {len(got[k])} of the {want[k]} scenarios "
                f"{STRATUM_TITLES[k]} in {max_draws} draws (the distribution's "
                f"max_lateral_acc bounds the demand)"
            )
    return sorted(got["below"] + got["above"])
