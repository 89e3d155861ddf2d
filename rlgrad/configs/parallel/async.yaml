# Hogwild (one machine, CPU): one policy and optimizer state in shared memory; parallel.workers
# processes each collect from their own envs and apply their own gradients to it, without locks.
mode: async
workers: 2
