# parallel.workers processes, each with its own env.num_envs envs and a replica of the policy;
# every update averages their gradients with one exchange (shared memory on this machine's CPU,
# torch.distributed under torchrun or on CUDA), so the replicas stay identical. Under torchrun
# the world size replaces workers. The averaged gradient holds W times the samples of one
# worker's: algo.lr is scaled by sqrt(W) (the square-root rule for adaptive optimizers).
mode: sync
workers: 2
lr_scaling: sqrt
