"""The package's shape, as a contract CI checks: layers import only downwards, no module
imports itself back through others, no source file outgrows a reading, and the top level
holds only folders and the entry module; and the test tree mirrors the layers.

The layer order, lowest first (a layer may import its own modules and any lower layer's):

    maze_sim                the worlds, free of ROS
    msg_defs                the interface contract and the observation layouts
    efe_glean_ros.common    provenance and statistics
    control, pvrnn          decisions and the controller law; the world model
    planning, recording     the agent; bags
    nodes                   the ROS 2 adapters
    rollout                 trials in-process and through the stack; data collection
    experiments             tables of trials
    figures, bench          figures of runs; benchmarks
    cli                     the command line
"""

from __future__ import annotations

import ast
from pathlib import Path

from repo_paths import REPO

ROOT = REPO
PACKAGES = ("efe_glean_ros", "maze_sim", "msg_defs")
LAYERS = (
    ("maze_sim",),
    ("msg_defs",),
    ("efe_glean_ros.common",),
    ("efe_glean_ros.control", "efe_glean_ros.pvrnn"),
    ("efe_glean_ros.planning", "efe_glean_ros.recording"),
    ("efe_glean_ros.nodes",),
    ("efe_glean_ros.rollout",),
    ("efe_glean_ros.experiments",),
    ("efe_glean_ros.figures", "efe_glean_ros.bench"),
    ("efe_glean_ros.cli",),
)
MAX_LINES = 400
# test/<layer>/test_<module>[_<aspect>].py tests that layer's module; test/system/ holds the
# tests of the whole stack and the repository, test/models/ those of the shipped networks
TEST_LAYERS = {"maze_sim": ROOT / "maze_sim", "msg_defs": ROOT / "msg_defs",
               **{p.name: p for p in (ROOT / "efe_glean_ros").iterdir()
                  if p.is_dir() and (p / "__init__.py").exists()}}
WHOLE = ("system", "models")


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            found[name.removesuffix(".__init__")] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every project module `name` imports, at module level or inside functions."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            targets.add(source)
            targets.update(f"{source}.{alias.name}" for alias in node.names)
    return {t for t in targets if t in modules and t != name}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _layer(module: str) -> int:
    for rank, layer in enumerate(LAYERS):
        if any(module == room or module.startswith(room + ".") for room in layer):
            return rank
    if module in PACKAGES:  # a package's own __init__
        return len(LAYERS)
    raise AssertionError(f"{module} belongs to no layer: add its folder to LAYERS")


def test_every_import_points_down_or_within_its_layer():
    upward = [
        f"{module} (layer {_layer(module)}) imports {target} (layer {_layer(target)})"
        for module, targets in _graph().items()
        for target in sorted(targets)
        if _layer(target) > _layer(module)
    ]
    assert not upward, "\n".join(upward)


def test_no_import_circle():
    graph = _graph()
    circles = []
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for target in sorted(graph[module]):
            if state.get(target) == 1:
                circles.append(" -> ".join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target, path + [target])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not circles, "\n".join(circles)


def test_no_source_file_over_the_limit():
    long = [
        f"{path.relative_to(ROOT)}: {n} lines"
        for package in (*PACKAGES, "test", "launch", "launch_scripts")
        for path in sorted((ROOT / package).rglob("*.py"))
        if (n := len(path.read_text().splitlines())) > MAX_LINES
    ]
    assert not long, "\n".join(long)


def test_the_package_top_level_holds_only_folders_and_the_entry_module():
    loose = sorted(
        p.name for p in (ROOT / "efe_glean_ros").iterdir()
        if p.is_file() and p.suffix == ".py" and p.name not in ("__init__.py", "cli.py")
    )
    assert not loose, f"modules outside a layer folder: {loose}"


def test_the_test_tree_mirrors_the_layers():
    """Each test file sits in its layer's folder and is named after the module it tests, so
    a module's tests are found from its name (the shared helpers stay at test/'s top)."""
    tests = ROOT / "test"
    misplaced = [p.name for p in tests.glob("test_*.py")]
    for folder in sorted(p for p in tests.iterdir() if p.is_dir() and p.name != "data"):
        if folder.name in WHOLE:
            continue
        if folder.name not in TEST_LAYERS:
            misplaced.append(f"{folder.name}/ (no such layer)")
            continue
        modules = {m.stem for m in TEST_LAYERS[folder.name].glob("*.py")} - {"__init__"}
        misplaced += [
            f"{folder.name}/{path.name}" for path in sorted(folder.glob("test_*.py"))
            if not any(path.stem == f"test_{m}" or path.stem.startswith(f"test_{m}_")
                       for m in modules)
        ]
    assert not misplaced, f"test files that name no module of their layer: {misplaced}"
