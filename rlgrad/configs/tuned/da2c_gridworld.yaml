# @package _global_
# The A2C family shares what Gridworld needs: tuned/a2c_gridworld.yaml.
defaults:
  - a2c_gridworld
