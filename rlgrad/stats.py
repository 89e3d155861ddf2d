"""What updates did, as one record type for every topology: :class:`UpdateStats`.

A learner returns one per update; the trainer adds them up between two rows of ``metrics.csv``;
a Hogwild worker adds up its updates between two reports to the launching process, which adds
the reports up. One ``add`` for all of them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass
class UpdateStats:
    steps: int = 0  # real env transitions (autoreset steps excluded)
    updates: int = 0
    returns: list[float] = field(default_factory=list)  # every episode finished, in order
    lengths: list[int] = field(default_factory=list)
    workers: list[int] = field(default_factory=list)  # the rank that finished each episode
    terms: dict[str, float] = field(default_factory=dict)  # loss terms, summed over the updates
    stop: bool = False  # some process asked to stop (a signal)

    def add(self, other: UpdateStats) -> None:
        self.steps += other.steps
        self.updates += other.updates
        self.returns.extend(other.returns)
        self.lengths.extend(other.lengths)
        self.workers.extend(other.workers)
        for name, value in other.terms.items():
            self.terms[name] = self.terms.get(name, 0.0) + value
        self.stop = self.stop or other.stop

    def mean_terms(self) -> dict[str, float]:
        return {name: total / max(self.updates, 1) for name, total in self.terms.items()}

    def to_dict(self) -> dict:
        """Plain lists and numbers: for checkpoints (safe loader) and pipes."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> UpdateStats:
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        stats = cls(**known)
        if len(stats.workers) < len(stats.returns):  # a checkpoint from before per-episode workers
            stats.workers += [0] * (len(stats.returns) - len(stats.workers))
        return stats
