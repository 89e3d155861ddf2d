# metrics.csv, eval.csv and episodes.csv in the run directory (what rlgrad report reads).
csv: true
