# parallel.workers processes, each with its own env.num_envs envs and a replica of the policy;
# every update averages their gradients with one all-reduce (torch.distributed: gloo on CPU,
# nccl on CUDA), so the replicas stay identical. Under torchrun the world size replaces workers.
mode: sync
workers: 2
