"""The core stays pure: no ROS, plotting or HTTP import, and answering from a saved model needs no sklearn."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from costmap_learning.model.persistence import save_model
from costmap_learning.model.records import PlacementModel

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "costmap_learning"
CORE = [
    "demonstrations",
    "store",
    "model",
    "query",
    "evaluation",
    "config.py",
    "circular.py",
    "errors.py",
    "objects.py",
    "geometry.py",
    "srv",
]
FORBIDDEN = {"rospy", "rosgraph", "genpy", "matplotlib", "fastapi", "uvicorn", "costmap_learning.adapters"}


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_core_modules_import_no_adapter_library() -> None:
    files = [
        path
        for entry in CORE
        for path in ((PACKAGE / entry).rglob("*.py") if (PACKAGE / entry).is_dir() else [PACKAGE / entry])
    ]
    assert len(files) > 10
    for path in files:
        # srv/ generates the ROS types on demand: genpy is imported inside a function there, never at the top.
        bad = {
            name
            for name in _imports(path)
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN) and "srv" not in path.parts
        }
        assert not bad, f"{path.relative_to(PACKAGE)} imports {sorted(bad)}"


def test_answering_from_a_saved_model_imports_no_sklearn_ros_or_matplotlib(
    real_model: PlacementModel, tmp_path: Path
) -> None:
    model_path = tmp_path / "m.json"
    save_model(real_model, model_path)
    script = (
        "import sys\n"
        "from costmap_learning import Placements\n"
        "from costmap_learning.model.persistence import load_model\n"
        f"p = Placements(load_model({str(model_path)!r}))\n"
        "a = p.costmap('SPOON', placed=[('BOWL', -0.75, 1.06)])\n"
        "a.raster(0.02); a.sample(10, seed=1)\n"
        "loaded = sorted(m for m in ('sklearn', 'rospy', 'matplotlib', 'genpy') if m in sys.modules)\n"
        "print(loaded)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=120)
    assert result.stdout.strip() == "[]", result.stdout + result.stderr


def test_the_store_is_a_data_in_stage_that_model_and_queries_never_import() -> None:
    # data in (demonstrations, store) -> model -> query -> adapters: SQL stays in the store.
    store_files = list((PACKAGE / "store").rglob("*.py"))
    assert store_files
    allowed = ("costmap_learning.config", "costmap_learning.errors", "costmap_learning.demonstrations")
    for path in store_files:
        own = {
            n
            for n in _imports(path)
            if n.startswith("costmap_learning.") and not n.startswith("costmap_learning.store")
        }
        bad = {n for n in own if not n.startswith(allowed)}
        assert not bad, (
            f"store/{path.name} imports {sorted(bad)}: the store may use only config, errors, demonstrations"
        )
    for entry in ("demonstrations", "model", "query", "evaluation"):
        for path in (PACKAGE / entry).rglob("*.py"):
            bad = {
                n
                for n in _imports(path)
                if n.split(".")[0] in ("sqlalchemy", "psycopg") or n.startswith("costmap_learning.store")
            }
            assert not bad, f"{path.relative_to(PACKAGE)} imports {sorted(bad)}: only the store may talk to a database"
