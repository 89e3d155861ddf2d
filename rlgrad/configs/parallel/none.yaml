# One process: the learner, the evaluations and the run directory all in it.
mode: none
workers: 1
