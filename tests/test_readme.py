"""The README as written: its runnable shell and Python blocks run, and its TOML blocks load.

A block is run when the line right before its opening fence is a mark:

- ``<!-- runnable -->``: run here. A shell block runs with ``bash -eo pipefail`` (not ``-u``: ROS's
  setup scripts read unset variables) in a fresh shell (the venv is *not* on PATH, as for a newcomer), a
  Python block with the venv's Python; both in a temporary
  copy of the repository that has ``../shared`` beside it and the repository's ``.venv``, so that the
  files the commands write land in the copy.
- ``<!-- runnable with a master -->`` and ``<!-- runnable with a node -->``: run by
  ``tests/adapters/ros/test_readme_ros.py`` the same way, with a roscore of its own (and a node on the
  bundled data) started first.

Shell blocks that are not marked (the set-up commands, which CI itself runs, the commands that start a node
and run until stopped, and the benchmarks) must match one of :data:`NOT_RUN_REASONS`, so that a new
unmarked block is a decision, not an accident.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from costmap_learning.config import load_config
from costmap_learning.query.vocabulary import Vocabulary

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
RUNNABLE = "<!-- runnable -->"
MARK = re.compile(r"^<!-- (runnable(?: with a (?:master|node))?) -->$")
FENCE = re.compile(r"^```(\w*)\s*$")


@dataclass(frozen=True)
class Block:
    """A fenced block of the README: its language, its text, the line its fence opens on, and its mark.

    ``mark`` is ``"runnable"``, ``"runnable with a master"``, ``"runnable with a node"`` or empty.
    """

    language: str
    text: str
    line: int
    mark: str

    @property
    def runnable(self) -> bool:
        """Run here, without ROS."""
        return self.mark == "runnable"


def readme_blocks(text: str) -> list[Block]:
    """Every fenced block of a Markdown text, in order."""
    blocks: list[Block] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if m is None:
            i += 1
            continue
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines) and not lines[i].startswith("```"):
            body.append(lines[i])
            i += 1
        if i == len(lines):
            raise AssertionError(f"README line {start + 1}: a fenced block is never closed")
        mark = MARK.match(lines[start - 1].strip()) if start > 0 else None
        blocks.append(Block(m.group(1), "\n".join(body) + "\n", start + 1, mark.group(1) if mark else ""))
        i += 1
    return blocks


BLOCKS = readme_blocks(README.read_text(encoding="utf-8"))
SHELL = [b for b in BLOCKS if b.language in ("bash", "sh", "shell", "console")]


def test_fences_are_parsed() -> None:
    """The parser itself: a marked and an unmarked block, and an unclosed fence is an error."""
    text = "intro\n<!-- runnable -->\n```bash\necho hi\n```\n\n```toml\na = 1\n```\n"
    assert readme_blocks(text) == [Block("bash", "echo hi\n", 3, "runnable"), Block("toml", "a = 1\n", 7, "")]
    text = "<!-- runnable with a node -->\n```sh\nrosservice list\n```\n<!-- runnable, maybe -->\n```sh\nx\n```\n"
    assert [b.mark for b in readme_blocks(text)] == ["runnable with a node", ""]
    with pytest.raises(AssertionError, match="never closed"):
        readme_blocks("```bash\necho\n")


def test_every_shell_block_is_run_or_says_why_not() -> None:
    """A shell block is either marked runnable or is one of the kinds that need what a test cannot give."""
    assert any(b.runnable for b in SHELL), "no README block is marked runnable"
    for b in SHELL:
        if b.mark:
            continue
        first = b.text.strip().splitlines()[0]
        assert any(reason(b.text) for reason in NOT_RUN_REASONS), (
            f"README line {b.line}: shell block starting {first!r} is neither marked {RUNNABLE} nor a "
            "set-up, ROS or benchmark block"
        )


def _is_setup(text: str) -> bool:
    return "scripts/install.sh" in text


def _starts_a_node(text: str) -> bool:
    commands = [line for line in text.strip().splitlines() if line and not line.startswith(("#", "export "))]
    return all(re.match(r"^(\.venv/bin/costmap-learning ros\b|roslaunch |roscore)", line) for line in commands)


def _is_benchmark(text: str) -> bool:
    return all(line.startswith(".venv/bin/python benchmarks/") for line in text.strip().splitlines())


NOT_RUN_REASONS = (_is_setup, _starts_a_node, _is_benchmark)
"""Unmarked shell blocks: set-up (CI runs it), commands that start a node and run until stopped (the ROS
tests start the node these ways), benchmarks."""


@pytest.fixture(scope="module")
def repo_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the repository with ``../shared`` beside it and the repository's venv."""
    root = tmp_path_factory.mktemp("readme")
    copy = root / REPO.name
    shutil.copytree(
        REPO,
        copy,
        ignore=shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", ".mypy_cache", ".ruff_cache"),
        symlinks=True,
    )
    venv = REPO / ".venv"
    if not (venv / "bin" / "python").exists():
        pytest.skip(f"the README's commands run with {venv}, which is missing (run scripts/install.sh)")
    (copy / ".venv").symlink_to(venv)
    shared = REPO.parent / "shared"
    if shared.is_dir():
        (root / "shared").symlink_to(shared)
    return copy


