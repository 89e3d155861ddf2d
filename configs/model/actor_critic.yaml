# Two heads over a shared trunk of two linear layers: actor (log_softmax / Gaussian) and critic V(s).
name: actor_critic
hidden: [64, 64]
activation: tanh
critic: true
shared: true            # false: separate actor and critic networks
critic_hidden: [64]     # the critic head's own layer (the book uses one of 25 units)
critic_activation: none # none | tanh (the book squashes V(s))
detach_critic: false    # true: the critic's gradient stops at the trunk (the book's dotted line)
init: orthogonal
