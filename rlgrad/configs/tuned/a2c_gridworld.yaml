# @package _global_
# A2C on the book's Gridworld (own tuning, 2 seeds x 3 settings, 100k steps): with the CartPole
# defaults the policy learns to end every episode in the pit (-11 beats wandering for 50 steps
# at -1) before it ever finds the goal; an entropy bonus keeps it exploring until it does (+4).
algo:
  entropy_coef: 0.05
total_steps: 100000
