# @package _global_
# Optuna (TPE) search over A2C's main knobs on CartPole-v1:
#   rlgrad train hparams_search=a2c_cartpole total_steps=100000
#   rlgrad train hparams_search=a2c_cartpole hydra.sweeper.n_trials=50 hydra/launcher=joblib hydra.sweeper.n_jobs=2
# Every trial is a complete run directory under outputs/hparams_search/a2c_cartpole/<n>/ (with
# trial_seeds=N: N seed runs, seed_<s>/, in it); the search ends with optimization_results.yaml
# (best_params, best_value) there. Each trial returns `optimized_metric` from its summary.json (with
# trial_seeds: their trial_aggregate) to the sweeper. The study is in optuna.db: the same command,
# re-run after the launcher died, continues it (hydra.sweeper.study_name=... starts another). The study
# remembers what it optimises (algo, env, objective, search space): a sweep of another is refused.
# hydra.sweeper.storage=journal:PATH keeps it in Optuna's journal file instead (no database needed).
# Budgets (total_steps, eval.*) are not set here, so experiment=smoke or command-line values apply.
defaults:
  - override /algo: a2c
  - override /env: cartpole
  - override /hydra/sweeper: optuna

# The objective: best_eval_return (maximize). For "fewest steps to solve" use
# optimized_metric=solved_at_step hydra.sweeper.direction=minimize (unsolved = the whole budget).
optimized_metric: best_eval_return
stop_return: solved        # a trial that solves CartPole stops early: cheaper trials

hydra:
  mode: MULTIRUN           # no -m needed
  sweep:
    dir: outputs/hparams_search/${hydra.sweeper.study_name}   # one study, one directory: re-running continues it
  sweeper:
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234           # the same trials in the same order on every machine
      n_startup_trials: 10 # random trials before TPE models the results
    direction: maximize
    study_name: a2c_cartpole
    storage: sqlite:///${hydra.sweep.dir}/optuna.db  # the study survives the launcher (null: in memory)
    n_trials: 30
    n_jobs: 1              # trials per batch; with hydra/launcher=joblib a batch runs in parallel
    # Checked per batch: 1.0 lets a diverged trial (lr too high) fail alone, the search goes on.
    max_failure_rate: 1.0
    params:
      algo.lr: tag(log, interval(1e-4, 3e-3))
      algo.n_steps: choice(5, 8, 16, 32)
      algo.gae_lambda: choice(0.9, 0.95, 1.0)
      algo.entropy_coef: choice(0.0, 0.001, 0.01)
      env.num_envs: choice(4, 8, 16)
  hydra_logging:
    loggers:
      alembic:             # optuna's storage layer logs its setup at INFO: not worth a screenful
        level: WARNING
