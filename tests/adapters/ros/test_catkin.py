"""The repository as a catkin package, and the ROS command-line tools on it (issue 8 section 2, issue 9 section 3).

A catkin workspace whose ``src/`` links to this repository is built from scratch with Debian's ``catkin_make``
in a temporary directory. The tests check what every installed message generator produced and the MD5 sums in
the generated code, that ``costmap_learning`` imports as the whole package with and without the devel space,
and that ``rossrv``, ``rospack``, ``rosrun`` and ``rosservice`` work with the system Python and with the
venv's, from a directory other than the repository.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[3]
SYSTEM_PYTHON = "/usr/bin/python3"
MD5 = {"GetCostmap": "fa8128cd0094d2afeddab2bff5c491ff", "GetSymbolicLocation": "f99e5ce592d1f9719ae5bfd0ede0ea32"}
# This project's services for learning while serving (issue 12 section 2): pinned so that a client built
# against one release keeps finding them.
LIVE_MD5 = {"AddDemonstrations": "8d56f756d0c9a07a5f1895ee3af9bb19", "ModelInfo": "33f611d95848a9a2218e93dc2197e50e"}
BUILD_TIMEOUT = 600.0
NODE_START_TIMEOUT = 120.0
NAMESPACE = "/rosrun_test"
# Variables of an outer ROS or catkin environment that would make the build or the imports not "from scratch".
OUTER_VARIABLES = ("PYTHONPATH", "ROS_PACKAGE_PATH", "CMAKE_PREFIX_PATH", "LD_LIBRARY_PATH", "PKG_CONFIG_PATH")

for _tool in ("catkin_make", "rossrv", "rospack", "rosrun", "rosservice"):
    if shutil.which(_tool) is None:
        pytest.skip(
            f"{_tool} not found; run scripts/install.sh (Debian's catkin, rospack-tools, rosbash)",
            allow_module_level=True,
        )
if not Path(SYSTEM_PYTHON).is_file():
    pytest.skip(f"{SYSTEM_PYTHON} not found; the ROS tools run with Debian's Python", allow_module_level=True)


def clean_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """*base* (default ``os.environ``) without the variables an outer ROS or catkin set-up adds."""
    env = dict(os.environ if base is None else base)
    for name in OUTER_VARIABLES:
        env.pop(name, None)
    return env


def run(command: list[str], env: dict[str, str], cwd: Path, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run *command* in *cwd*; PWD follows, since catkin_make takes the workspace from it."""
    env = dict(env, PWD=str(cwd))
    return subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)


class Workspace:
    """A built catkin workspace and the environment its ``devel/setup.bash`` gives."""

    def __init__(self, root: Path, build_log: str) -> None:
        self.root = root
        self.devel = root / "devel"
        self.build_log = build_log
        self.python_dir = self.devel / "lib" / "python3" / "dist-packages" / "costmap_learning"

    def environment(self, base: dict[str, str] | None = None) -> dict[str, str]:
        """*base* after ``source devel/setup.bash`` (from a clean start)."""
        result = subprocess.run(
            ["bash", "-c", 'source "$0/setup.bash" && env -0', str(self.devel)],
            env=clean_environment(base),
            capture_output=True,
            timeout=60,
            check=True,
        )
        pairs = (item.partition("=") for item in result.stdout.decode().split("\0") if "=" in item)
        return {name: value for name, _, value in pairs}

    def generators(self) -> list[str]:
        match = re.search(r"Using these message generators: (\S+)", self.build_log)
        assert match, self.build_log[-3000:]
        return match.group(1).split(";")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """A workspace whose src/ links to this repository, built from scratch with ``catkin_make``."""
    root = tmp_path_factory.mktemp("catkin_ws")
    (root / "src").mkdir()
    (root / "src" / "costmap_learning").symlink_to(REPO, target_is_directory=True)
    # Debian's catkin runs its Python helpers with PYTHON_EXECUTABLE; name Debian's Python, which has catkin_pkg,
    # rather than whichever python3 comes first on PATH.
    result = run(
        ["catkin_make", "-C", str(root), f"-DPYTHON_EXECUTABLE={SYSTEM_PYTHON}"],
        env=clean_environment(),
        cwd=root,
        timeout=BUILD_TIMEOUT,
    )
    log = result.stdout + result.stderr
    assert result.returncode == 0, f"catkin_make failed:\n{log[-6000:]}"
    return Workspace(root, log)


# -- what catkin generated ----------------------------------------------------------------------------------


