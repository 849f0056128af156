"""Lower layers never import higher ones (STYLE.md anti-pattern 4): checked on the source with ast."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Each module may import only modules of its own layer or below.
LAYERS = [
    {"simbench.states", "simbench.provenance", "simbench.atomic_files", "simbench.geometry", "simbench.arrayfile", "simbench.jsonfile", "simbench.typed_yaml", "simbench.workers"},
    {"simbench.trajectory", "simbench.scene", "simbench.palette", "simbench.scene_checks", "simbench.tracking", "simbench.map_index", "simbench.collision",
     "simbench.scenario", "simbench.two_stage"},
    {"simbench.scene_builder", "simbench.scene_json", "simbench.scene_binary", "simbench.trajectory_io", "simbench.scene_index",
     "simbench.sumo_build", "simbench.suites"},
    {"simbench.ego_areas", "simbench.metrics", "simbench.sumo_map", "simbench.observation", "simbench.observation_json"},
    {"simbench.presets", "simbench.scoring", "simbench.sumo_world", "simbench.policy"},
    {"simbench.episode"},
    {"simbench.episode_scoring", "simbench.results", "simbench.log_scenes", "simbench.road_mesh", "simbench.top_view"},
    {"simbench.episode_events"},
    {"simbench.replay"},
    {"simbench.episode_media"},
    {"simbench.runner", "simbench.scene_cache", "simbench.scene_media"},
    {"simbench.evaluation"},
    {"simbench.run_folder"},
    {"simbench.report_html", "simbench.report_markdown"},
    {"simbench.report_table", "simbench.report", "simbench.run_compare", "simbench.cli", "simbench"},
]


def layer_of(module: str) -> int:
    best = None
    for level, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and (best is None or len(name) > len(best[1])):
                best = (level, name)
    assert best is not None, f"{module} is in no layer; add it to LAYERS"
    return best[0]


def imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found


def test_no_module_imports_a_higher_layer():
    problems = []
    for path in sorted((ROOT / "simbench").rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        own = layer_of(module)
        for imported in imports(path):
            if imported.split(".")[0] in ("policies", "rewards"):
                problems.append(f"{module} imports {imported}: the core reaches policies only through the registry")
            elif imported.startswith("simbench") and imported != "simbench" and layer_of(imported) > own:
                problems.append(f"{module} (layer {own}) imports {imported} (layer {layer_of(imported)})")
    assert not problems, "\n".join(problems)
