# gymnasium's MuJoCo HalfCheetah-v5 (the mujoco extra): 17 observations, 6 torque actions,
# 1,000-step episodes. PPO: tuned/ppo_halfcheetah.yaml.
id: HalfCheetah-v5
