# @package _global_
# The A2C family shares what LunarLander needs: tuned/a2c_lunarlander.yaml.
defaults:
  - a2c_lunarlander
