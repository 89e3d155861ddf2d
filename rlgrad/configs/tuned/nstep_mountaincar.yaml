# @package _global_
# The A2C family shares what MountainCar needs: tuned/a2c_mountaincar.yaml.
defaults:
  - a2c_mountaincar
