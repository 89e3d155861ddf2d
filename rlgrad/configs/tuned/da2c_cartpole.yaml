# @package _global_
# The A2C family shares what CartPole needs: tuned/a2c_cartpole.yaml.
defaults:
  - a2c_cartpole
