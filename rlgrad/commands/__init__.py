"""The subcommands: ``train`` (Hydra), ``eval``, ``report`` and ``export`` (``key=value`` arguments)."""

from __future__ import annotations

from rlgrad.errors import fail


def parse_key_values(args: list[str], allowed: dict[str, type], positional: int = 0) -> tuple[list[str], dict]:
    """``key=value`` arguments of the non-Hydra subcommands, typed by ``allowed``.

    The first ``positional`` arguments without ``=`` are returned apart (run directories, paths);
    ``positional=-1`` takes any number.
    """
    paths: list[str] = []
    values: dict = {}
    for arg in args:
        if arg.startswith("-"):
            fail(f"unknown flag '{arg}': rlgrad takes key=value arguments, for example episodes=10")
        if "=" not in arg:
            if positional == -1 or len(paths) < positional:
                paths.append(arg)
                continue
            fail(f"unexpected argument '{arg}': give key=value ({', '.join(allowed)})")
        key, _, raw = arg.partition("=")
        if key not in allowed:
            fail(f"unknown key '{key}': choose from {', '.join(allowed)}")
        kind = allowed[key]
        try:
            if kind is bool:
                if raw.lower() not in ("true", "false"):
                    raise ValueError
                values[key] = raw.lower() == "true"
            else:
                values[key] = kind(raw)
        except ValueError:
            fail(f"{key}={raw!r} is not a valid {kind.__name__}")
    return paths, values
