# rlgrad train: the defaults list's order is the override order (later entries win).
# Every key and its default is in rlgrad/config/schema.py and each algorithm's module (the schema, first below); an option file of a
# group states only what choosing it changes. Command-line overrides win over all of them.
defaults:
  - train_schema        # rlgrad/config/schema.py: every key, typed, with its default
  - env: cartpole
  - model: actor_critic
  - parallel: none
  - algo: a2c           # an algorithm may change the model, env.num_envs and parallel defaults
  - logger: [csv, tensorboard]
  - _self_
  # What an env needs from an algorithm (tuned/<algo>_<env>.yaml), where it needs anything: after
  # the algo and env options, before experiments and the command line, which win over it.
  - optional tuned: ${algo}_${env}
  - experiment: null    # not optional: an unknown experiment=... is an error, never ignored
  - hparams_search: null

hydra:
  run:
    dir: outputs/${algo.name}-${rlgrad.env_name:${env.name},${env.id}}/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}
  # .hydra/ as always, except in a directory that already holds a run: the job refuses it (unless
  # overwrite=true), and Hydra must not replace that run's files first
  output_subdir: ${rlgrad.output_subdir:${hydra.runtime.output_dir},${overwrite}}
  job:
    chdir: false
  callbacks:
    sweep_directory:     # a sweep ends with the line "sweep directory: ..."
      _target_: rlgrad.commands.train.SweepDirectory
  help:
    app_name: rlgrad train
    header: |
      rlgrad train [OVERRIDES]: train a policy; any Hydra override works, e.g.
        rlgrad train algo=reinforce env=acrobot seed=3 algo.lr=3e-4
        rlgrad train -m algo=a2c,nstep seed=0,1,2
    footer: |
      Every key is documented in docs/configuration.md.
    # Hydra's own template lists every group it finds, internal ones too (schema/algo, tuned):
    # this one lists the groups a user chooses from (rlgrad/config/schema.py GROUPS).
    template: |
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${rlgrad.config_groups:}

      == Keys ==
      Override any key (key=value); the defaults below are the schema's (an option may change
      them: rlgrad train algo=nstep --cfg job prints the composed config)

      ${rlgrad.keys_help:${algo.name}}

      ${hydra.help.footer}
