"""The registry of the classical controllers: one entry per name, giving its scenario family,
its kind of law and its shipped file(s).

``agents.load_policy(name, env)`` loads any of them (:func:`load_baseline`); the tuned laws'
files are written by ``fourws optimize`` (the ``command`` each file records):

| name | family | kind | file (hidden-mu file) |
|------|--------|------|-----------------------|
| box | curve | constant | box_gains.json (tuned on the nominal curve) |
| box-lanechange, box-splitmu | lanechange, splitmu | constant | box_<family>.json |
| box-scheduled | curve | scheduled | box_scheduled.json (box_scheduled_hidden.json) |
| box-scheduled-<family> | <family> | scheduled | box_scheduled_<family>.json (..._hidden.json) |
| state-feedback | curve | state-feedback | state_feedback.json |
| state-feedback-<family> | <family> | state-feedback | state_feedback_<family>.json |
| state-feedback-gated | curve | gated-state-feedback | state_feedback_gated.json (its gate) |
| box-obstacle | obstacle | pass-constant | box_obstacle.json (for the pass speed) |
| box-scheduled-obstacle | obstacle | pass-scheduled | box_scheduled_obstacle.json (U alone) |
| state-feedback-obstacle | obstacle | state-feedback | state_feedback_obstacle.json (pass speed) |
| box-oracle | any | oracle | box_oracle.json (the curve's test set, pre-tuned) |
| 2ws, zero-sideslip | any | 2ws, zero-sideslip | none |

A scheduled law has two coefficient sets: in U and mu where the env observes mu, in U alone
where it does not (``observe_mu=False``; :class:`agents.baselines.BoxScheduledPolicy`).
The per-family laws are tuned on their family's training scenarios (constant gains: one
pair for all of them), by Box's Complex method with the budget of :mod:`agents.tuning`.
This module imports no controller until one is loaded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

#: The scenario families with per-family laws, beside the curve's.
FAMILIES = ("curve", "lanechange", "splitmu")
#: Kinds of law: kind -> "module:class" (in :mod:`agents`).
KINDS = {
    "constant": "baselines:BoxTunedPolicy",
    "scheduled": "baselines:BoxScheduledPolicy",
    "state-feedback": "state_feedback:StateFeedbackPolicy",
    "gated-state-feedback": "beta_gate:GatedStateFeedbackPolicy",
    "oracle": "baselines:BoxOraclePolicy",
    "2ws": "baselines:TwoWSPolicy",
    "zero-sideslip": "baselines:ZeroSideslipPolicy",
    "pass-constant": "limit:BoxObstaclePolicy",
    "pass-scheduled": "limit:BoxScheduledObstaclePolicy",
}


@dataclass(frozen=True)
class Baseline:
    """One classical controller.

    name : what ``load_policy`` takes.
    family : the scenario family it is tuned for (``"any"``: not tuned on one).
    kind : its law (:data:`KINDS`).
    file : its shipped file in ``agents/pretrained/`` (None: nothing tuned).
    hidden_file : the file of the hidden-mu setting, for a law that reads mu (scheduled).
    tuned_on : ``"training"`` (the family's training scenarios), ``"nominal"``, ``"pass
        speed"`` (:mod:`agents.limit`), ``"selection"`` (a gate selected on a selection set,
        :mod:`agents.beta_gate`) or ``""``.
    env_kwargs : env arguments it needs (the action mode of a law of the rear angle).
    """

    name: str
    family: str
    kind: str
    file: str | None = None
    hidden_file: str | None = None
    tuned_on: str = ""
    env_kwargs: dict = field(default_factory=dict)

    def files(self) -> tuple[str, ...]:
        """Its shipped files (told and hidden setting)."""
        return tuple(f for f in (self.file, self.hidden_file) if f)


def _entries():
    yield Baseline("box", "curve", "constant", "box_gains.json", tuned_on="nominal")
    yield Baseline("box-scheduled", "curve", "scheduled", "box_scheduled.json",
                   "box_scheduled_hidden.json", "training")  # fmt: skip
    yield Baseline("state-feedback", "curve", "state-feedback", "state_feedback.json",
                   tuned_on="training", env_kwargs={"action_mode": "delta_r"})  # fmt: skip
    # state-feedback whose sideslip feedback a gate fades out (agents.beta_gate)
    yield Baseline("state-feedback-gated", "curve", "gated-state-feedback",
                   "state_feedback_gated.json", tuned_on="selection",
                   env_kwargs={"action_mode": "delta_r"})  # fmt: skip
    for fam in FAMILIES[1:]:
        yield Baseline(f"box-{fam}", fam, "constant", f"box_{fam}.json", tuned_on="training")
        yield Baseline(f"box-scheduled-{fam}", fam, "scheduled", f"box_scheduled_{fam}.json",
                       f"box_scheduled_{fam}_hidden.json", "training")  # fmt: skip
        yield Baseline(f"state-feedback-{fam}", fam, "state-feedback",
                       f"state_feedback_{fam}.json", tuned_on="training",
                       env_kwargs={"action_mode": "delta_r"})  # fmt: skip
    # tuned for the highest pass speed on the ISO 3888-2 obstacle avoidance (agents.limit)
    yield Baseline("box-obstacle", "obstacle", "pass-constant", "box_obstacle.json",
                   tuned_on="pass speed")  # fmt: skip
    yield Baseline("box-scheduled-obstacle", "obstacle", "pass-scheduled",
                   "box_scheduled_obstacle.json", tuned_on="pass speed")  # fmt: skip
    yield Baseline("state-feedback-obstacle", "obstacle", "state-feedback",
                   "state_feedback_obstacle.json", tuned_on="pass speed",
                   env_kwargs={"action_mode": "delta_r"})  # fmt: skip
    yield Baseline("box-oracle", "any", "oracle", "box_oracle.json")
    yield Baseline("2ws", "any", "2ws")
    yield Baseline("zero-sideslip", "any", "zero-sideslip")


#: name -> :class:`Baseline`
BASELINES: dict[str, Baseline] = {b.name: b for b in _entries()}


def baseline(name: str) -> Baseline:
    """The entry of ``name`` (any case); ValueError listing the valid names."""
    try:
        return BASELINES[str(name).lower()]
    except KeyError:
        raise ValueError(f"unknown classical controller {name!r}; valid: "
                         f"{', '.join(BASELINES)}") from None  # fmt: skip


def pretrained_file(file: str) -> Path:
    """The path of a shipped file of ``agents/pretrained/``."""
    from importlib import resources

    return Path(str(resources.files("agents").joinpath(f"pretrained/{file}")))


def policy_class(kind: str):
    """The controller class of a kind of law (:data:`KINDS`)."""
    import importlib

    module, cls = KINDS[kind].split(":")
    return getattr(importlib.import_module(f"agents.{module}"), cls)


def load_baseline(name: str, env):
    """The classical controller ``name`` for ``env`` (a fourws-gym env or its vector env),
    from its shipped file(s)."""
    b = baseline(name)
    if env is None:
        raise ValueError(f"load_policy({name!r}) needs the env it will drive")
    cls = policy_class(b.kind)
    if b.kind in ("constant", "state-feedback", "gated-state-feedback", "pass-constant",
                  "pass-scheduled"):  # fmt: skip
        policy = cls(env, path=pretrained_file(b.file))
    elif b.kind == "scheduled":
        policy = cls(env, path=pretrained_file(b.file),
                     hidden_path=pretrained_file(b.hidden_file))  # fmt: skip
    else:
        policy = cls(env)
    policy.name = b.name
    return policy
