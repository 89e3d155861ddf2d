# The book's REINFORCE network: one hidden layer of 150 units, LeakyReLU, softmax over actions.
name: mlp
hidden: [150]
activation: leaky_relu
critic: false
init: default
