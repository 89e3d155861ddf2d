name: pendulum
id: Pendulum-v1
solved: -200
