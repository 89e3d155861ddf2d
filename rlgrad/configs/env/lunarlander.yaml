name: lunarlander
id: LunarLander-v3
vectorization: sync
solved: 200
