# PPO on the curve with mu hidden: the best trial of `fourws tune --algo ppo --trials 20
# --timesteps 60000 --env-kwargs observe_mu=false --seed 0` (the whole search space of
# experiments/tune.py). Retrained 3 seeds x 1M steps for the SAC/PPO comparison of
# docs/STUDY.md ("A fair SAC"); the shipped ppo-curve agents keep experiments/hyperparams/ppo.yml.
FourWS-CurveRandom-v0:
  n_envs: 16
  n_timesteps: 1000000.0
  policy: MlpPolicy
  normalize: dict(norm_obs=False, norm_reward=True)
  n_steps: 32
  batch_size: 512
  n_epochs: 20
  gamma: 0.9737693836695246
  gae_lambda: 0.9974534418071076
  clip_range: 0.1
  ent_coef: 0.0001713636240652826
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: lin_0.0017683025064968892
  policy_kwargs: dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))
  env_kwargs:
    observe_mu: false
fourws:
  FourWS-CurveRandom-v0:
    vec_env: native
