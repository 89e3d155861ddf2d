# @package _global_
# REINFORCE solves the static board with its book settings; a smaller budget is enough.
total_steps: 100000