def python_md5(path: Path, class_name: str) -> str:
    """The ``_md5sum`` assigned in class *class_name* of the generated Python module *path*."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ClassDef) and node.name == class_name:
            for statement in node.body:
                if (
                    isinstance(statement, ast.Assign)
                    and [getattr(t, "id", None) for t in statement.targets] == ["_md5sum"]
                    and isinstance(statement.value, ast.Constant)
                ):
                    return str(statement.value.value)
    raise AssertionError(f"no {class_name}._md5sum in {path}")


def lisp_md5(path: Path, message: str) -> str:
    """The string the generated ``roslisp-msg-protocol:md5sum`` method of ``<message>`` returns."""
    pattern = (
        r"\(cl:defmethod roslisp-msg-protocol:md5sum \(\(type \(cl:eql '<" + re.escape(message) + r">\)\)\)"
        r'\s*"[^"]*"\s*"([0-9a-f]{32})"\)'
    )
    match = re.search(pattern, path.read_text())
    assert match, f"no md5sum method for {message} in {path}"
    return match.group(1)


def cpp_md5(path: Path, service: str) -> str:
    """The string ``ros::service_traits::MD5Sum<costmap_learning::service>::value()`` returns."""
    pattern = (
        r"struct MD5Sum< ::costmap_learning::" + re.escape(service) + r" >\s*\{\s*static const char\* value\(\)"
        r'\s*\{\s*return "([0-9a-f]{32})";'
    )
    match = re.search(pattern, path.read_text())
    assert match, f"no MD5Sum<{service}> in {path}"
    return match.group(1)


def test_every_installed_generator_generated_the_services(workspace: Workspace) -> None:
    generators = workspace.generators()
    assert {"genpy", "genlisp"} <= set(generators), generators
    services = ("GetCostmap", "GetSymbolicLocation", "GetCostmapGrid", *LIVE_MD5)
    expected = {
        "genpy": [workspace.python_dir / "srv" / f"_{name}.py" for name in services]
        + [workspace.python_dir / "srv" / "__init__.py"],
        "genlisp": [
            workspace.devel / "share" / "common-lisp" / "ros" / "costmap_learning" / "srv" / f"{name}.lisp"
            for name in services
        ],
        "gencpp": [
            workspace.devel / "include" / "costmap_learning" / f"{name}{part}.h"
            for name in services
            for part in ("", "Request", "Response")
        ],
    }
    for generator in generators:
        for path in expected.get(generator, []):
            assert path.is_file(), f"{generator} did not write {path}"
        target = f"costmap_learning_generate_messages_{generator.removeprefix('gen')}"
        assert f"Built target {target}" in workspace.build_log, f"{target} was not built"


@pytest.mark.parametrize("service", sorted(MD5))
def test_generated_code_has_the_original_md5_sums(workspace: Workspace, service: str) -> None:
    assert python_md5(workspace.python_dir / "srv" / f"_{service}.py", service) == MD5[service]
    lisp = workspace.devel / "share" / "common-lisp" / "ros" / "costmap_learning" / "srv" / f"{service}.lisp"
    # roslisp asks the request and the response for the service's sum
    assert lisp_md5(lisp, f"{service}-request") == MD5[service]
    assert lisp_md5(lisp, f"{service}-response") == MD5[service]
    if "gencpp" in workspace.generators():
        assert cpp_md5(workspace.devel / "include" / "costmap_learning" / f"{service}.h", service) == MD5[service]


@pytest.mark.parametrize("service", sorted(LIVE_MD5))
def test_every_generator_gives_the_live_services_the_md5_of_the_generated_python(
    workspace: Workspace, service: str
) -> None:
    import costmap_learning.srv as srv

    assert getattr(srv, service)._md5sum == LIVE_MD5[service]
    assert python_md5(workspace.python_dir / "srv" / f"_{service}.py", service) == LIVE_MD5[service]
    lisp = workspace.devel / "share" / "common-lisp" / "ros" / "costmap_learning" / "srv" / f"{service}.lisp"
    assert lisp_md5(lisp, f"{service}-request") == LIVE_MD5[service]
    assert lisp_md5(lisp, f"{service}-response") == LIVE_MD5[service]
    if "gencpp" in workspace.generators():
        path = workspace.devel / "include" / "costmap_learning" / f"{service}.h"
        assert cpp_md5(path, service) == LIVE_MD5[service]


# -- importing costmap_learning with and without the devel space ---------------------------------------------

IMPORT_CHECK = """
import importlib.util, json, costmap_learning, costmap_learning.srv as srv
from costmap_learning import srv as same
assert same is srv
facts = {
    "package": costmap_learning.__file__, "path": list(costmap_learning.__path__), "srv": srv.__file__,
    "md5": {name: getattr(srv, name)._md5sum for name in ("GetCostmap", "GetSymbolicLocation")},
    "grid": srv.GetCostmapGrid._type, "numpy": importlib.util.find_spec("numpy") is not None,
}
try:
    facts["api"] = costmap_learning.Placements.__module__
    facts["bundled_data"] = costmap_learning.DEFAULT_DATA.is_file()
