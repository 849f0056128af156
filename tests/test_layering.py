"""Lower parts never import higher ones (STYLE.md anti-pattern 4): checked on the source with ast.

Every import counts: at the top of a module or inside a function, absolute or relative.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Each part of the harness and the parts it may import directly; it may also import whatever those may
# import. Read it from the foot: the utilities and the small top-level modules, then the scene, the metrics
# and scoring, the simulator, and at the head the evaluators, the CLI and the public API.
MAY_IMPORT: dict[str, tuple[str, ...]] = {
    "simbench.util": (),
    "simbench.geometry": (),
    "simbench.states": (),
    "simbench.collision": (),
    "simbench.trajectory": ("simbench.geometry", "simbench.states"),
    "simbench.tracking": ("simbench.trajectory",),
    "simbench.scene": ("simbench.util", "simbench.collision", "simbench.trajectory"),
    "simbench.metrics": ("simbench.scene",),
    "simbench.presets": ("simbench.metrics",),
    "simbench.scoring": ("simbench.presets", "simbench.tracking"),
    "simbench.policy": ("simbench.scene",),
    "simbench.records": ("simbench.presets",),
    "simbench.sim": ("simbench.scoring", "simbench.policy"),
    "simbench.report": ("simbench.records", "simbench.util"),
    "simbench.media": ("simbench.sim", "simbench.records", "simbench.report"),
    "simbench.eval": ("simbench.media",),
    "simbench.cli": ("simbench.eval",),
    # The public API (simbench/__init__.py): the scene, scoring and policy layers, never SUMO, media or reports.
    "simbench": ("simbench.scoring", "simbench.policy"),
}
# Outside the core: policies and rewards see the public API only (and their own package).
CLIENTS = {"policies": ("simbench",), "rewards": ("simbench",)}


@functools.cache
def reachable(part: str) -> frozenset[str]:
    """``part`` and every part it may import, directly or through another."""
    out = {part}
    for below in MAY_IMPORT[part]:
        out |= reachable(below)
    return frozenset(out)


def part_of(module: str) -> str | None:
    """The MAY_IMPORT entry that holds ``module`` (``simbench`` itself only for the package's ``__init__``)."""
    if module == "simbench":
        return "simbench"
    matches = [p for p in MAY_IMPORT if p != "simbench" and (module == p or module.startswith(p + "."))]
    return max(matches, key=len) if matches else None


def module_name(path: Path, root: Path) -> str:
    return ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")


def imports(path: Path, module: str) -> set[str]:
    """Every module ``path`` imports, relative imports resolved against ``module``."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package[: len(package) - (node.level - 1)]
                base = ".".join(parent + ([node.module] if node.module else []))
            # ``from simbench.scene import record`` imports the submodule simbench.scene.record
            found.add(base)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found


def layering_problems(root: Path) -> list[str]:
    """Every import under ``root``'s ``simbench/``, ``policies/`` and ``rewards/`` that breaks the rules above."""
    problems = []
    for path in sorted((root / "simbench").rglob("*.py")):
        module = module_name(path, root)
        own = part_of(module)
        if own is None:
            problems.append(f"{module} is in no part of simbench: add it to MAY_IMPORT in tests/test_layering.py")
            continue
        for imported in sorted(imports(path, module)):
            top = imported.split(".")[0]
            if top in CLIENTS:
                problems.append(f"{module} imports {imported}: the core reaches {top} only through the registry")
            elif top == "simbench":
                target = part_of(imported)
                if target is None or target not in reachable(own):
                    problems.append(f"{module} (part {own}) imports {imported} (part {target}), which {own} may not import")
    for client, allowed in CLIENTS.items():
        for path in sorted((root / client).rglob("*.py")):
            module = module_name(path, root)
            for imported in sorted(imports(path, module)):
                top = imported.split(".")[0]
                if top == "simbench" and imported not in allowed:
                    problems.append(f"{module} imports {imported}: {client} use the public API, 'from simbench import ...'")
                elif top in CLIENTS and top != client:
                    problems.append(f"{module} imports {imported}: {client} may not import {top}")
    return problems


def test_the_tree_keeps_its_layers():
    problems = layering_problems(ROOT)
    assert not problems, "\n".join(problems)


def test_every_part_exists():
    for part in MAY_IMPORT:
        base = ROOT / Path(*part.split("."))
        assert base.with_suffix(".py").exists() or (base / "__init__.py").exists(), f"{part} is listed but does not exist"


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name in ("simbench/__init__.py", "simbench/scene/__init__.py", "simbench/sim/__init__.py", "policies/__init__.py"):
        files.setdefault(name, "")
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


def test_an_upward_import_is_caught(tmp_path):
    root = _tree(tmp_path, {"simbench/scene/spy.py": "def f():\n    from simbench.sim.episode import run_episode\n"})
    assert layering_problems(root) == [
        "simbench.scene.spy (part simbench.scene) imports simbench.sim.episode (part simbench.sim), "
        "which simbench.scene may not import"
    ]


def test_a_relative_upward_import_is_caught(tmp_path):
    root = _tree(
        tmp_path, {"simbench/scene/spy.py": "from ..sim import episode\n", "simbench/scene/ok.py": "from .record import Scene\n"}
    )
    assert layering_problems(root) == [
        "simbench.scene.spy (part simbench.scene) imports simbench.sim (part simbench.sim), which simbench.scene may not import"
    ]


def test_a_downward_import_passes(tmp_path):
    root = _tree(tmp_path, {"simbench/sim/ok.py": "from simbench.scene.record import Scene\nfrom simbench.util import jsonl\n"})
    assert layering_problems(root) == []


def test_a_policy_reaching_past_the_public_api_is_caught(tmp_path):
    root = _tree(tmp_path, {"policies/mine.py": "from simbench import Trajectory\nfrom simbench.collision import BoxCollider\n"})
    assert layering_problems(root) == [
        "policies.mine imports simbench.collision: policies use the public API, 'from simbench import ...'"
    ]


def test_the_core_importing_a_policy_is_caught(tmp_path):
    root = _tree(tmp_path, {"simbench/sim/spy.py": "import policies.idm\n"})
    assert layering_problems(root) == [
        "simbench.sim.spy imports policies.idm: the core reaches policies only through the registry"
    ]


def test_a_module_outside_every_part_is_caught(tmp_path):
    root = _tree(tmp_path, {"simbench/newthing.py": ""})
    assert layering_problems(root) == [
        "simbench.newthing is in no part of simbench: add it to MAY_IMPORT in tests/test_layering.py"
    ]
