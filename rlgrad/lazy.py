"""Modules imported when first used, so composing or checking a config imports no torch.

``rlgrad train --help`` and a config error end in about a second; importing torch alone takes
several. The algorithm modules hold their config schema beside the code that trains it, and the
config layer imports them: their heavy imports go through :func:`lazy_import`.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType


def lazy_import(name: str) -> ModuleType:
    """``name``'s module, executed at its first attribute access (importlib's LazyLoader)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"no module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    parent, _, child = name.rpartition(".")
    if parent:  # as the import system would: the package's attribute (rlgrad.losses)
        setattr(sys.modules[parent], child, module)
    loader.exec_module(module)
    return module
