"""Composition: the schema in Hydra's ConfigStore, the packaged configs composed with overrides,
and the resolvers train.yaml uses.

The schema (:mod:`rlgrad.config.schema`) is the first entry of ``train.yaml``'s defaults list and
each registered algorithm's schema the first entry of its option file (``/schema/algo/<name>@algo``),
so every key exists, typed, in the composed config and can be overridden.
"""

from __future__ import annotations

import math

from omegaconf import DictConfig, OmegaConf

from rlgrad.algos import ALGORITHMS
from rlgrad.config.schema import CONFIG_DIR, GROUPS, OPEN_KEYS, TrainConfig, key_docs
from rlgrad.envs.spec import env_slug


def _output_subdir(run_dir: str, overwrite: bool) -> str | None:
    """Where Hydra writes a job's ``.hydra/`` files: nowhere in a directory that holds a run the job
    is about to refuse (``overwrite=false``), so the refused command leaves that run as it was."""
    from rlgrad.rundir import holds_run

    return ".hydra" if overwrite or not holds_run(run_dir) else None


def register_schema() -> None:
    """The schema as the first entry of train.yaml's defaults list, and each algorithm's schema as
    the first entry of its option file (``/schema/algo/<kind>@algo``): every key exists, typed, in
    the composed config, so any key can be overridden and ``--cfg job`` shows all.

    The keys whose values are mappings of the user's own keys (``env.kwargs``, the kwargs of
    ``env.wrappers`` entries) are open: ``env.kwargs.continuous=true`` adds a key there as Hydra's
    ``+env.kwargs.continuous=true`` would, and sets it where an option file already has it."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    schema = OmegaConf.structured(TrainConfig)
    for key in OPEN_KEYS:
        OmegaConf.set_struct(OmegaConf.select(schema, key), False)
    store.store(name="train_schema", node=schema)
    if not OmegaConf.has_resolver("rlgrad.env_name"):  # the run directory's name: hydra.run.dir
        OmegaConf.register_new_resolver("rlgrad.env_name", lambda name, env_id: name or env_slug(env_id))
    if not OmegaConf.has_resolver("rlgrad.config_groups"):  # rlgrad train --help: hydra.help.template
        OmegaConf.register_new_resolver("rlgrad.config_groups", lambda: config_groups_help())
    if not OmegaConf.has_resolver("rlgrad.keys_help"):  # rlgrad train --help: hydra.help.template
        OmegaConf.register_new_resolver("rlgrad.keys_help", lambda algo: keys_help(algo))
    if not OmegaConf.has_resolver("rlgrad.product"):  # a preset's batch_size as a whole rollout
        OmegaConf.register_new_resolver("rlgrad.product", lambda *factors: math.prod(int(f) for f in factors))
    if not OmegaConf.has_resolver("rlgrad.output_subdir"):  # hydra.output_subdir
        OmegaConf.register_new_resolver("rlgrad.output_subdir", _output_subdir)
    for name, spec in ALGORITHMS.items():
        store.store(group="schema/algo", name=name, node=spec.config)


register_schema()


# ---- composition -------------------------------------------------------------------------------
def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files in its directory."""
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def config_groups_help() -> str:
    """``group: option, option, ...`` per line for the groups a user chooses from (:data:`GROUPS`):
    ``rlgrad train --help`` lists these, not the internal ones (``schema/algo``, the ``tuned``
    files that the algo and env options pick by themselves)."""
    lines = []
    for group in sorted(GROUPS):
        lines.append(f"{group}: {', '.join(group_options(group))}")
        if group == "algo":  # what each is, from the registry
            lines += [f"  {name:<10} {spec.summary}" for name, spec in sorted(ALGORITHMS.items())]
    return "\n".join(lines)


def _show(value) -> str:
    return "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def keys_help(algo: str) -> str:
    """Every key with its default and help, the keys of ``algo`` (the chosen algorithm) first:
    the schema's metadata, as the documentation's configuration reference shows it."""
    spec = ALGORITHMS.get(str(algo))
    docs = (key_docs(spec.config, "algo.") if spec else []) + key_docs(TrainConfig)
    width = max(len(f"{doc.key}={_show(doc.default)}") for doc in docs)
    return "\n".join(f"  {doc.key + '=' + _show(doc.default):<{width}}  {describe(doc)}" for doc in docs)


def describe(doc) -> str:
    """A key's help, with its choices where the help does not name them all."""
    if doc.choices and not all(str(choice) in doc.help for choice in doc.choices):
        return f"{doc.help} (one of: {', '.join(map(str, doc.choices))})"
    return doc.help


def compose_config(*overrides: str) -> DictConfig:
    """The packaged ``train.yaml`` composed with Hydra overrides, as ``rlgrad train`` composes it.

    >>> compose_config("algo=nstep").algo.n_steps
    10
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():  # inside a Hydra app or another compose
        from hydra import compose as compose_now

        return compose_now(config_name="train", overrides=list(overrides))
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))