except AttributeError as error:
    facts["api_error"] = str(error)
print(json.dumps(facts))
"""


def import_facts(python: str, env: dict[str, str], cwd: Path) -> dict[str, object]:
    result = run([python, "-c", IMPORT_CHECK], env=env, cwd=cwd)
    assert result.returncode == 0, result.stderr
    facts: dict[str, object] = json.loads(result.stdout)
    return facts


def test_without_the_devel_space_srv_is_the_pip_installed_package(tmp_path: Path) -> None:
    env = dict(clean_environment(), COSTMAP_LEARNING_GENPY_CACHE=str(tmp_path / "genpy"))
    facts = import_facts(sys.executable, env, tmp_path)
    assert Path(str(facts["srv"])).is_relative_to(REPO / "src" / "costmap_learning" / "srv")
    assert facts["md5"] == MD5
    assert facts["api"] == "costmap_learning.query.placements"
    assert facts["bundled_data"] is True


def test_with_the_devel_space_the_venv_gets_the_whole_package_and_the_catkin_types(
    workspace: Workspace, tmp_path: Path
) -> None:
    facts = import_facts(sys.executable, workspace.environment(), tmp_path)
    assert Path(str(facts["srv"])).is_relative_to(workspace.python_dir / "srv"), facts
    assert facts["md5"] == MD5
    assert facts["grid"] == "costmap_learning/GetCostmapGrid"
    assert facts["api"] == "costmap_learning.query.placements", facts
    assert facts["bundled_data"] is True
    source = (workspace.root / "src" / "costmap_learning" / "src" / "costmap_learning").resolve()
    assert [Path(p).resolve() for p in facts["path"]] == [workspace.python_dir.resolve(), source]  # type: ignore[union-attr]


def test_with_the_devel_space_the_system_python_imports_srv(workspace: Workspace, tmp_path: Path) -> None:
    facts = import_facts(SYSTEM_PYTHON, workspace.environment(), tmp_path)
    assert facts["md5"] == MD5
    assert Path(str(facts["srv"])).is_relative_to(workspace.python_dir / "srv"), facts
    if facts["numpy"]:
        assert facts["api"] == "costmap_learning.query.placements", facts
    else:  # Debian's Python without numpy: srv works, the rest says what is missing
        assert "cannot import 'numpy'" in str(facts["api_error"])
        assert ".venv/bin/python" in str(facts["api_error"])


# -- rossrv, rospack ----------------------------------------------------------------------------------------


def rossrv(python: str | None, *args: str, env: dict[str, str], cwd: Path) -> str:
    command = [python, "/usr/bin/rossrv", *args] if python else ["rossrv", *args]
    result = run(command, env=env, cwd=cwd)
    # rossrv exits 0 even when it cannot locate a type, and says so on stderr
    assert result.returncode == 0 and not result.stderr.strip(), result.stderr
    return result.stdout


def assert_rossrv_works(python: str | None, env: dict[str, str], cwd: Path) -> None:
    shown = rossrv(python, "show", "costmap_learning/GetCostmap", env=env, cwd=cwd)
    assert "geometry_msgs/Point[] bottem_lefts" in shown
    assert "  float64 x" in shown  # the geometry_msgs .msg files are installed
    assert "string[] placed_object_types" in shown
    for service, md5 in MD5.items():
        assert rossrv(python, "md5", f"costmap_learning/{service}", env=env, cwd=cwd).strip() == md5


@pytest.mark.parametrize("python", [SYSTEM_PYTHON, sys.executable], ids=["system", "venv"])
def test_rossrv_in_the_devel_space(workspace: Workspace, tmp_path: Path, python: str) -> None:
    assert_rossrv_works(python, workspace.environment(), tmp_path)


def test_rossrv_with_the_repository_on_ros_package_path(tmp_path: Path) -> None:
    env = dict(clean_environment(), ROS_PACKAGE_PATH=str(REPO))
    shown = rossrv(SYSTEM_PYTHON, "show", "costmap_learning/GetCostmap", env=env, cwd=tmp_path)
    assert "  float64 x" in shown
    assert_rossrv_works(sys.executable, env, tmp_path)


def venv_wrapper(tool: str) -> Path:
    """``.venv/bin/TOOL``, which scripts/install.sh writes; required when the tests run in that venv."""
    wrapper = REPO / ".venv" / "bin" / tool
    if not wrapper.is_file():
        if Path(sys.prefix).resolve() == (REPO / ".venv").resolve():
            pytest.fail(f"{wrapper} is missing; scripts/install.sh writes it")
        pytest.skip(f"{wrapper} is written by scripts/install.sh, which made no {REPO / '.venv'}")
    return wrapper


def test_rossrv_wrapper_of_the_venv(tmp_path: Path) -> None:
    wrapper = venv_wrapper("rossrv")
    assert_rossrv_works(
        None,
        dict(clean_environment(), PATH=f"{wrapper.parent}{os.pathsep}/usr/bin:/bin", ROS_PACKAGE_PATH=str(REPO)),
        tmp_path,
    )


def test_rospack_finds_the_package(workspace: Workspace, tmp_path: Path) -> None:
    on_path = run(
        ["rospack", "find", "costmap_learning"], env=dict(clean_environment(), ROS_PACKAGE_PATH=str(REPO)), cwd=tmp_path
    )
    assert on_path.returncode == 0 and Path(on_path.stdout.strip()) == REPO, on_path.stderr
    in_workspace = run(["rospack", "find", "costmap_learning"], env=workspace.environment(), cwd=tmp_path)
    assert in_workspace.returncode == 0, in_workspace.stderr
    assert Path(in_workspace.stdout.strip()) == workspace.root / "src" / "costmap_learning"


def test_rosrun_and_roslaunch_locate_the_node_and_the_launch_file(workspace: Workspace, tmp_path: Path) -> None:
    environments = {
        REPO: dict(clean_environment(), ROS_PACKAGE_PATH=str(REPO)),
        workspace.root / "src" / "costmap_learning": workspace.environment(),
    }
    for package_dir, env in environments.items():
        located = run(["rosrun", "--prefix", "echo", "costmap_learning", "costmap_learning_node"], env, tmp_path)
        assert located.returncode == 0, located.stderr
        assert Path(located.stdout.strip()) == package_dir / "nodes" / "costmap_learning_node"
        launch = run(["roslaunch", "--files", "costmap_learning", "costmap_learning.launch"], env, tmp_path)
        assert launch.returncode == 0, launch.stderr
        assert Path(launch.stdout.strip()) == package_dir / "launch" / "costmap_learning.launch"


# -- rosrun the node, rosservice call from elsewhere ---------------------------------------------------------


def service_is_up(master_uri: str, name: str) -> bool:
    try:
        code, _, _ = xmlrpc.client.ServerProxy(master_uri).lookupService("/costmap_learning_tests", name)
        return bool(code == 1)
    except (OSError, xmlrpc.client.Error):
        return False


@pytest.fixture(scope="module")
def rosrun_node(
    roscore: dict[str, str],
    workspace: Workspace,
    tmp_path_factory: pytest.TempPathFactory,
    stop_process: Callable[[subprocess.Popen[bytes]], None],
) -> Iterator[dict[str, str]]:
    """``rosrun costmap_learning costmap_learning_node`` in the devel space; yields that environment."""
    env = workspace.environment(roscore)
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    log = elsewhere / "node.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            ["rosrun", "costmap_learning", "costmap_learning_node", f"__ns:={NAMESPACE}"],
            env=env,
            cwd=elsewhere,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + NODE_START_TIMEOUT
        while not service_is_up(env["ROS_MASTER_URI"], f"{NAMESPACE}/get_symbolic_location"):
            if process.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"rosrun node did not come up (exit {process.poll()}):\n{log.read_text(errors='replace')}")
            time.sleep(0.2)
        yield env
    finally:
        stop_process(process)


REQUEST = "{object_type: BOWL, name: ALICE, context: BREAKFAST, storage: true}"


@pytest.fixture(scope="module")
def expected_location() -> str:
    from costmap_learning import Placements, load_or_fit

    model, _ = load_or_fit(None)
    return Placements(model).symbolic_location("BOWL", human="ALICE", context="BREAKFAST", storage=True)


def test_rosservice_of_the_system_python_in_the_devel_space_from_another_directory(
    rosrun_node: dict[str, str], expected_location: str, tmp_path: Path
) -> None:
    env = dict(rosrun_node, PATH=f"/usr/bin:/bin{os.pathsep}{rosrun_node.get('PATH', '')}")
    result = run(["rosservice", "call", f"{NAMESPACE}/get_symbolic_location", REQUEST], env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f'location: "{expected_location}"'
    info = run(["rosservice", "info", f"{NAMESPACE}/get_costmap"], env=env, cwd=tmp_path)
    assert "costmap_learning/GetCostmap" in info.stdout, info.stderr


def test_rosservice_wrapper_of_the_venv_from_another_directory(
    roscore: dict[str, str], rosrun_node: dict[str, str], expected_location: str, tmp_path: Path
) -> None:
    wrapper = venv_wrapper("rosservice")
    env = clean_environment(roscore)  # no devel space, no PYTHONPATH
    result = run([str(wrapper), "call", f"{NAMESPACE}/get_symbolic_location", REQUEST], env=env, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f'location: "{expected_location}"'
