name: cartpole
id: CartPole-v1
solved: 475
