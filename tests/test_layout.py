"""The shape of the code: no import circles, no private overrides, the optimizer kernels, the
built-in envs registered on import, no compiler import on the training path."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import ROOT
from rlgrad.optim import Optimizer

PACKAGE = ROOT / "rlgrad"


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_level_imports(path: Path, root: Path, modules: set[str]) -> set[str]:
    """The package's modules that a module imports when it is imported (not inside functions)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.parse(path.read_text()).body:  # top-level statements only
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                kept = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(kept + ([base] if base else []))
            targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            # "from rlgrad.parallel import torchrun" imports rlgrad.parallel.torchrun (and the package)
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def import_cycles(package_dir: Path) -> list[list[str]]:
    root = package_dir.parent
    files = sorted(package_dir.rglob("*.py"))
    modules = {module_name(p, root) for p in files}
    graph = {module_name(p, root): module_level_imports(p, root, modules) for p in files}
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                cycles.append(stack[stack.index(target):] + [target])
            elif target not in state:
                visit(target, [*stack, target])
        state[node] = 2

    for start in sorted(graph):
        if start not in state:
            visit(start, [start])
    return cycles


def test_no_module_level_import_cycle():
    cycles = import_cycles(PACKAGE)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_cycle_check_finds_a_cycle(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from pkg import b\n")
    (package / "b.py").write_text("def f():\n    import pkg.c\n\nfrom . import c\n")
    (package / "c.py").write_text("import pkg.a\n")
    assert import_cycles(package) == [["pkg.a", "pkg.b", "pkg.c", "pkg.a"]]


def classes_of(tree: ast.Module) -> dict[str, ast.ClassDef]:
    return {node.name: node for node in ast.walk(tree) if isinstance(node, ast.ClassDef)}


def test_no_subclass_overrides_a_private_method():
    classes = {}
    for path in PACKAGE.rglob("*.py"):
        classes.update(classes_of(ast.parse(path.read_text())))

    def methods(cls: ast.ClassDef) -> set[str]:
        return {n.name for n in cls.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)}

    def ancestors(cls: ast.ClassDef):
        for base in cls.bases:
            name = base.id if isinstance(base, ast.Name) else getattr(base, "attr", None)
            if name in classes:
                yield classes[name]
                yield from ancestors(classes[name])

    offenders = []
    for cls in classes.values():
        private = {m for m in methods(cls) if m.startswith("_") and not m.startswith("__")}
        for ancestor in ancestors(cls):
            offenders += [f"{cls.name}.{m} overrides {ancestor.name}.{m}" for m in private & methods(ancestor)]
    assert not offenders, offenders


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("kind", ["adam", "rmsprop"])
def test_the_optimizer_is_torch_optim_bit_for_bit(kind, shared):
    # Its own flat state, and (shared=True) the per-parameter state a Hogwild worker is given.
    torch.manual_seed(0)
    ours = [torch.nn.Parameter(torch.randn(5, 3)), torch.nn.Parameter(torch.randn(3))]
    theirs = [torch.nn.Parameter(p.detach().clone()) for p in ours]
    state = Optimizer([torch.nn.Parameter(p.detach().clone()) for p in ours], kind, lr=1e-2).state if shared else None
    ours_opt = Optimizer(ours, kind, lr=1e-2, state=state)
    torch_cls = torch.optim.Adam if kind == "adam" else torch.optim.RMSprop
    extra = {} if kind == "adam" else {"alpha": 0.99, "eps": 1e-5}
    # Adam on its own flat state runs torch's fused kernel; a Hogwild worker's, the foreach one.
    extra["fused" if kind == "adam" and not shared else "foreach"] = True
    theirs_opt = torch_cls(theirs, lr=1e-2, **extra)
    for _ in range(6):
        ours_opt.zero_grad()
        for view, p in zip(ours_opt.grad_views, theirs, strict=True):
            g = torch.randn_like(p)
            view.copy_(g)
            p.grad = g.clone()
        assert all(p.grad is v for p, v in zip(ours, ours_opt.grad_views, strict=True))  # views of one buffer
        ours_opt.step()
        theirs_opt.step()
        for a, b in zip(ours, theirs, strict=True):
            assert torch.equal(a, b)
    # The state dicts are interchangeable with torch.optim's.
    saved = ours_opt.state_dict()
    fresh = torch_cls(theirs, lr=1e-2, **extra)
    fresh.load_state_dict(saved)
    back = Optimizer([torch.nn.Parameter(p.detach().clone()) for p in ours], kind, lr=5.0)
    back.load_state_dict(theirs_opt.state_dict())
    assert back.lr == 1e-2
    for entry, theirs_state in zip(back.state, theirs_opt.state.values(), strict=True):
        for name, value in theirs_state.items():
            assert torch.equal(entry[name], value)


