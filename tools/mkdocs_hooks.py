"""MkDocs hooks (``hooks:`` in mkdocs.yml).

- Every page under ``docs/algorithms/`` is in the nav's Algorithms section, the overview first, then
  the algorithms in :data:`ORDER`, then any other page by name: an algorithm's page joins the site
  by being there.
- The build stops, naming the command, when the generated pages are missing
  (``python tools/gen_docs.py`` writes them; ``make docs`` runs it first).
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.exceptions import PluginError

ORDER = ("index.md", "reinforce.md", "a2c.md", "ppo.md")
GENERATED = ("configuration.md", "benchmarks/results/index.md")


def on_config(config):
    folder = Path(config["docs_dir"]) / "algorithms"
    pages = sorted(path.name for path in folder.glob("*.md"))
    ordered = [name for name in ORDER if name in pages] + [name for name in pages if name not in ORDER]
    for entry in config["nav"] or []:
        if isinstance(entry, dict) and "Algorithms" in entry:
            entry["Algorithms"] = [f"algorithms/{name}" for name in ordered]
    return config


def on_pre_build(config):
    missing = [name for name in GENERATED if not (Path(config["docs_dir"]) / name).is_file()]
    if missing:
        raise PluginError(f"docs/{', docs/'.join(missing)} missing: "
                          "run python tools/gen_docs.py first (make docs does)")
