"""Debian's /usr/bin/python3 (no numpy) runs ROS's tools: they import costmap_learning.srv from this checkout.

``scripts/install.sh`` puts the checkout's ``src`` on that Python's path (a ``.pth`` file); the package
imports its numpy-using parts only on use. So, with nothing but the repository on ROS_PACKAGE_PATH, Debian's
``rossrv md5`` and ``rossrv show`` work, without a catkin workspace and without the venv.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[3]
SYSTEM_PYTHON = "/usr/bin/python3"
MD5 = {"GetCostmap": "fa8128cd0094d2afeddab2bff5c491ff", "GetSymbolicLocation": "f99e5ce592d1f9719ae5bfd0ede0ea32"}


def _fresh_env(tmp_path: Path) -> dict[str, str]:
    """A new shell's environment: no PYTHONPATH, no workspace, no venv; only the repository as ROS package."""
    return {
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path),
        "LANG": "C.UTF-8",
        "ROS_PACKAGE_PATH": f"{REPO}:/usr/share",
        "COSTMAP_LEARNING_GENPY_CACHE": str(tmp_path / "genpy"),
    }


def _run(command: list[str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command, env=_fresh_env(tmp_path), cwd=tmp_path, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module", autouse=True)
def _tools() -> None:
    if shutil.which("rossrv", path="/usr/bin") is None:
        pytest.skip("Debian's rossrv is not installed (python3-rosmsg, from scripts/install.sh)")


def test_the_system_python_sees_this_checkout(tmp_path: Path) -> None:
    found = _run([SYSTEM_PYTHON, "-c", "import costmap_learning.srv as s; print(s.__file__)"], tmp_path)
    assert found.returncode == 0, f"run scripts/install.sh: {found.stderr}"
    assert Path(found.stdout.strip()).is_relative_to(REPO / "src"), found.stdout


@pytest.mark.parametrize("service", sorted(MD5))
def test_system_rossrv_md5_and_show_with_the_package_on_ros_package_path(service: str, tmp_path: Path) -> None:
    md5 = _run(["/usr/bin/rossrv", "md5", f"costmap_learning/{service}"], tmp_path)
    assert md5.stdout.strip() == MD5[service], md5.stdout + md5.stderr
    show = _run(["/usr/bin/rossrv", "show", f"costmap_learning/{service}"], tmp_path)
    assert show.returncode == 0 and "string object_type" in show.stdout, show.stdout + show.stderr


def test_the_system_python_says_what_is_missing_beyond_srv(tmp_path: Path) -> None:
    probe = (
        "import costmap_learning\ntry:\n    costmap_learning.Placements\nexcept AttributeError as e:\n    print(e)\n"
    )
    result = _run([SYSTEM_PYTHON, "-c", probe], tmp_path)
    assert result.returncode == 0, result.stderr
    if subprocess.run([SYSTEM_PYTHON, "-c", "import numpy"], capture_output=True).returncode != 0:
        assert "cannot import 'numpy'" in result.stdout and ".venv/bin/python" in result.stdout, result.stdout


def test_importing_srv_loads_nothing_heavy() -> None:
    code = (
        "import sys, costmap_learning.srv\n"
        "print(sorted(m for m in ('sklearn', 'scipy', 'matplotlib') if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert result.stdout.strip() == "[]"
