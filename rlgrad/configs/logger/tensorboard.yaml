# TensorBoard event files in tb/: the same values under CleanRL's tags, and the HParams tab.
tensorboard: true
