# @package _global_
# Optuna (TPE) search over PPO's main knobs on CartPole-v1, from its preset (tuned/ppo_cartpole.yaml:
# 8 envs x 32 steps, the whole rollout as one minibatch). Run and continue it as a2c_cartpole.yaml
# says:
#   rlgrad train hparams_search=ppo_cartpole total_steps=50000
#   rlgrad train hparams_search=ppo_cartpole trial_seeds=3 total_steps=50000   # every trial: 3 seeds
# algo.batch_size is left to the preset: it must divide the rollout, which the searched keys keep.
defaults:
  - override /algo: ppo
  - override /env: cartpole
  - override /hydra/sweeper: optuna

optimized_metric: best_eval_return
stop_return: solved        # a trial that solves CartPole stops early: cheaper trials

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/hparams_search/${hydra.sweeper.study_name}
  sweeper:
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234
      n_startup_trials: 10
    direction: maximize
    study_name: ppo_cartpole
    storage: sqlite:///${hydra.sweep.dir}/optuna.db
    n_trials: 30
    n_jobs: 1
    max_failure_rate: 1.0
    params:
      algo.lr: tag(log, interval(1e-4, 3e-3))
      algo.n_epochs: choice(4, 10, 20)
      algo.clip_range: choice(0.1, 0.2, 0.3)
      algo.gae_lambda: choice(0.8, 0.9, 0.95)
      algo.entropy_coef: choice(0.0, 0.01)
  hydra_logging:
    loggers:
      alembic:
        level: WARNING
