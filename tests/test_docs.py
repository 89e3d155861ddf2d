"""The documentation: a configuration reference made from the schema's metadata (and up to date),
help text for every key, a page for every algorithm, a benchmark page made from the results files
alone, and a short README. The site itself is built by ``make docs`` (``mkdocs build --strict``)."""

import importlib.util
import re
import shlex
import sys
from dataclasses import dataclass

import pytest

from conftest import ROOT
from rlgrad.algos import ALGORITHMS
from rlgrad.config.compose import group_options
from rlgrad.config.schema import GROUPS, OPEN_KEYS, TrainConfig, key, key_docs


def _load_gen_docs():
    spec = importlib.util.spec_from_file_location("gen_docs", ROOT / "tools" / "gen_docs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["gen_docs"] = module
    spec.loader.exec_module(module)
    return module


gen_docs = _load_gen_docs()


@pytest.fixture(scope="module")
def reference() -> str:
    return gen_docs.configuration_page()


def every_key_doc():
    """(algorithm or None, KeyDoc) for every key of TrainConfig and of each registered algorithm."""
    return [(None, doc) for doc in key_docs(TrainConfig)] + [
        (name, doc) for name, spec in sorted(ALGORITHMS.items()) for doc in key_docs(spec.config, "algo.")]


# ---- help text ---------------------------------------------------------------------------------
def test_every_key_of_every_schema_has_help_text():
    schemas = gen_docs.schemas()
    assert {schema for _, schema in schemas} >= {TrainConfig, *(spec.config for spec in ALGORITHMS.values())}
    missing = [key_ for prefix, schema in schemas for key_ in gen_docs.undocumented(schema, prefix)]
    assert not missing, f"keys without help text (key(default, help=...)): {missing}"


@dataclass
class _Section:
    documented: int = key(1, "a key with its help")
    bare: int = key(2)  # no help text


@dataclass
class _Schema:
    section: _Section = key(factory=_Section, help="a nested section")
    plain: float = 0.5  # a field not made with key(): no metadata at all
    fine: str = key("x", "documented")


def test_a_key_without_help_text_is_found_and_fails_the_generator(monkeypatch, capsys):
    assert gen_docs.undocumented(_Schema) == ["section.bare", "plain"]
    assert gen_docs.undocumented(_Section, "algo.") == ["algo.bare"]
    monkeypatch.setattr(gen_docs, "schemas", lambda: [("", _Schema)])
    assert gen_docs.main(["--check"]) == 1
    assert "keys without help text: section.bare, plain" in capsys.readouterr().err


# ---- the configuration reference ---------------------------------------------------------------
def test_the_committed_configuration_reference_is_what_the_code_gives(reference):
    committed = (ROOT / "docs" / "configuration.md").read_text()
    assert committed == reference, "docs/configuration.md is stale: run python tools/gen_docs.py"


def test_the_reference_lists_every_key_and_every_algorithm_with_its_keys(reference):
    for _, doc in every_key_doc():
        assert f"| `{doc.key}` |" in reference, doc.key
    sections = re.split(r"^### ", reference, flags=re.M)
    for name, spec in ALGORITHMS.items():
        section = next((s for s in sections if s.startswith(f"`algo={name}`")), None)
        assert section is not None, f"no section for algo={name}"
        assert spec.summary in section
        for doc in key_docs(spec.config, "algo."):
            assert f"| `{doc.key}` |" in section, (name, doc.key)
    for group in GROUPS:
        for option in group_options(group):
            assert f"`{group}={option}`" in reference, (group, option)


def test_the_reference_shows_what_an_algorithm_option_changes(reference):
    nstep = reference.split("### `algo=nstep`", 1)[1].split("### ", 1)[0]
    assert "| `algo.n_steps` | `int` | `10` (schema: `5`) |" in nstep
    assert "`algo=nstep` also sets: `env.num_envs=8`." in nstep
    assert "`rlgrad train algo=nstep algo.value_coef=0.25`" in nstep  # the example chooses the algorithm


def test_every_example_names_keys_and_options_that_exist():
    known = {doc.key for _, doc in every_key_doc()}
    groups = {*GROUPS, "tuned"}
    for algo, doc in every_key_doc():
        example = gen_docs.example_of(doc, algo, chosen=algo is None)
        for word in shlex.split(example):
            name, sep, value = word.partition("=")
            if not sep or name.startswith("hydra"):
                continue
            name = name.lstrip("+~")
            if name in groups:
                options = value.strip("[]").split(",") if value.startswith("[") else [value]
                assert set(options) <= set(group_options(name)), (doc.key, example)
            else:
                assert name in known or name.startswith(tuple(f"{k}." for k in OPEN_KEYS)), (doc.key, example)


# ---- algorithm pages ---------------------------------------------------------------------------
def test_every_registered_algorithm_has_a_page_or_a_section():
    assert gen_docs.algorithms_without_a_page(sorted(ALGORITHMS)) == []


def test_an_algorithm_without_a_page_is_found(tmp_path):
    (tmp_path / "a2c.md").write_text("# A2C\n\n## N-step (`algo=nstep`)\n\ntext naming `algo=other`\n")
    assert gen_docs.algorithms_without_a_page(["a2c", "nstep", "other", "ppo"], tmp_path) == ["other", "ppo"]


# ---- the benchmark results page ----------------------------------------------------------------
def test_the_benchmark_page_shows_the_results_files_and_only_their_images():
    results = ROOT / "benchmarks" / "results"
    page, images = gen_docs.benchmark_page(results)
    for name in ("zoo", "compare"):
        text = (results / f"{name}.md").read_text()
        for line in text.splitlines():
            if line.startswith("|"):
                assert line in page, line  # every table row as the script wrote it
    shown = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", page)
    assert shown and sorted(set(shown)) == sorted(image.name for image in images)
    assert all(image.parent == results and image.is_file() for image in images)


def test_the_results_page_is_made_from_whatever_a_results_directory_holds(tmp_path):
    results, target = tmp_path / "results", tmp_path / "page"
    results.mkdir()
    (results / "newbench.md").write_text("# A new benchmark\n\n| x | y |\n|---|---|\n| 1 | 2 |\n\n"
                                         "![curve](newbench.png)\n")
    (results / "newbench.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    target.mkdir()
    (target / "stale.png").write_bytes(b"old")
    written = gen_docs.write_results_page(results, target)
    page = (target / "index.md").read_text()
    assert "## A new benchmark" in page and "| 1 | 2 |" in page and "![curve](newbench.png)" in page
    assert sorted(p.name for p in written) == ["index.md", "newbench.png"]
    assert not (target / "stale.png").exists()
    assert "## Not recorded in benchmarks/results/" in page and "`benchmarks/zoo.py`" in page


# ---- README ------------------------------------------------------------------------------------
def test_the_readme_stays_short_and_links_to_pages_that_exist():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    links = re.findall(r"\]\(((?:docs|benchmarks)/[^)#\s]+)", readme)
    assert links and all((ROOT / link).is_file() for link in links), [link for link in links
                                                                     if not (ROOT / link).is_file()]
