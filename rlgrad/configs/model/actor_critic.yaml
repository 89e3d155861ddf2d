# Two heads over a shared trunk of two linear layers: actor (log_softmax / Gaussian) and critic V(s)
# with its own hidden layer. Its keys and defaults are the schema's (rlgrad/config/schema.py ModelConfig).
name: actor_critic
