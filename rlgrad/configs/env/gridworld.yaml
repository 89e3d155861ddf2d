# The book's 4x4 Gridworld (rlgrad/Gridworld-v0): modes static | player | random.
id: rlgrad/Gridworld-v0
kwargs:
  mode: static
