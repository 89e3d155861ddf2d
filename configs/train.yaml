# rlgrad train: the defaults list's order is the override order (later entries win).
# Every key is checked against the schemas in rlgrad/config.py right after composition.
defaults:
  - train_schema        # rlgrad/config.py: every key, typed, with its default
  - env: cartpole
  - model: actor_critic
  - algo: a2c          # algo configs may change the model and env.num_envs defaults
  - _self_
  - optional experiment: null
  - optional hparams_search: null

seed: 0                 # seeds python, numpy, torch and the envs (0 is a valid seed)
total_steps: 500000     # budget in environment steps
stop_return: null       # stop once the evaluation mean reaches it: a number, "solved" or null
log_every_steps: 2000   # env steps between rows of metrics.csv
torch_threads: 1        # small nets are fastest on one thread; keeps parallel sweeps off each other's cores
device: cpu             # cpu | cuda | auto
progress: auto          # auto | bar | log | none
resume: null            # a run directory to continue (rlgrad train resume=RUN_DIR)
optimized_metric: null  # summary field returned to sweepers, e.g. best_eval_return

eval:
  every_steps: 5000     # env steps between evaluations (0: only at the end)
  episodes: 20
  deterministic: true   # argmax / mean action; false samples like training

checkpoint:
  every_steps: 50000    # env steps between periodic checkpoints (0: only at the end)
  keep: 3               # periodic checkpoints kept beside last.pt and best.pt

hydra:
  run:
    dir: outputs/${algo.name}-${env.name}/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  help:
    app_name: rlgrad train
    header: |
      rlgrad train [OVERRIDES]: train a policy; any Hydra override works, e.g.
        rlgrad train algo=reinforce env=acrobot seed=3 algo.lr=3e-4
        rlgrad train -m algo=a2c,nstep seed=0,1,2
    footer: |
      See README.md for every key.
