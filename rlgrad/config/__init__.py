"""A run's configuration, by concern (each module imports only those before it):

- :mod:`rlgrad.config.schema`: every key, typed, with its default, help text and allowed values
  (an algorithm's own keys live in its module under ``rlgrad/algos/``);
- :mod:`rlgrad.config.compose`: Hydra's ConfigStore and composition of the packaged configs;
- :mod:`rlgrad.config.validate`: a composed config checked into typed dataclasses, and the
  suggestions for a key that does not exist.
"""

from typing import Any

# The Python API (README "From Python"), resolved at first use: importing the schema, as the low
# modules do, must not import composition and validation (which import the algorithms).
_PUBLIC = {"compose_config": "rlgrad.config.compose", "load_config": "rlgrad.config.validate",
           "TrainConfig": "rlgrad.config.schema", "to_container": "rlgrad.config.schema"}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        import importlib

        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'rlgrad.config' has no attribute {name!r}")
