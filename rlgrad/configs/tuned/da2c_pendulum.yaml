# @package _global_
# The A2C family shares what Pendulum needs: tuned/a2c_pendulum.yaml.
defaults:
  - a2c_pendulum
