name: pendulum
id: Pendulum-v1
vectorization: sync
solved: -200
