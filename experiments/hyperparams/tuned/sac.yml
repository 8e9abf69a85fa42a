# SAC on the curve with mu hidden: the best trial of `fourws tune --algo sac --backend sbx
# --trials 20 --timesteps 60000 --env-kwargs observe_mu=false --hyperparams train_freq=2
# gradient_steps=4 batch_size=256 "policy_kwargs=dict(net_arch=[64, 64])" --seed 0`
# (searched: gamma, learning_rate, tau; the knobs that set the cost of an update fixed at the
# shipped file's, so that 20 trials fit the 2-core machine). The shipped sac-curve agents train
# it with `--hyperparams target_entropy=-6 --env-kwargs observe_mu=false w_rate=0.5` (see
# docs/STUDY.md, "A fair SAC"); the other families' entries are the same.
# With --backend sbx the hyperparameters caps_spatial, caps_temporal and caps_sigma add CAPS's
# smoothness terms to the actor's loss (experiments/backend_sbx.py); they are not in sac-curve's
# settings (docs/STUDY.md, "A fair SAC", has what they give on the curve).
FourWS-CurveRandom-v0: &sac_tuned
  n_envs: 8
  n_timesteps: 200000.0
  policy: MlpPolicy
  normalize: dict(norm_obs=False, norm_reward=True)
  learning_rate: 0.0013484213759752304
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.0013651740081977632
  gamma: 0.9974466211548487
  train_freq: 2
  gradient_steps: 4
  ent_coef: auto
  policy_kwargs: dict(net_arch=[64, 64])
  env_kwargs:
    observe_mu: false

FourWS-ObstacleAvoidanceRandom-v0:
  <<: *sac_tuned

FourWS-LaneChangeRandom-v0:
  <<: *sac_tuned

FourWS-CurveSplitMuRandom-v0:
  <<: *sac_tuned

fourws:
  FourWS-CurveRandom-v0:
    vec_env: native
  FourWS-ObstacleAvoidanceRandom-v0:
    vec_env: native
  FourWS-LaneChangeRandom-v0:
    vec_env: native
  FourWS-CurveSplitMuRandom-v0:
    vec_env: native