def test_backward_accumulates_into_the_one_gradient_buffer_and_clipping_scales_it():
    layer = torch.nn.Linear(4, 3)
    optimizer = Optimizer(layer.parameters(), "rmsprop", lr=1e-3)
    x = torch.randn(8, 4)
    optimizer.zero_grad()
    layer(x).pow(2).sum().backward()
    expected = torch.cat([g.flatten() for g in torch.autograd.grad(layer(x).pow(2).sum(), list(layer.parameters()))])
    torch.testing.assert_close(optimizer.grad, expected)
    norm = optimizer.clip_grad_norm(0.5)
    assert norm == pytest.approx(float(expected.norm()), rel=1e-6)
    torch.testing.assert_close(optimizer.grad.norm(), torch.tensor(0.5), rtol=1e-5, atol=0)
    assert optimizer.clip_grad_norm(float("inf")) == pytest.approx(0.5, rel=1e-5)  # inf: measured, not clipped


def test_import_rlgrad_registers_the_builtin_envs():
    code = "import gymnasium as gym, rlgrad; env = gym.make('rlgrad/Gridworld-v0'); print(env.reset(seed=0)[0].shape)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd="/")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "(64,)"


def test_a_training_run_never_imports_the_compiler(tmp_path):
    # torch.optim's classes import torch._dynamo (about a second of start-up); rlgrad's kernels do not.
    code = (f"import sys; from rlgrad.run import train; "
            f"train({{'total_steps': 200, 'eval': {{'episodes': 2}}, 'progress': 'none'}}, r'{tmp_path}'); "
            f"print('torch._dynamo' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().splitlines()[-1] == "False"


# ---- other libraries' private modules ----------------------------------------------------------
# Third-party imports with a private part that cannot be avoided, each with its reason. Empty: a
# new entry needs a comment saying why no public API does.
PRIVATE_IMPORTS_ALLOWED: dict[str, str] = {}
OWN_TOP_LEVEL = {"rlgrad", "hydra_plugins", "conftest", "tests", "benchmarks", "tools"}


def is_private(module: str) -> bool:
    return any(part == "internal" or (part.startswith("_") and not part.startswith("__")) for part in module.split("."))


def private_imports(path: Path) -> list[str]:
    """``file:line module`` for each import of another library's private module or name, anywhere
    in a file (functions included), and each ``importlib.import_module("...")`` of one."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            modules = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            modules = [node.args[0].value]
        else:
            continue
        for module in modules:
            top = module.split(".")[0]
            if top in OWN_TOP_LEVEL and not module.startswith("hydra_plugins.hydra_"):
                continue
            if top in sys.stdlib_module_names or module in PRIVATE_IMPORTS_ALLOWED:
                continue
            if is_private(module):
                found.append((node.lineno, f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:"
                                           f"{node.lineno} {module}"))
    return [hit for _, hit in sorted(found)]


def test_no_private_module_of_another_library_is_imported():
    files = [p for folder in ("rlgrad", "tests", "hydra_plugins", "benchmarks", "tools")
             for p in sorted((ROOT / folder).rglob("*.py"))]
    assert len(files) > 50
    found = [hit for path in files for hit in private_imports(path)]
    assert not found, "private imports of other libraries: " + "; ".join(found)


def test_the_private_import_check_finds_one(tmp_path):
    source = tmp_path / "example.py"
    source.write_text("import os._private\n"  # stdlib: not another library's
                      "def f():\n    from wandb.sdk.internal import datastore\n"
                      "    from hydra._internal.utils import _locate\n"
                      "    import importlib; importlib.import_module('torch._dynamo')\n"
                      "    from torch import _C, nn\n")
    assert [hit.split(" ", 1)[1] for hit in private_imports(source)] == [
        "wandb.sdk.internal", "wandb.sdk.internal.datastore", "hydra._internal.utils", "hydra._internal.utils._locate",
        "torch._dynamo", "torch._C"]
