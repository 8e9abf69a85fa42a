# SAC hyperparameters, RL Zoo format (top-level key = env id); plain RL Zoo runs them
# (python -m rl_zoo3.train --algo sac ... -conf experiments/hyperparams/sac.yml); see ppo.yml
# for the section `fourws` (settings of `fourws train` that the Zoo does not read).
# SAC's defaults (one env, train_freq=1, gradient_steps=1, 256x256 nets) run ~60-80 env
# steps/s on these 2-core machines. Here: 8 cars of the native vector env, an update round
# every 2 vector steps (16 transitions) of 4 gradient steps (0.25 updates per sample, 4x
# fewer than the default) and 64x64 nets (as good as 128x128 on this task, 4x smaller
# .zip): ~580 steps/s while a PPO run shares the CPU (benchmarks/bench_train.py --sac).
# The shipped agents train these settings on the SBX backend (JAX; `fourws train --algo sac
# --backend sbx`, optional extra fourws-gym[sbx]): the same algorithm and settings, its update
# round compiled into one XLA call. Measured on the loaded 2-core machine, interleaved in one
# process: 805 vs 179 steps/s on SB3 (4.4x, 3.6-5.0x per round; bench_train.py --sac: 3.3x,
# 2.4-4.3x); 200k-step runs 354-433 steps/s (462-565 s) vs 115 steps/s (~1730 s) of the
# earlier SB3 agents. Validation J (the study's metric, 20 validation scenarios, all completed,
# 3 seeds): 0.174 +/- 0.037 vs 0.197 +/- 0.025 on SB3. Past learning_starts SB3 spends ~90 %
# of the time in the updates (train()), SBX ~63 %.
FourWS-CurveRandom-v0: &curve_random
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=False, norm_reward=True)"
  learning_rate: !!float 3e-4
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 2
  gradient_steps: 4
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[64, 64])"

FourWS-Curve-v0: &curve_nominal
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=False, norm_reward=True)"
  learning_starts: 5000
  train_freq: 2
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[64, 64])"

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
