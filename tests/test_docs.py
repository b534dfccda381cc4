"""The docs check: every command in README.md and docs/*.md is run here or names what runs it.

Every fenced block names its language; every command block (`bash`, `sh`, `shell`,
`console`) and every `python` block follows a marker, `<!-- check: ITEM; ITEM -->`, where
an ITEM is

- `run`: this module runs the block in a scratch copy of the repository (a `bash` block as
  one script that must exit 0; in a `console` block each `$ ` command, whose shown output
  must appear in what it prints);
- `tests/PATH.py::NAME`: the test function that runs what the block shows;
- `ci make TARGET`: a Makefile target that `.ci/run` runs;
- `same as PATH`: the block is that file, verbatim.

Whatever the marker, the commands must name existing make targets, console scripts,
experiments and configs, and a Hydra app's overrides must compose. Links must resolve, the
README must stay small, and nothing may point outside the repository. docs/development.md
describes it for readers.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import shlex
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_LIMIT = 10_240
COMMAND_LANGUAGES = {"bash", "sh", "shell", "console"}
MARKED_LANGUAGES = COMMAND_LANGUAGES | {"python"}
RUN_TIMEOUT = 120  # seconds per command of a `run` block
FENCE = re.compile(r"^(\s*)```(.*)$")
MARKER = re.compile(r"^<!--\s*check:\s*(.*?)\s*-->$")
TEST_ITEM = re.compile(r"^(tests/[\w/]+\.py)::(\w+)$")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
OUTSIDE = ("../shared", "shared/SPEC", "/work/")


@dataclass(frozen=True)
class Block:
    """One fenced code block of a doc: where it starts, its language, text and checks."""

    path: Path
    line: int  # 1-based line of the opening fence
    language: str
    text: str
    checks: tuple[str, ...]

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown file, each with the checks of the marker above it."""
    lines = path.read_text().splitlines()
    found, i = [], 0
    while i < len(lines):
        opening = FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        language = opening.group(2).strip()
        start, body = i, []
        i += 1
        while i < len(lines) and not FENCE.match(lines[i]):
            body.append(lines[i][len(opening.group(1)) :])
            i += 1
        before = next((line.strip() for line in reversed(lines[:start]) if line.strip()), "")
        marker = MARKER.match(before)
        checks = tuple(c.strip() for c in marker.group(1).split(";")) if marker else ()
        found.append(Block(path, start + 1, language, "\n".join(body) + "\n", checks))
        i += 1
    return found


ALL_BLOCKS = [block for path in DOCS for block in blocks(path)]
COMMAND_BLOCKS = [b for b in ALL_BLOCKS if b.language in COMMAND_LANGUAGES]
RUN_BLOCKS = [b for b in ALL_BLOCKS if "run" in b.checks]


def commands(block: Block) -> list[str]:
    """The commands of a command block: `$ ` lines of a console block, else every line that
    is not a comment; continuation lines (a trailing backslash) joined."""
    raw = block.text.splitlines()
    if block.language == "console":
        raw = [line[2:] for line in raw if line.startswith("$ ")]
    joined: list[str] = []
    for line in raw:
        if joined and joined[-1].endswith("\\"):
            joined[-1] = joined[-1][:-1] + " " + line.strip()
        elif line.strip() and not line.lstrip().startswith("#"):
            joined.append(line.strip())
    return joined


def words(command: str) -> list[str]:
    """A command's words, its leading `VAR=value` assignments and trailing comment dropped."""
    parts = shlex.split(command, comments=True)
    while parts and re.match(r"^\w+=", parts[0]):
        parts.pop(0)
    return parts


def scripts() -> dict[str, str]:
    """Console script name -> its module, from pyproject.toml."""
    text = (ROOT / "pyproject.toml").read_text()
    section = text[text.index("[project.scripts]") :].split("\n[", 1)[0]
    return dict(re.findall(r'^([\w-]+) = "([\w.]+):\w+"', section, flags=re.MULTILINE))


def app_module(program: str) -> str | None:
    """The module behind `.venv/bin/jaxcur-x`, `jaxcur-x` or `experiments/x.py`, if any."""
    name = Path(program).name
    if name in scripts():
        return scripts()[name]
    if program.startswith("experiments/") and program.endswith(".py"):
        runner = (ROOT / program).read_text()
        found = re.search(r"from (jaxcur\.apps\.\w+) import main", runner)
        return found.group(1) if found else None
    return None


def make_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text()
    return set(re.findall(r"^([\w-]+):", text, flags=re.MULTILINE))


def ci_make_steps() -> set[str]:
    text = (ROOT / ".ci" / "run").read_text()
    return set(re.findall(r"^\s*make ([\w-]+)\s*$", text, flags=re.MULTILINE))


