"""MinAtar's five games (Young & Tian 2019) registered with gymnasium: ``env=minatar`` imports this
module first (``env.imports``), because importing ``minatar.gym`` alone registers nothing.

Ids: ``MinAtar/{Asterix,Breakout,Freeway,Seaquest,SpaceInvaders}-v1`` (the minimal action sets;
``-v0``: all six actions). Observations are 10 x 10 x C bool planes (gymnasium's channels-last),
which rlgrad keeps as bytes and its small CNN reads (:mod:`rlgrad.encoders`).
"""

from __future__ import annotations

import gymnasium as gym

from rlgrad.errors import ConfigError

try:
    from minatar.gym import register_envs
except ModuleNotFoundError as exc:  # the extra is not installed
    raise ConfigError(f"env=minatar needs the {exc.name} package: pip install 'rlgrad[minatar]'") from None

if "MinAtar/Breakout-v1" not in gym.registry:
    register_envs()
