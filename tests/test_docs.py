"""The documents' contracts: docs/RESULTS.md is written by the commands (``--docs``),
section by section; the README is a front page that points at docs/; EXTENDING.md's
scenario runs as written."""

from pathlib import Path

import numpy as np

from experiments import evaluate as E
from experiments.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def test_write_docs_replaces_its_own_section_and_keeps_the_others(tmp_path):
    fig = tmp_path / "fig.png"
    fig.write_bytes(b"png")
    docs = tmp_path / "docs"
    docs.mkdir()
    path = E.write_docs(docs, "fourws compare", "Curve", "| a |\n|---|\n| 1 |\n", [fig])
    assert path == docs / "RESULTS.md"
    assert (docs / "fig.png").read_bytes() == b"png"
    E.write_docs(docs, "fourws lanechange", "Lane change", "| b |\n|---|\n| 2 |")
    E.write_docs(docs, "fourws compare", "Curve", "| a |\n|---|\n| 3 |")
    text = path.read_text()
    assert text.startswith(E.RESULTS_HEAD)
    assert "| 1 |" not in text and "| 3 |" in text and "| 2 |" in text
    assert text.count("## Curve") == 1 and text.count("## Lane change") == 1
    assert text.index("## Curve") < text.index("## Lane change")  # replaced in place
    assert f"Written by `fourws compare --docs {docs}` on {E.cpu_name()} (" in text
    assert text.endswith("<!-- written by fourws lanechange: end -->\n")


def test_compare_and_lanechange_take_docs():
    p = build_parser()
    assert p.parse_args(["compare", "--docs", "docs"]).docs == "docs"
    assert p.parse_args(["lanechange", "--docs", "docs"]).docs == "docs"
    assert p.parse_args(["compare"]).docs is None


def _block_after(text: str, heading: str) -> str:
    """The first ```python block after ``heading`` in ``text``."""
    rest = text[text.index(heading) :]
    start = rest.index("```python\n") + len("```python\n")
    return rest[start : rest.index("```", start)]


def test_extending_scenario_runs(monkeypatch):
    """docs/EXTENDING.md's scenario file, as written there, registered as the document says:
    single env, options, and the vector env give the same first step."""
    import importlib.util
    import sys

    import gymnasium as gym
    import numpy as np

    import fourws_gym.envs as envs

    text = (ROOT / "docs" / "EXTENDING.md").read_text()
    spec = importlib.util.spec_from_loader("fourws_gym.envs.s_bend", loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "fourws_gym.envs"
    monkeypatch.setitem(sys.modules, "fourws_gym.envs.s_bend", mod)
    exec(compile(_block_after(text, "## A scenario"), "EXTENDING.md", "exec"), mod.__dict__)
    monkeypatch.setitem(envs.SCENARIO_MODULES, "s_bend", "fourws_gym.envs.s_bend:FourWSSBendEnv")
    assert '"s_bend": "fourws_gym.envs.s_bend:FourWSSBendEnv"' in text
    env = mod.FourWSSBendEnv(scenario="s_bend", randomize=True)
    obs, info = env.reset(seed=3, options={"speed": 20.0, "direction": -1})
    scenario = info["scenario"]
    assert scenario["speed"] == 20.0 and scenario["direction"] == -1
    obs1, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert np.isfinite(obs1).all() and np.isfinite(reward) and not terminated
    from fourws_gym.envs.vector import FourWSVectorEnv

    v = FourWSVectorEnv(num_envs=1, scenario="s_bend", randomize=True)
    assert isinstance(v, gym.vector.VectorEnv)
    v.reset(options={"scenarios": [scenario]})
    vobs, vrew, *_ = v.step(np.zeros((1, 2), np.float32))
    np.testing.assert_array_equal(vobs[0], obs1)
    assert vrew[0] == reward
    env.close()
    v.close()


def test_readme_points_at_the_docs_it_names():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    for name in ("RESULTS.md", "PERFORMANCE.md", "SCALING.md", "EXTENDING.md", "CHANGELOG.md"):
        assert f"docs/{name}" in readme and (ROOT / "docs" / name).is_file(), name


def test_extending_controller_runs():
    """docs/EXTENDING.md's controller, defined beside agents.baselines' laws as written there,
    drives its example episode to the end, at half of zero-sideslip's gains."""
    import agents.baselines as B

    text = (ROOT / "docs" / "EXTENDING.md").read_text()
    section = text[text.index("## A controller") :]
    ns = dict(B.__dict__)
    exec(compile(_block_after(section, "**1. `agents/baselines.py`**"), "EXTENDING.md", "exec"), ns)
    example = _block_after(section, "It drives any env")
    assert "from agents.baselines import HalfSideslipPolicy" in example
    out = {"HalfSideslipPolicy": ns["HalfSideslipPolicy"]}
    exec(compile(example.replace("from agents.baselines import HalfSideslipPolicy", ""),
                 "EXTENDING.md", "exec"), out)  # fmt: skip
    assert out["truncated"] and not out["terminated"]  # the whole path driven
    half, full = ns["HalfSideslipPolicy"](out["env"]), B.ZeroSideslipPolicy(out["env"])
    obs = out["obs"][None]
    np.testing.assert_allclose(np.array(half.gains(obs)), 0.5 * np.array(full.gains(obs)))
