# @package hydra.launcher
# rlgrad's SLURM preset over the submitit launcher: one array job, one task per run.
#   rlgrad train -m hydra/launcher=slurm hydra.launcher.partition=cpu algo=a2c,nstep seed=0,1,2
# Every key of hydra/launcher=submitit_slurm works here (hydra.launcher.account=..., qos, gres).
# Preempted or timed-out runs: SLURM sends SIGTERM (a submitit job gets SIGUSR2 90 s before its time
# limit first); rlgrad saves checkpoints/last.pt and a summary with status "interrupted" whose
# continue_with (also in the job's log) is the command that continues the run: `rlgrad train
# resume=RUN_DIR`, plus resume_new_episodes=true where the envs could not be saved (envpool).
# docs/sweeps.md: "Clusters (SLURM)".
defaults:
  - submitit_slurm
  - _self_

timeout_min: 240           # minutes per run; past it SLURM stops the run (it then resumes)
cpus_per_task: 1           # torch_threads=1 and in-process envs: one core per run is enough
tasks_per_node: 1
nodes: 1
mem_gb: 4
gpus_per_node: null        # the small MLPs train fastest on CPU
partition: null            # your cluster's partition, e.g. hydra.launcher.partition=cpu
array_parallelism: 64      # runs of the sweep on the cluster at the same time
max_num_timeout: 0         # no automatic requeue: a requeued run would start over, resume= continues it
submitit_folder: ${hydra.sweep.dir}/.submitit/%j   # sbatch scripts and logs beside the runs
