# RL Baselines3 Zoo hyperparameters for PPO on the overtaking envs: the settings of
# benchmarks/train.py (HYPERPARAMETERS["ppo"], DEFAULT_N_ENVS["ppo"], env_config_for("ppo")),
# checked against them by tests/test_rl_zoo_config.py. Used by `./run.sh zoo train --algo ppo ...`
# (passed as --conf-file). n_timesteps is the budget of the shipped PPO checkpoints (docs/rl.md) (300k; SB3 ends
# on a full 2048-step rollout, so 301056 steps are run); override it with -n.
overtake-v0:
  env_kwargs:
    config:
      action:
        type: continuous
        normalized: true
  policy: MlpPolicy
  n_envs: 4
  n_timesteps: 300000
  n_steps: 512
  batch_size: 128
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  # The two strings below are eval()ed by rl_zoo3's ExperimentManager. The Monitor logs the
  # same info keys as benchmarks.train (MONITOR_KEYWORDS).
  monitor_kwargs: "dict(info_keywords=('is_success', 'crashed', 'offroad'))"
  # As benchmarks.train.build_model: the extractor maps the bounded observation onto [-1, 1]
  # by its Box bounds (benchmarks.features_extractor: the import path checkpoints pickle).
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0,
    features_extractor_class=__import__('benchmarks.features_extractor', fromlist=['BoundsScaledExtractor']).BoundsScaledExtractor)"
