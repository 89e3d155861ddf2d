# The book's 4x4 Gridworld (rlgrad/Gridworld-v0): modes static | player | random.
name: gridworld
id: rlgrad/Gridworld-v0
kwargs:
  mode: static
solved: 4               # the static board's best return: 6 steps at -1, then +10