def fresh_shell_env(repo_copy: Path, home: Path) -> dict[str, str]:
    """The environment of a newcomer's new shell: nothing of the venv on PATH, a cache inside the copy."""
    env = {
        "PATH": "/usr/local/bin:/usr/bin:/bin",  # a fresh shell: nothing of the venv on PATH
        "HOME": str(home),
        "LANG": "C.UTF-8",
        "MPLBACKEND": "Agg",
        "COSTMAP_LEARNING_CACHE": str(repo_copy.parent / "cache"),
    }
    for key in ("PYENV_ROOT", "TMPDIR"):
        if key in os.environ:
            env[key] = os.environ[key]
    return env


def run_block(block: Block, repo_copy: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run a shell block with ``bash -eo pipefail``, or a Python block with the venv's Python, in the copy."""
    command = (
        [str(repo_copy / ".venv" / "bin" / "python"), "-c", block.text]
        if block.language == "python"
        else ["bash", "-eo", "pipefail", "-c", block.text]
    )
    return subprocess.run(
        command,
        cwd=repo_copy,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )


RUNNABLE_BLOCKS = [b for b in BLOCKS if b.runnable and b.language in ("bash", "sh", "shell", "console", "python")]


@pytest.mark.parametrize("block", RUNNABLE_BLOCKS, ids=lambda b: f"line{b.line}")
def test_runnable_block_runs_as_written(block: Block, repo_copy: Path, tmp_path: Path) -> None:
    if "../shared" in block.text and not (repo_copy.parent / "shared").is_dir():
        pytest.skip("the block reads ../shared, which is not beside the repository")
    result = run_block(block, repo_copy, fresh_shell_env(repo_copy, tmp_path / "home"))
    assert result.returncode == 0, (
        f"README line {block.line} failed with exit {result.returncode}:\n{block.text}\n"
        f"--- stdout ---\n{result.stdout[-3000:]}\n--- stderr ---\n{result.stderr[-3000:]}"
    )


TOML = [b for b in BLOCKS if b.language == "toml"]


def test_every_toml_block_loads(tmp_path: Path) -> None:
    """Vocabulary blocks (a [types] table) load as vocabularies; every other block loads as a config."""
    assert TOML, "the README shows no TOML block"
    vocabularies = [b for b in TOML if "types" in tomllib.loads(b.text)]
    for b in vocabularies:
        path = tmp_path / "vocabulary.toml"
        path.write_text(b.text, encoding="utf-8")
        Vocabulary.from_file(path)
    for b in TOML:
        if b in vocabularies:
            continue
        path = tmp_path / f"config_{b.line}.toml"
        path.write_text(b.text, encoding="utf-8")
        config = load_config(path)
        data = tomllib.loads(b.text)
        # Every key shown lands where the README puts it: nothing slips into a section above it.
        for section, values in data.items():
            if not isinstance(values, dict):
                assert section == "vocabulary", f"README line {b.line}: top-level key {section!r}"
                continue
            if section == "tables":  # [tables.NAME]: one TableConfig per name
                by_name = {t.name: t for t in config.tables}
                for name, table in values.items():
                    for key, value in table.items():
                        assert getattr(by_name[name], key) == value, f"README line {b.line}: [tables.{name}] {key}"
                continue
            target = {"columns": config.loader.columns, "loader": config.loader}.get(section)
            target = target if target is not None else getattr(config, section)
            for key, value in values.items():
                assert getattr(target, key) == value, f"README line {b.line}: [{section}] {key}"


def test_ci_runs_the_readme_test_command() -> None:
    """.ci/run calls the README's test command word for word."""
    setup = [b for b in SHELL if _is_setup(b.text)]
    tests = [b.text.strip() for b in setup if "pytest" in b.text]
    assert len(tests) == 1, "the README has one test command"
    assert tests[0] in (REPO / ".ci" / "run").read_text(encoding="utf-8")
