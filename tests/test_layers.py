"""The house's import graph: data flows one way, and no module names a higher layer by a
string (the built-in plug-ins are entry points in ``pyproject.toml``)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src" / "leftturn"

# Lower first. A module may import only from its own layer's packages or lower ones.
LAYERS = (
    ("errors", "provenance", "state"),
    ("registry",),
    ("config",),
    ("scenario",),
    ("sim",),
    ("sensing",),
    ("intent", "planning"),
    ("control",),
    ("metrics",),
    ("store",),
    ("experiment", "env"),  # the Gymnasium environment wraps the Episode as run_episode does
    ("report",),
    ("cli", "__init__"),
)
RANK = {name: k for k, names in enumerate(LAYERS) for name in names}


def _layer(path: Path) -> str:
    rel = path.relative_to(SRC)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: Path):
    """(target package, line) of every ``leftturn`` import, the lazy ones in functions
    included, and of every ``"leftturn.x...:attr"`` string (an import by name)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            parts = node.module.split(".")
            if parts[0] == "leftturn" and len(parts) > 1:
                yield parts[1], node.lineno, node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "leftturn" and len(parts) > 1:
                    yield parts[1], node.lineno, alias.name
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            for m in re.finditer(r"\bleftturn\.(\w+)[\w.]*:\w+", node.value):
                yield m.group(1), node.lineno, "string " + m.group(0)


def test_every_module_has_a_layer() -> None:
    layers = {_layer(p) for p in SRC.rglob("*.py")}
    assert layers <= set(RANK), f"add to LAYERS: {sorted(layers - set(RANK))}"


def test_no_import_goes_up_a_layer() -> None:
    """Lazy imports count: a function-level import is still an arrow."""
    up = []
    for path in sorted(SRC.rglob("*.py")):
        me = _layer(path)
        for target, line, what in _imports(path):
            if target in RANK and RANK[target] > RANK[me]:
                up.append(f"{path.relative_to(SRC)}:{line} {me} -> {target} ({what})")
    assert not up, "\n".join(up)


def test_only_sim_imports_sumos_bindings() -> None:
    found = []
    for path in sorted(SRC.rglob("*.py")):
        if _layer(path) == "sim":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            if any(n.split(".")[0] in ("libsumo", "traci") for n in names):
                found.append(f"{path.relative_to(SRC)}:{node.lineno}")
    assert not found, found


def test_the_truth_metrics_share_no_code_with_what_they_check() -> None:
    """A planner's error must not be able to hide in the metric that checks it: the metrics
    import neither planning, nor intent, nor control."""
    shared = [
        f"{path.relative_to(SRC)}:{line} ({what})"
        for path in sorted((SRC / "metrics").rglob("*.py"))
        for target, line, what in _imports(path)
        if target in ("planning", "intent", "control")
    ]
    assert not shared, shared
