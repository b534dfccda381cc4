"""The public API (jaxcur/__init__.py, docs/api.md): its example runs as written."""

from __future__ import annotations

import contextlib
import io
import re

from tests.entry import ROOT

MARKER = "<!-- check: tests/test_api.py::test_the_api_example_runs -->"


def api_example() -> str:
    text = (ROOT / "docs" / "api.md").read_text()
    found = re.search(re.escape(MARKER) + r"\n```python\n(.*?)\n```", text, re.DOTALL)
    assert found, "docs/api.md has no python block after the test's marker"
    return found.group(1)


def test_the_api_example_runs() -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(api_example(), "docs/api.md", "exec"), {})
    lines = out.getvalue().splitlines()
    assert re.fullmatch(r"curiosity: final distance \d+\.\d{3} over 8 seeds", lines[0])
    assert re.fullmatch(r"random: final distance \d+\.\d{3} over 8 seeds", lines[1])
    assert lines[2] == "agent.gamma=1.0 is not allowed: expected a number in [0, 1)"
    assert lines[3] == "('random', 'optimistic', 'curiosity')"
