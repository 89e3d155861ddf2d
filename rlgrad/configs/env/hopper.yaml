# gymnasium's MuJoCo Hopper-v5 (the mujoco extra): 11 observations, 3 torque actions, episodes end
# when it falls (or at 1,000 steps). PPO: tuned/ppo_hopper.yaml.
id: Hopper-v5
