# PPO hyperparameters, RL Zoo format (top-level key = env id). Plain RL Zoo runs them:
#   python -m rl_zoo3.train --algo ppo --env FourWS-CurveRandom-v0 --gym-packages fourws_gym \
#       -conf experiments/hyperparams/ppo.yml
# `fourws train` reads the same entries, plus its own settings from the section `fourws`
# (per env id; the Zoo reads only its env's entry): vec_env (native | dummy | subproc).
FourWS-CurveRandom-v0: &curve_random
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=False, norm_reward=True)"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: lin_3e-4
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

FourWS-Curve-v0: &curve_nominal
  n_envs: 16
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=False, norm_reward=True)"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: !!float 3e-4
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

# The other families (split-mu curve, ISO 3888-1 lane change, ISO 3888-2 obstacle
# avoidance) reuse the curve's entries: no tuning of their own is known yet
# (`fourws tune --env <id>` searches them).
FourWS-CurveSplitMuRandom-v0:
  <<: *curve_random

FourWS-CurveSplitMu-v0:
  <<: *curve_nominal

FourWS-LaneChangeRandom-v0:
  <<: *curve_random

FourWS-LaneChange-v0:
  <<: *curve_nominal

FourWS-ObstacleAvoidanceRandom-v0:
  <<: *curve_random

FourWS-ObstacleAvoidance-v0:
  <<: *curve_nominal

fourws:
  FourWS-CurveRandom-v0:
    vec_env: native
  FourWS-CurveSplitMuRandom-v0:
    vec_env: native
  FourWS-LaneChangeRandom-v0:
    vec_env: native
  FourWS-ObstacleAvoidanceRandom-v0:
    vec_env: native