def test_readme_is_at_most_10_kib() -> None:
    size = len((ROOT / "README.md").read_bytes())
    assert size <= README_LIMIT, f"README.md: {size} bytes, at most {README_LIMIT}: move to docs/"


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_nothing_points_outside_the_repository(path: Path) -> None:
    for number, line in enumerate(path.read_text().splitlines(), 1):
        for outside in OUTSIDE:
            assert outside not in line, f"{path.relative_to(ROOT)}:{number} points at {outside}"


def test_every_block_names_its_language_and_every_command_block_its_check() -> None:
    problems = []
    for block in ALL_BLOCKS:
        if not block.language:
            problems.append(f"{block.where}: a fenced block without a language")
        elif block.language in MARKED_LANGUAGES and not block.checks:
            problems.append(
                f"{block.where}: a {block.language} block without a marker "
                "<!-- check: run | tests/FILE.py::TEST | ci make TARGET | same as PATH -->"
            )
    assert not problems, "\n".join(problems)


def test_every_check_is_known_and_names_what_exists() -> None:
    targets, ci = make_targets(), ci_make_steps()
    problems = []
    for block in ALL_BLOCKS:
        for check in block.checks:
            test = TEST_ITEM.match(check)
            if check == "run":
                if block.language not in {"bash", "sh", "shell", "console"}:
                    problems.append(f"{block.where}: `run` on a {block.language} block")
            elif test:
                file = ROOT / test.group(1)
                defined = file.exists() and re.search(
                    rf"^def {test.group(2)}\(", file.read_text(), flags=re.MULTILINE
                )
                if not defined:
                    problems.append(f"{block.where}: no test {check}")
            elif check.startswith("ci make "):
                target = check.removeprefix("ci make ")
                if target not in targets:
                    problems.append(f"{block.where}: no Makefile target {target!r}")
                elif target not in ci:
                    problems.append(f"{block.where}: .ci/run does not run `make {target}`")
            elif check.startswith("same as "):
                file = ROOT / check.removeprefix("same as ")
                if not file.exists():
                    problems.append(f"{block.where}: no file {file.relative_to(ROOT)}")
                elif file.read_text() != block.text:
                    problems.append(f"{block.where}: the block differs from {check[8:]}")
            else:
                problems.append(f"{block.where}: unknown check {check!r}")
    assert not problems, "\n".join(problems)


def test_commands_name_existing_targets_scripts_experiments_and_configs() -> None:
    targets, known = make_targets(), scripts()
    configs = ROOT / "jaxcur" / "configs"
    problems = []
    for block in COMMAND_BLOCKS:
        for command in commands(block):
            parts = words(command)
            if not parts:
                continue
            program = parts[0]
            if program == "make" and len(parts) > 1 and parts[1] not in targets:
                problems.append(f"{block.where}: no Makefile target {parts[1]!r}")
            if program.startswith(".venv/bin/"):
                name = program.removeprefix(".venv/bin/")
                if name not in known and name not in {"python", "pip"}:
                    problems.append(f"{block.where}: no console script {name!r}")
            for word in parts:
                if word.startswith("experiments/") and not (ROOT / word).exists():
                    problems.append(f"{block.where}: no file {word}")
            if "--config-name" in parts:
                name = parts[parts.index("--config-name") + 1]
                if not (configs / f"{name}.yaml").exists():
                    problems.append(f"{block.where}: no config jaxcur/configs/{name}.yaml")
    assert not problems, "\n".join(problems)


def hydra_config_name(module: str) -> str | None:
    """The default config of a Hydra app module (None for an argparse one)."""
    spec = importlib.util.find_spec(module)
    source = Path(spec.origin).read_text() if spec and spec.origin else ""
    found = re.search(r"@hydra\.main\([^)]*config_name=\"(\w+)\"", source)
    return found.group(1) if found else None


