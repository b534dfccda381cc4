"""One real process per console script: it is installed, starts, and answers `--help`;
and a refused config is exit 2 from the process, before any work. Everything else about
the entry points is tested in-process (tests/entry.py)."""

from __future__ import annotations

import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from tests.entry import ROOT

SCRIPTS = {  # the installed console scripts of the jaxcur distribution: name -> module:main
    entry.name: entry.value for entry in metadata.distribution("jaxcur").entry_points
}
BIN = Path(sys.executable).parent


def start(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BIN / script), *args], capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def test_the_console_scripts_are_installed() -> None:
    assert len(SCRIPTS) == 11 and all(name.startswith("jaxcur-") for name in SCRIPTS)


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_every_console_script_starts_and_answers_help(script: str) -> None:
    done = start(script, "--help")
    assert done.returncode == 0, done.stderr
    name = SCRIPTS[script].split(":")[0].rsplit(".", 1)[1]
    assert f"{name} is powered by Hydra" in done.stdout or f"usage: {script}" in done.stdout


def test_a_refused_config_is_exit_2_from_the_process(tmp_path: Path) -> None:
    done = start("jaxcur-fig5", "seeds=-1", f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 2
    assert "seeds=-1 is not allowed: expected an integer >= 1" in done.stderr
    assert not (tmp_path / "run" / "RUN.json").exists()
