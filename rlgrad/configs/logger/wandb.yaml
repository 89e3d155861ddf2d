# A Weights & Biases run (pip install 'rlgrad[wandb]'): wandb.project, entity, group, tags, mode.
wandb: true