def first_of_each_sweep(overrides: list[str]) -> list[str]:
    """Hydra's own parse of the overrides, each sweep (`a=1,2`) replaced by its first value."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(overrides)
    return [
        f"{o.get_key_element()}={next(o.sweep_string_iterator())}"
        if o.is_sweep_override()
        else o.input_line
        for o in parsed
    ]


def hydra_commands() -> list[tuple[str, str, str, list[str]]]:
    """(where, module, config name, overrides) of every Hydra app command in the docs."""
    found = []
    for block in COMMAND_BLOCKS:
        for command in commands(block):
            parts = words(command)
            module = app_module(parts[0]) if parts else None
            config = hydra_config_name(module) if module else None
            if not config:
                continue
            overrides, rest = [], iter(parts[1:])
            for word in rest:
                if word == "--config-name":
                    config = next(rest)
                elif not word.startswith("-"):
                    overrides.append(word)
            found.append((block.where, module, config, overrides))
    return found


def test_hydra_commands_compose() -> None:
    from hydra import compose, initialize_config_module

    problems = []
    for where, module, config, overrides in hydra_commands():
        importlib.import_module(module)  # registers its schema with Hydra's ConfigStore
        try:
            with initialize_config_module("jaxcur.configs", version_base=None):
                compose(config, first_of_each_sweep(overrides), return_hydra_config=True)
        except Exception as error:  # any failure to compose is the finding
            problems.append(f"{where}: {config} {' '.join(overrides)}: {error}")
    assert not problems, "\n".join(problems)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.MULTILINE | re.DOTALL)
    counts: dict[str, int] = {}
    found = set()
    for heading in re.findall(r"^#{1,6} (.+)$", text, flags=re.MULTILINE):
        base = slug(heading)
        found.add(f"{base}-{counts[base]}" if base in counts else base)
        counts[base] = counts.get(base, 0) + 1
    return found


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path: Path) -> None:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.MULTILINE | re.DOTALL)
    text = re.sub(r"`[^`\n]*`", "", text)
    problems = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        linked = (path.parent / file).resolve() if file else path
        if not linked.exists():
            problems.append(f"{target}: no such file")
        elif anchor and linked.suffix == ".md" and anchor not in anchors(linked):
            problems.append(f"{target}: no heading #{anchor} in {linked.relative_to(ROOT)}")
    assert not problems, f"{path.relative_to(ROOT)}:\n" + "\n".join(problems)


@pytest.fixture
def scratch(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """A copy of the repository to run commands in: its entries linked, `results/` empty."""
    repo = tmp_path / "repo"
    repo.mkdir()
    for entry in ROOT.iterdir():
        if entry.name not in {"results", ".git", ".pytest_cache", ".mypy_cache"}:
            (repo / entry.name).symlink_to(entry)
    (repo / "results").mkdir()
    (tmp_path / "tmp").mkdir()
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env |= {"TMPDIR": str(tmp_path / "tmp"), "MUJOCO_GL": env.get("MUJOCO_GL", "egl")}
    return repo, env


def expected_output(block: Block) -> list[tuple[str, list[str]]]:
    """(command, the output lines shown under it) for each `$ ` line of a console block."""
    pairs: list[tuple[str, list[str]]] = []
    for line in block.text.splitlines():
        if line.startswith("$ "):
            pairs.append((line[2:], []))
        elif pairs and line.strip() and line.strip() != "...":
            pairs[-1][1].append(re.sub(r"^\[\.\.\.\]\s*", "", line.strip()))
    return pairs


@pytest.mark.slow  # real processes in a scratch copy: ~1 min; CI runs it (make test-slow)
@pytest.mark.parametrize("block", RUN_BLOCKS, ids=lambda b: b.where)
def test_run_block(block: Block, scratch: tuple[Path, dict[str, str]]) -> None:
    repo, env = scratch
    if block.language == "console":
        for command, shown in expected_output(block):
            done = subprocess.run(
                ["bash", "-c", command],
                cwd=repo,
                env=env,
                capture_output=True,
                text=True,
                timeout=RUN_TIMEOUT,
            )
            printed = done.stdout + done.stderr
            for line in shown:
                assert line in printed, f"{block.where}: `{command}` did not print\n{line}\n"
        return
    script = "set -euo pipefail\n" + block.text
    done = subprocess.run(
        ["bash", "-c", script],
        cwd=repo,
        env=env,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT * len(commands(block)),
    )
    output = done.stdout[-2000:] + done.stderr[-4000:]
    assert done.returncode == 0, f"{block.where} failed:\n{output}"


def test_the_docs_check_finds_blocks_markers_and_commands(tmp_path: Path) -> None:
    doc = tmp_path / "doc.md"
    doc.write_text(
        "text\n\n<!-- check: run; ci make test -->\n```bash\nA=1 make run  # note\n"
        "make \\\n  test\n```\n\n```console\n$ echo hi\nhi\n```\n"
    )
    first, second = blocks(doc)
    assert (first.line, first.language, first.checks) == (4, "bash", ("run", "ci make test"))
    assert commands(first) == ["A=1 make run  # note", "make  test"]
    assert words(commands(first)[0]) == ["make", "run"]
    assert second.checks == () and commands(second) == ["echo hi"]
    assert expected_output(second) == [("echo hi", ["hi"])]
    assert first_of_each_sweep(["a=1,2", "b=3", "hydra/launcher=joblib"]) == [
        "a=1",
        "b=3",
        "hydra/launcher=joblib",
    ]
    assert slug("Perception, calibration and attention: measured") == (
        "perception-calibration-and-attention-measured"
    )
    assert slug("The paper's other figures") == "the-papers-other-figures"
    assert scripts()["jaxcur-fig5"] == "jaxcur.apps.fig5"
