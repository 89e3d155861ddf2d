"""The one registry of algorithms: the CLI, the schema, ``--help``, the docs and the suggestions read it.

An algorithm is one module under ``rlgrad/algos/`` that defines its config dataclass (a subclass of
:class:`~rlgrad.config.schema.AlgoConfig`, its keys stated once with ``key(...)``), its algorithm class
(``collect`` / ``losses`` / ``statistics``) and calls :func:`register`; ``rlgrad/algos/__init__.py``
imports the module and ``rlgrad/configs/algo/<name>.yaml`` makes it an option of ``algo=``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rlgrad.config.schema import AlgoConfig


@dataclass(frozen=True)
class AlgorithmSpec:
    name: str  # algo.name, and the option file configs/algo/<name>.yaml
    config: type[AlgoConfig]  # its keys and defaults
    make: Callable[..., Any]  # (config, policy, collector) -> the algorithm
    summary: str  # one line, for --help and the docs
    critic: bool  # True: needs a value head (model=actor_critic); False: trains a policy-only network
    layouts: tuple[str, ...] = ("none", "sync", "async")  # the parallel.mode values it supports
    async_refusal: str = ""  # why parallel=async is refused, when it is
    recurrent: bool = False  # True: replays its n-step rollouts as sequences, so takes model.recurrent


ALGORITHMS: dict[str, AlgorithmSpec] = {}


def register(spec: AlgorithmSpec) -> AlgorithmSpec:
    if spec.name in ALGORITHMS and ALGORITHMS[spec.name] != spec:
        raise ValueError(f"algorithm {spec.name!r} registered twice")
    ALGORITHMS[spec.name] = spec
    return spec
