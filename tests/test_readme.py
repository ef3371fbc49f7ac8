"""The README's quick-start snippets run as written (with a tiny light-source bank for speed)."""

import functools
import re
from pathlib import Path

import pytest

from daynight_aug.flares import procedural

README = Path(__file__).resolve().parents[1] / "README.md"


def quick_start_blocks():
    text = README.read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_readme_has_the_three_quick_starts():
    assert len(quick_start_blocks()) == 3


@pytest.mark.parametrize("index", range(3))
def test_quick_start_snippet_runs(index, tmp_path, monkeypatch):
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path))
    tiny = functools.partialmethod(procedural.ProceduralBank.__init__, count=2, size=32, progress=False)
    monkeypatch.setattr(procedural.ProceduralBank, "__init__", tiny)
    exec(compile(quick_start_blocks()[index], f"README quick start {index + 1}", "exec"), {"__name__": "readme"})
