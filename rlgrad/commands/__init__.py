"""The subcommands: ``train`` (Hydra), ``eval``, ``report`` and ``export`` (``key=value`` arguments).

The ``key=value`` commands each declare a :class:`CommandSpec` (their keys with types, defaults
and meanings, and examples): :func:`parse_key_values` parses against it, prints it for
``--help`` and words its errors for that command.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from rlgrad.errors import fail


@dataclass
class Key:
    kind: type
    default: str  # as shown in the help
    meaning: str


@dataclass
class CommandSpec:
    name: str  # eval | report | export
    usage: str  # "RUN_DIR [key=value ...]"
    summary: str
    keys: dict[str, Key]
    examples: list[str] = field(default_factory=list)
    positional: int = 1  # arguments without "=" taken as paths; -1: any number

    def help(self) -> str:
        width = max(len(f"{k}={v.kind.__name__ if v.kind is not bool else 'true|false'}") for k, v in self.keys.items())
        lines = [f"usage: rlgrad {self.name} {self.usage}", "", self.summary, "", "keys (default in brackets):"]
        for key, spec in self.keys.items():
            shape = f"{key}={'true|false' if spec.kind is bool else spec.kind.__name__}"
            lines.append(f"  {shape:<{width}}  {spec.meaning} [{spec.default}]")
        if self.examples:
            lines += ["", "examples:", *(f"  rlgrad {self.name} {example}" for example in self.examples)]
        return "\n".join(lines) + "\n"

    def example_key(self) -> str:
        """The first ``key=value`` of the examples: what the hint for a wrong argument shows."""
        for example in self.examples:
            for word in example.split():
                if "=" in word:
                    return word
        key, spec = next(iter(self.keys.items()))
        return f"{key}={spec.default}"


def parse_key_values(args: list[str], spec: CommandSpec) -> tuple[list[str], dict]:
    """``key=value`` arguments typed by ``spec.keys``; the first ``spec.positional`` arguments
    without ``=`` are returned apart (run directories, paths). ``--help`` prints the spec, exit 0."""
    if "-h" in args or "--help" in args:
        sys.stdout.write(spec.help())
        raise SystemExit(0)
    paths: list[str] = []
    values: dict = {}
    for arg in args:
        if arg.startswith("-"):
            fail(f"unknown flag '{arg}': rlgrad {spec.name} takes key=value arguments, for example "
                 f"{spec.example_key()} (rlgrad {spec.name} --help lists them)")
        if "=" not in arg:
            if spec.positional == -1 or len(paths) < spec.positional:
                paths.append(arg)
                continue
            fail(f"unexpected argument '{arg}': give key=value ({', '.join(spec.keys)})")
        key, _, raw = arg.partition("=")
        if key not in spec.keys:
            fail(f"unknown key '{key}' for rlgrad {spec.name}: choose from {', '.join(spec.keys)}")
        kind = spec.keys[key].kind
        try:
            if kind is bool:
                if raw.lower() not in ("true", "false"):
                    raise ValueError
                values[key] = raw.lower() == "true"
            else:
                values[key] = kind(raw)
        except ValueError:
            fail(f"{key}={raw!r} is not a valid {'true|false' if kind is bool else kind.__name__}")
    return paths, values
