"""The layers of ``rig/`` import only the layers above them (README, Layout)."""

import ast
from pathlib import Path

import pytest

RIG = Path(__file__).resolve().parents[2] / "rig"
ORDER = ["instruments", "ports", "data", "adaptive", "control", "engine", "identification", "acquire"]
SHARED = {"rig.engine.plan", "rig.engine.safety"}


def _imports(path: Path) -> set[str]:
    modules = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            modules.add(node.module)
        elif isinstance(node, ast.Import):
            modules.update(alias.name for alias in node.names)
    return {m for m in modules if m.startswith("rig.")}


def _module(path: Path) -> str:
    return ".".join(path.relative_to(RIG.parent).with_suffix("").parts)


@pytest.mark.parametrize("layer", ORDER)
def test_layer_imports_only_the_layers_above_it(layer):
    allowed = set(ORDER[: ORDER.index(layer) + 1])
    wrong = []
    for path in sorted((RIG / layer).rglob("*.py")):
        if _module(path) in SHARED:
            continue
        for module in _imports(path):
            parts = module.split(".")
            if module in SHARED or len(parts) < 2 or parts[1] in allowed:
                continue
            if parts[1] in ORDER or parts[1] in {"api", "cli", "checks", "campaign", "assemble", "config"}:
                wrong.append(f"{path.relative_to(RIG.parent)} imports {module}")
    assert wrong == []


def test_no_flat_module_is_left_beside_the_layers():
    flat = sorted(p.name for p in RIG.glob("*.py"))
    assert flat == ["__init__.py", "assemble.py", "campaign.py", "config.py"]
