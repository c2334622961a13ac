"""Repository invariants: the README's test command is CI's, and imports only point down."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# lowest first (DEVELOPERS' layering): a module may import its own layer or lower ones only
LAYERS = {
    "otter_gym.units": 0, "otter_gym.validation": 0, "otter_gym.dynamics": 0, "otter_gym.performance": 0,
    "otter_gym.observation": 0, "otter_gym.generators": 0, "otter_gym.jit_utils": 0, "otter_gym.sensors": 0,
    "otter_gym.sixdof": 0,  # the whole aircraft's dynamics (issue 30), beside otter_gym.dynamics
    "otter_gym.sixdof.batch": 1,  # its plant with the surface faults (otter_gym.faults), as the pitch kernel
    "otter_gym.faults": 1, "otter_gym.references": 1, "otter_gym.disturbances": 1, "otter_gym.scoring": 1,
    "otter_gym.policies": 1, "otter_gym.sampling": 1,
    "otter_gym.scenarios": 2, "otter_gym.levels": 2,
    "otter_gym.envs": 3, "otter_gym.evaluation": 3, "otter_gym.wrappers": 3, "otter_gym": 3,
    "baselines": 4,
    "experiments": 5,
}  # fmt: skip


def _layer(module: str) -> int | None:
    best = None
    for prefix, layer in LAYERS.items():
        if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, layer)
    return None if best is None else best[1]


def _imports(path: Path, module: str) -> list[str]:
    tree = ast.parse(path.read_text())
    pkg = module.rsplit(".", 1)[0] if path.name != "__init__.py" else module
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
                out += [name] if node.module else [f"{name}.{a.name}" for a in node.names]
            else:
                out.append(node.module)
    return out


def _modules():
    for top in ("otter_gym", "baselines", "experiments"):
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield path, ".".join(parts)


@pytest.mark.parametrize("path, module", list(_modules()), ids=lambda x: str(x) if isinstance(x, str) else "")
def test_imports_point_down(path, module):
    mine = _layer(module)
    assert mine is not None, f"{module} has no layer in tests/test_packaging.py"
    for imported in _imports(path, module):
        theirs = _layer(imported)
        if theirs is None or imported == "otter_gym":
            continue  # third-party, or the package root (registration only)
        assert theirs <= mine, f"{module} (layer {mine}) imports {imported} (layer {theirs})"
        if module.startswith("otter_gym.policies"):
            assert not imported.startswith(("otter_gym.faults", "otter_gym.scenarios", "otter_gym.envs")), (
                f"{module} imports {imported}: a controller must not see the true fault"
            )


def test_readme_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    cmd = 'pip install torch==2.13.0 && pip install -e ".[rl,ray,zoo,test]" && pytest'
    assert cmd in readme
    assert any(line.strip() == cmd for line in ci.splitlines())
