"""Checks of the set-up and CI plumbing: scripts/setup.sh, run.sh, test.sh, .ci/run, Dockerfile.

Fast, no network, no docker: these only read the files (and run ``bash -n``).
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHELL_SCRIPTS = ["run.sh", "test.sh", "scripts/setup.sh", ".ci/run"]


def _read(rel: str) -> str:
    return (ROOT / rel).read_text(encoding="utf-8")


def _code_lines(text: str) -> list[str]:
    """Shell lines without comments and blank lines."""
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            out.append(line)
    return out


def _dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, backslash-continued lines joined, comments dropped."""
    instructions: list[tuple[str, str]] = []
    current = ""
    for raw in _read("Dockerfile").splitlines():
        line = raw.strip()
        if not current and (not line or line.startswith("#")):
            continue
        if current and line.startswith("#"):  # comment inside a continued instruction
            continue
        if line.endswith("\\"):
            current += line[:-1] + " "
            continue
        current += line
        if current.strip():
            keyword, _, args = current.strip().partition(" ")
            instructions.append((keyword.upper(), args.strip()))
        current = ""
    if current.strip():
        keyword, _, args = current.strip().partition(" ")
        instructions.append((keyword.upper(), args.strip()))
    return instructions


def _dockerfile_apt_packages() -> set[str]:
    packages: set[str] = set()
    found = False
    for keyword, args in _dockerfile_instructions():
        if keyword != "RUN":
            continue
        # split the shell command into simple commands on && ; ||
        for command in re.split(r"&&|\|\||;|\|", args):
            words = shlex.split(command)
            for i in range(len(words) - 1):
                if words[i] in ("apt-get", "apt") and words[i + 1] == "install":
                    found = True
                    packages.update(w for w in words[i + 2 :] if not w.startswith("-"))
                    break
    assert found, "the Dockerfile has no RUN ... apt-get install ... line"
    return packages


def _apt_list_packages() -> set[str]:
    packages = set()
    for line in _read("scripts/apt-packages.txt").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            packages.add(line)
    return packages


def test_dockerfile_apt_packages_match_apt_packages_txt():
    in_docker = _dockerfile_apt_packages()
    in_list = _apt_list_packages()
    assert in_list, "scripts/apt-packages.txt lists no packages"
    only_docker = sorted(in_docker - in_list)
    only_list = sorted(in_list - in_docker)
    assert not only_docker and not only_list, (
        "Dockerfile apt-get install and scripts/apt-packages.txt differ: "
        f"only in Dockerfile: {only_docker}; only in scripts/apt-packages.txt: {only_list}"
    )


def test_setup_sh_reads_the_apt_package_list():
    setup = _read("scripts/setup.sh")
    assert "apt-packages.txt" in setup
    assert "dpkg-query" in setup


def test_dockerfile_installs_the_project_like_setup_sh():
    instructions = _dockerfile_instructions()
    runs = [args for keyword, args in instructions if keyword == "RUN"]
    setup = _read("scripts/setup.sh")
    runs_setup_sh = any(re.search(r"(^|[\s/])scripts/setup\.sh\b", r) for r in runs)
    both_editable = any("pip install -e ." in r for r in runs) and re.search(
        r"pip install (--quiet )?-e", setup
    )
    assert runs_setup_sh or both_editable, (
        "the Dockerfile must install the project the same way as scripts/setup.sh "
        "(RUN scripts/setup.sh, or pip install -e . in both)"
    )
    assert "pip install" in setup and "-e" in setup and ".venv" in setup

    if runs_setup_sh:
        # setup.sh makes .venv in the working dir: it must run as the final user, from WORKDIR
        keywords = [k for k, _ in instructions]
        setup_at = next(
            i for i, (k, a) in enumerate(instructions) if k == "RUN" and "scripts/setup.sh" in a
        )
        assert "USER" in keywords[:setup_at], "RUN scripts/setup.sh should run as the app user"
        assert "WORKDIR" in keywords[:setup_at]
        assert "COPY" in keywords[:setup_at]


def test_dockerfile_runs_as_non_root_user():
    users = [args.split()[0] for keyword, args in _dockerfile_instructions() if keyword == "USER"]
    assert users, "the Dockerfile has no USER instruction (it would run as root)"
    final = users[-1].split(":")[0]
    assert final not in ("root", "0"), f"the final USER is {final!r}"


def test_dockerfile_cmd_binds_all_interfaces_on_8080():
    cmds = [args for keyword, args in _dockerfile_instructions() if keyword == "CMD"]
    assert cmds, "the Dockerfile has no CMD"
    cmd = cmds[-1]
    try:
        argv = json.loads(cmd)
    except json.JSONDecodeError:
        argv = shlex.split(cmd)
    assert "0.0.0.0" in argv, f"CMD does not bind 0.0.0.0: {argv}"
    assert "8080" in argv, f"CMD does not use port 8080: {argv}"
    exposes = " ".join(args for keyword, args in _dockerfile_instructions() if keyword == "EXPOSE")
    assert "8080" in exposes.split(), "the Dockerfile does not EXPOSE 8080"


def test_dockerignore_excludes_local_state():
    ignored = set(_code_lines(_read(".dockerignore")))
    for entry in (".venv", ".git"):
        assert entry in ignored, f".dockerignore should exclude {entry}"


def test_readme_first_code_block_is_run_then_test():
    readme = ROOT / "README.md"
    if not readme.exists():
        pytest.skip("README.md not written yet")
    match = re.search(r"^```[^\n]*\n(.*?)^```", readme.read_text(encoding="utf-8"), re.M | re.S)
    assert match, "README.md has no fenced code block"
    commands = [line.split("#", 1)[0].strip() for line in match.group(1).splitlines()]
    commands = [c for c in commands if c]
    assert commands == ["./run.sh", "./test.sh"], (
        f"README's first code block should hold exactly ./run.sh then ./test.sh, got {commands}"
    )


def test_ci_runs_the_readme_test_command():
    assert "./test.sh" in " ".join(_code_lines(_read(".ci/run")))
    test_sh = " ".join(_code_lines(_read("test.sh")))
    assert "scripts/setup.sh" in test_sh
    assert "-m pytest" in test_sh
    run_sh = " ".join(_code_lines(_read("run.sh")))
    assert "scripts/setup.sh" in run_sh


@pytest.mark.parametrize("script", SHELL_SCRIPTS)
def test_shell_script_is_executable(script):
    path = ROOT / script
    assert path.exists(), f"{script} is missing"
    assert path.stat().st_mode & 0o111, f"{script} is not executable (chmod +x {script})"


@pytest.mark.parametrize("script", SHELL_SCRIPTS)
def test_shell_script_syntax(script):
    bash = shutil.which("bash")
    if bash is None:
        pytest.skip("bash not available")
    result = subprocess.run([bash, "-n", str(ROOT / script)], capture_output=True, text=True)
    assert result.returncode == 0, f"bash -n {script} failed:\n{result.stderr}"
