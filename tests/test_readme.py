"""The README's commands work as a user types them: read from the README itself, so the two cannot drift.

- The first ```sh block is the two commands, `make run` then `make check`; `.ci/run` runs them.
- Every other ```sh line runs here, in a temporary copy of the repository, from its root: `run`,
  `sweep` and `accuracy` at draft quality on a 10 mm strip, the rest as written; or it carries a
  `# benchmark: <expected time>` comment.
- Every ```toml block is a scene that resolves; every ```python block runs as written.
"""
from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

from conftest import REPO
from hygromorph.scene import resolve

README = REPO / "README.md"
BLOCK = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)
BENCHMARK = re.compile(r"benchmark:.*\d\s*(s|min|minutes|h|hours)\b")
THE_TWO_COMMANDS = ["make run", "make check"]
DRAFT = ["--quality", "draft", "--set", "geometry.length=0.01"]  # a short strip at draft quality
SOLVING = ("run", "sweep", "accuracy")
COPY_IGNORED = shutil.ignore_patterns(".git", ".venv", "results", "__pycache__", "*.egg-info", ".pytest_cache")


def blocks(language: str) -> list[str]:
    return [body for lang, body in BLOCK.findall(README.read_text()) if lang == language]


def shell_lines() -> list[tuple[str, str]]:
    """(command, comment) of every line of the README's ```sh blocks, in order."""
    lines = []
    for body in blocks("sh"):
        for line in body.splitlines():
            if line.strip():
                command, _, comment = line.partition("  #")
                lines.append((command.strip(), comment.strip()))
    return lines


def as_tested(command: str) -> list[str]:
    """The command as the test runs it: solving commands at draft quality on a short strip."""
    words = shlex.split(command)
    sub = next((w for w in words[1:] if not w.startswith("-")), "")
    if Path(words[0]).name == "hygromorph" and sub in SOLVING:
        if "--quality" in words:
            at = words.index("--quality")
            del words[at:at + 2]
        words += DRAFT
    return words


def test_the_first_block_is_the_two_commands_and_ci_runs_them_in_order():
    first = [command for command, _ in shell_lines()][:2]
    assert first == THE_TWO_COMMANDS
    ci = [line.strip() for line in (REPO / ".ci" / "run").read_text().splitlines()]
    assert [line for line in ci if line in THE_TWO_COMMANDS] == THE_TWO_COMMANDS


def test_every_readme_command_is_tested_or_marked_as_a_benchmark_with_its_time():
    for command, comment in shell_lines():
        if "benchmark" in comment:
            assert BENCHMARK.search(comment), f"give the expected time: {command}  # {comment}"
        elif command not in THE_TWO_COMMANDS:
            assert not command.startswith("make "), f"a make target that is neither tested nor a benchmark: {command}"
            assert "|" not in command and "&&" not in command and not command.startswith("$"), command


# Notes a clone of the repository does not have (the pattern built from parts, so that this file
# does not name them itself)
OUTSIDE = re.compile("|".join(re.escape(p) for p in ("../" + "shared", "MODEL" + ".md", "shared" + "/paper")))


def test_the_readme_stays_a_page_a_new_user_reads_in_minutes():
    lines = README.read_text().splitlines()
    assert len(lines) <= 330, f"README.md has {len(lines)} lines; move the depth into docs/"


def test_nothing_in_the_repository_points_at_notes_a_clone_does_not_have():
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    pointing = [name for name in tracked if (REPO / name).suffix not in (".png", ".gif", ".msh")
                and OUTSIDE.search((REPO / name).read_text(errors="replace"))]
    assert not pointing, f"these files point outside the repository: {pointing}"


@pytest.fixture(scope="module")
def user_copy(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A copy of the repository, with the set-up's .venv, where a user would type the commands."""
    root = tmp_path_factory.mktemp("readme") / "hygromorph"
    shutil.copytree(REPO, root, ignore=COPY_IGNORED)
    venv_bin = Path(sys.executable).parent  # the venv running the tests: the set-up's .venv
    (root / ".venv").symlink_to(venv_bin.parent)
    return root, {**os.environ, "PATH": str(venv_bin) + os.pathsep + os.environ.get("PATH", "")}


@pytest.mark.cost(120)
def test_every_readme_command_runs_from_the_repository_root(user_copy):
    root, env = user_copy
    ran = 0
    for command, comment in shell_lines():
        if command in THE_TWO_COMMANDS or "benchmark" in comment:
            continue
        words = as_tested(command)
        proc = subprocess.run(words, cwd=root, env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, f"`{shlex.join(words)}` exited {proc.returncode}:\n{proc.stderr[-2000:]}"
        ran += 1
    assert ran >= 3, "the README shows how to run, show and sweep scenes"


def test_every_readme_scene_block_is_a_valid_scene():
    scenes = blocks("toml")
    assert scenes, "the README shows how to write a scene"
    for text in scenes:
        resolve(tomllib.loads(text))


@pytest.mark.cost(40)
def test_the_readme_python_example_runs_as_written(user_copy):
    root, env = user_copy
    examples = blocks("python")
    assert examples, "the README has a worked example of the Python API"
    for code in examples:
        proc = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True,
                              timeout=900)
        assert proc.returncode == 0, f"the README's Python example failed:\n{code}\n{proc.stderr[-2000:]}"
