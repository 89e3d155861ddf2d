"""The command line around the commands: help per subcommand, hints that fit the subcommand, and
a closed stdout that is no error."""

import json
import subprocess
import sys

import pytest

from conftest import SMOKE, cli_env, run_cli


@pytest.mark.parametrize("command, keys", [("eval", ("checkpoint=", "episodes=", "deterministic=", "video=")),
                                           ("report", ("out=", "plot=", "baseline=", "curve=")),
                                           ("export", ("format=", "checkpoint=", "out="))])
def test_every_subcommand_has_help_with_keys_defaults_and_examples(command, keys):
    result = run_cli(command, "--help")
    assert result.returncode == 0 and result.stderr == ""
    assert result.stdout.startswith(f"usage: rlgrad {command} ")
    assert all(key in result.stdout for key in keys)
    assert "[best]" in result.stdout or "[eval]" in result.stdout  # defaults shown
    assert f"examples:\n  rlgrad {command} " in result.stdout


@pytest.mark.parametrize("command, hint", [("eval", "episodes=50"), ("report", "out=reports/a_vs_b"),
                                           ("export", "format=onnx")])
def test_an_unknown_flag_gets_a_hint_for_its_subcommand(command, hint):
    result = run_cli(command, "some/dir", "--verbose")
    assert result.returncode == 2
    assert result.stderr.strip() == (f"rlgrad: error: unknown flag '--verbose': rlgrad {command} takes key=value "
                                     f"arguments, for example {hint} (rlgrad {command} --help lists them)")


def test_a_closed_pipe_is_not_an_error(tmp_path):
    run_dir = tmp_path / "run"
    for args in ((f"train {' '.join(SMOKE)} hydra.run.dir={run_dir}"), f"report {run_dir}"):
        script = (f'cd {tmp_path} && {sys.executable} -m rlgrad {args} 2>stderr.txt | head -1; '
                  f'echo "${{PIPESTATUS[0]}}" > status.txt')
        result = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=120, env=cli_env())
        status = int((tmp_path / "status.txt").read_text())
        stderr = (tmp_path / "stderr.txt").read_text()
        assert status == 0, (args, stderr)
        assert "Traceback" not in stderr and "Broken pipe" not in stderr and "cannot write" not in stderr, stderr
        assert len(result.stdout.splitlines()) == 1
    # The training run was not cut short by its closed stdout.
    assert json.loads((run_dir / "summary.json").read_text())["status"] == "completed"
