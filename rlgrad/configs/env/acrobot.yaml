name: acrobot
id: Acrobot-v1
vectorization: sync
solved: -100
