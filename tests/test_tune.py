"""Hyperparameter sweeps (``fourws tune``) and the hyperparameter files through plain RL Zoo.

The sweep runs on a tiny budget (2 cars, one 64-step rollout, 2 validation episodes per
evaluation); what is tested is the contract: the SQLite study, its resumption, the best
trial written in the RL Zoo's format and read back by ``fourws train``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from experiments import train as T
from experiments import tune as U

optuna = pytest.importorskip("optuna")  # in the dev extra: CI runs these tests
ROOT = Path(__file__).resolve().parent.parent
ENV = "FourWS-CurveRandom-v0"
#: A sweep of one 64-step rollout of 2 cars per trial, 2 evaluations of 2 episodes of at most
#: 40 steps (2 s).
TINY = ["--timesteps", "64", "--n-evaluations", "2", "--eval-episodes", "2", "--n-envs", "2",
        "--env-kwargs", "max_episode_steps=40", "--hyperparams", "n_steps=32"]  # fmt: skip


def _tune(*argv) -> tuple[int, str]:
    from experiments.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["tune", *argv])
    return code, out.getvalue()


def _cli_error(argv) -> str:
    from experiments.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return err.getvalue().strip().splitlines()[-1]


def test_sweep_stores_resumes_and_writes_a_best_file_that_trains(tmp_path):
    out = tmp_path / "sweep"
    code, text = _tune("--algo", "ppo", "--trials", "2", "--out", str(out), *TINY)
    assert code == 0, text
    db = out / "study.db"
    assert db.is_file()
    storage = f"sqlite:///{db.resolve()}"
    study = optuna.load_study(study_name=f"ppo-{ENV}", storage=storage)
    assert len(study.trials) == 2
    # a second call resumes the same study: 2 trials more, numbered on
    code, text = _tune("--algo", "ppo", "--trials", "2", "--out", str(out), *TINY)
    assert code == 0, text
    assert "2 trial(s) stored" in text
    study = optuna.load_study(study_name=f"ppo-{ENV}", storage=storage)
    assert [t.number for t in study.trials] == [0, 1, 2, 3]
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert done and all(math.isfinite(t.value) for t in done)
    for t in done:  # two evaluations reported to the pruner, the objective the last one
        assert sorted(t.intermediate_values) == [1, 2]
        assert t.value == t.intermediate_values[2]
    # searched: the file's hyperparameters less the fixed n_steps; sampled values differ
    assert set(study.trials[0].params) == {d.name for d in U.SPACES["ppo"]} - {"n_steps_pow"}
    assert len({t.params["learning_rate"] for t in study.trials}) == 4
    # the best trial, in the RL Zoo's format, read by the train code's loader
    best_file = out / "best_hyperparams.yml"
    data = yaml.safe_load(best_file.read_text())
    assert set(data) == {ENV, T.PROJECT_SECTION}
    assert data[T.PROJECT_SECTION] == {ENV: {"vec_env": "native"}}
    hp = T.load_hyperparams("ppo", ENV, best_file)
    T.check_hyperparam_keys("ppo", hp, str(best_file))
    algo_kwargs, run = T.process_hyperparams(hp, "ppo")
    best = study.best_trial
    shipped = T.load_hyperparams("ppo", ENV)
    assert best.value == max(t.value for t in done)
    assert hp["gamma"] == pytest.approx(1 - best.params["one_minus_gamma"])
    assert hp["learning_rate"] == f"lin_{best.params['learning_rate']!r}"  # the file's form
    assert hp["batch_size"] == min(2 ** best.params["batch_size_pow"], 32 * 2)
    width = U.PPO_NETS[best.params["net_arch"]]
    assert algo_kwargs["policy_kwargs"] == {"log_std_init": -1.0,
                                            "net_arch": {"pi": width, "vf": width}}  # fmt: skip
    assert (hp["n_steps"], hp["n_envs"], run["n_timesteps"]) == (32, 2, 1_000_000)
    assert hp["env_kwargs"] == {"max_episode_steps": 40}
    assert hp["vf_coef"] == shipped["vf_coef"] and hp["normalize"] == shipped["normalize"]
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[0].startswith("number,state,value,n_evaluations")
    # ... and trains through `fourws train --hyperparams-file`
    from experiments.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["train", "--algo", "ppo", "--hyperparams-file", str(best_file),
                     "--timesteps", "64", "--eval-episodes", "1", "--out", str(tmp_path / "tr"),
                     "--no-progress", "--no-tensorboard"]) == 0  # fmt: skip
    rec = json.loads((tmp_path / "tr" / "run.json").read_text())
    assert rec["hyperparams"]["gamma"] == hp["gamma"] and rec["vec_env"] == "native"
    # a resumed study must keep its settings
    msg = _cli_error(["tune", "--algo", "ppo", "--trials", "1", "--out", str(out),
                      *TINY[:1], "128", *TINY[2:]])  # fmt: skip
    assert msg.startswith(f"fourws: error: --study-name 'ppo-{ENV}': the stored study was run "
                          "with other --timesteps (64, now 128)")  # fmt: skip
    msg = _cli_error(["tune", "--algo", "ppo", "--trials", "1", "--out", str(out), *TINY[:-1],
                      "n_steps=64"])  # fmt: skip
    assert "the stored study was run with other hyperparameters (n_steps: 32, now 64)" in msg


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_sampled_hyperparameters_are_valid_and_in_the_zoo_forms(algo):
    base = T.load_hyperparams(algo, ENV)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(30):
        trial = study.ask()
        params = {d.name: d.suggest(trial) for d in U.space(algo, set())}
        hp = {**base, **U.sampled_hyperparams(algo, params, base)}
        T.check_hyperparam_keys(algo, hp, "sample")
        kwargs, _ = T.process_hyperparams(hp, algo)
        assert 1 - 0.03 <= kwargs["gamma"] <= 1 - 1e-4
        rollout = hp["n_steps"] * hp["n_envs"] if algo == "ppo" else math.inf
        assert kwargs["batch_size"] == min(2 ** params["batch_size_pow"], rollout)
        assert 1e-5 <= (hp["learning_rate"] if algo == "sac" else
                        float(hp["learning_rate"][4:])) <= 2e-3  # fmt: skip
        if algo == "ppo":
            assert hp["learning_rate"].startswith("lin_")  # ppo.yml's schedule keeps its form
            assert kwargs["policy_kwargs"]["log_std_init"] == -1.0
            assert kwargs["policy_kwargs"]["net_arch"]["pi"] == U.PPO_NETS[params["net_arch"]]
            assert kwargs["clip_range"] in (0.1, 0.2, 0.3, 0.4)
        else:
            assert kwargs["policy_kwargs"]["net_arch"] == U.SAC_NETS[params["net_arch"]]
            assert 1 <= kwargs["train_freq"] <= 10 and 1 <= kwargs["gradient_steps"] <= 10
    fixed = U.space(algo, {"gamma", "policy_kwargs"})
    assert {d.sets for d in fixed} == {d.sets for d in U.SPACES[algo]} - {"gamma", "policy_kwargs"}


def test_tune_without_optuna_says_how_to_install_it(monkeypatch, tmp_path):
    # (the bad arguments of `fourws tune` are in test_sweep.CLI_BAD)
    monkeypatch.setitem(sys.modules, "optuna", None)  # `import optuna` raises ImportError
    msg = _cli_error(["tune", "--algo", "ppo", "--trials", "1", "--out", str(tmp_path)])
    assert msg == "fourws: error: fourws tune needs Optuna: pip install 'fourws-gym[tune]'"


def test_project_section_is_checked(tmp_path):
    f = tmp_path / "h.yml"
    entry = f"{ENV}:\n  n_steps: 32\n"
    f.write_text(f"{entry}  vec_env: dummy\nfourws:\n  {ENV}:\n    vec_env: native\n")
    msg = _cli_error(["train", "--algo", "ppo", "--hyperparams-file", str(f)])
    assert msg.endswith(f"fourws.{ENV}: vec_env is also set in the entry '{ENV}'; set it once")
    f.write_text(f"{entry}fourws:\n  {ENV}:\n    n_stepz: 3\n")
    msg = _cli_error(["train", "--algo", "ppo", "--hyperparams-file", str(f)])
    assert msg.endswith(f"fourws.{ENV}: unknown setting 'n_stepz'; valid: vec_env")
    # old-style files with vec_env in the entry are still read
    f.write_text(f"{entry}  vec_env: dummy\n")
    assert T.load_hyperparams("ppo", ENV, f)["vec_env"] == "dummy"


def test_shipped_and_tuned_files_run_through_plain_rl_zoo(tmp_path):
    pytest.importorskip("rl_zoo3")  # in the dev extra: CI runs this test
    # a file as `fourws tune` writes it, with sampled values
    base = T.load_hyperparams("sac", ENV)
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    params = {d.name: d.suggest(trial) for d in U.space("sac", set())}
    tuned = tmp_path / "tuned_sac.yml"
    tuned.write_text(T.zoo_file_text(ENV, {**base, **U.sampled_hyperparams("sac", params, base)}))
    small = {"ppo": ["n_envs:2", "n_steps:32", "batch_size:32", "n_epochs:1"],
             "sac": ["n_envs:2", "learning_starts:16", "batch_size:16"]}  # fmt: skip
    runs = [
        ["--algo", algo, "--env", ENV, "--gym-packages", "fourws_gym", "-conf", str(conf),
         "-n", "64", "--seed", "0", "--eval-freq", "-1", "--num-threads", "1", "--verbose", "0",
         "--log-folder", str(tmp_path / "zoo"), "--hyperparams", *small[algo]]
        for algo, conf in (("ppo", ROOT / "experiments/hyperparams/ppo.yml"),
                           ("sac", ROOT / "experiments/hyperparams/sac.yml"), ("sac", tuned))
    ]  # fmt: skip
    # a process of its own: importing rl_zoo3 patches Gymnasium's TimeLimit
    code = (
        "import json, sys\nfrom rl_zoo3.train import train\n"
        "for argv in json.loads(sys.argv[1]):\n    sys.argv = ['rl_zoo3.train', *argv]\n"
        "    train()\n"
    )
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    r = subprocess.run([sys.executable, "-c", code, json.dumps(runs)], capture_output=True,
                       text=True, env=env, timeout=600, check=False)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    models = sorted((tmp_path / "zoo").rglob(f"{ENV}.zip"))
    assert [m.parent.parent.name for m in models] == ["ppo", "sac", "sac"]


# --- faults: a killed or interrupted sweep -------------------------------------------------------
def test_stale_running_trials_are_failed_and_live_ones_kept():
    import socket

    study = optuna.create_study(direction="maximize")
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    dead = int(done.stdout)
    owners = [U.owner(),  # this process: running
              {"host": socket.gethostname(), "pid": dead, "started": 1},  # ended
              None,  # killed before its trial function recorded it
              {"host": socket.gethostname() + ".elsewhere", "pid": dead, "started": 1},
              {"host": socket.gethostname(), "pid": os.getpid(), "started": -1}]  # pid reused
    for rec in owners:
        t = study.ask()
        if rec is not None:
            t.set_user_attr("owner", rec)
    assert U.fail_stale_trials(optuna, study) == [1, 2, 4]
    states = [t.state.name for t in study.trials]
    assert states == ["RUNNING", "FAIL", "FAIL", "RUNNING", "FAIL"]
    assert U.fail_stale_trials(optuna, study) == []


#: TINY with trials too long to end by themselves (the test ends them).
LONG = [*TINY[:1], "100000", *TINY[2:]]


def _tune_process(out: Path) -> subprocess.Popen:
    """``fourws tune`` of one LONG trial in a subprocess, once its trial runs."""
    import time

    argv = [sys.executable, "-m", "experiments.cli", "tune", "--algo", "ppo", "--trials", "1",
            "--out", str(out), *LONG]  # fmt: skip
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            trials = optuna.load_study(study_name=f"ppo-{ENV}", storage=storage).trials
        except Exception:  # noqa: BLE001 - the storage or the study is not made yet
            trials = []
        if trials and trials[-1].state.name == "RUNNING" and "owner" in trials[-1].user_attrs:
            return proc
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"the trial never ran: {proc.communicate()}")


def test_killed_sweep_resumes_with_its_trial_failed_and_an_interrupted_one_fails_at_once(
        tmp_path, monkeypatch):  # fmt: skip
    import signal

    out = tmp_path / "sweep"
    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    proc = _tune_process(out)
    proc.kill()  # SIGKILL: trial 0 stays RUNNING in the storage
    proc.communicate()
    study = optuna.load_study(study_name=f"ppo-{ENV}", storage=storage)
    assert [t.state.name for t in study.trials] == ["RUNNING"]
    def at_once(trial):  # the resumed call's trial: the file's hyperparameters, at once
        trial.set_user_attr("hyperparams", {})
        return 1.0

    with monkeypatch.context() as m:
        m.setattr(U, "objective", lambda *a: at_once)
        code, text = _tune("--algo", "ppo", "--trials", "1", "--out", str(out), *LONG)
    assert code == 0, text
    assert (f"ppo-{ENV}: trial(s) 0 were left RUNNING by a process that has ended (killed); "
            "marked FAIL") in text  # fmt: skip
    study = optuna.load_study(study_name=f"ppo-{ENV}", storage=storage)
    assert [t.state.name for t in study.trials] == ["FAIL", "COMPLETE"]
    # Ctrl-C: the running trial is FAIL at once, one line, status 130, trials.csv written
    proc = _tune_process(out)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith("fourws: interrupted (SIGINT); the running trial is stored as "
                                "FAIL"), lines  # fmt: skip
    assert not any("Traceback" in line for line in lines), err
    study = optuna.load_study(study_name=f"ppo-{ENV}", storage=storage)
    assert [t.state.name for t in study.trials] == ["FAIL", "COMPLETE", "FAIL"]
    rows = (out / "trials.csv").read_text().splitlines()
    assert [r.split(",")[1] for r in rows[1:]] == ["FAIL", "COMPLETE", "FAIL"]


def test_sbx_backend_is_for_sac_only_and_a_study_stored_without_it_resumes_as_sb3(tmp_path):
    msg = _cli_error(["tune", "--algo", "ppo", "--backend", "sbx", "--trials", "1",
                      "--out", str(tmp_path / "x")])  # fmt: skip
    assert msg == "fourws: error: --backend sbx: SAC only (got --algo ppo)"
    assert not (tmp_path / "x").exists()
    # a study whose stored settings predate --backend: resumed by the default backend (sb3)
    out = tmp_path / "old"
    code, text = _tune("--algo", "ppo", "--trials", "1", "--out", str(out), *TINY)
    assert code == 0, text
    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    study = optuna.load_study(study_name=f"ppo-{ENV}", storage=storage)
    settings = dict(study.user_attrs["settings"])
    assert settings.pop("backend") == "sb3"
    study.set_user_attr("settings", settings)
    code, text = _tune("--algo", "ppo", "--trials", "1", "--out", str(out), *TINY)
    assert code == 0, text
    assert "1 trial(s) stored" in text
