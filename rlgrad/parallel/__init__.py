"""Process layouts beyond one process (``parallel=sync|async``, and any run under torchrun).

- ``sync``: data-parallel ranks that average their gradients (:mod:`rlgrad.parallel.sync` on
  this machine, or the ranks torchrun started, on any number of machines).
- ``async``: Hogwild workers over a policy in shared memory (:mod:`rlgrad.parallel.hogwild`).

Every layout runs the same :class:`~rlgrad.learner.Learner` update and the same
:class:`~rlgrad.trainer.Trainer` loop; only the world and the learner's stand-in differ.
"""
