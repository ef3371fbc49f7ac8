"""Every ```python block of README.md and docs/*.md runs on its own, as a reader would paste it.

Each block runs in a fresh namespace (so it must import and define everything it uses), in a
temporary working folder and light-source cache. Procedural banks built without an explicit
``count`` or ``size`` get a tiny one (2 items of 32 px) so the suite stays fast; nothing else is
changed. A block that needs data the reader supplies (a Flare7K folder, a raw file, ...) says so
on its first line, ``# needs user data: <what>``; it is compiled, not run.

Also: the figure of examples/flare_gallery.py is still what that script draws.
"""

import functools
import importlib.util
import json
import re
import textwrap
from pathlib import Path

import pytest
import torch

from daynight_aug.flares import procedural

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
USER_DATA = "# needs user data:"
FENCE = re.compile(r"^(?P<indent>[ \t]*)```(?:python|py)[ \t]*\n(?P<code>.*?)^(?P=indent)```", re.S | re.M)


def python_blocks() -> list:
    """``pytest.param(code, id="page:line")`` for every python block, line of its first code line."""
    blocks = []
    for page in PAGES:
        text = page.read_text()
        for match in FENCE.finditer(text):
            line = text.count("\n", 0, match.start("code")) + 1
            code = textwrap.dedent(match.group("code"))
            blocks.append(pytest.param(code, id=f"{page.relative_to(ROOT).as_posix()}:{line}"))
    return blocks


BLOCKS = python_blocks()


@pytest.fixture
def reader(tmp_path, monkeypatch):
    """A reader's fresh session: own folder and cache, tiny default banks, torch's RNG restored."""
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    tiny = functools.partialmethod(procedural.ProceduralBank.__init__, count=2, size=32, progress=False)
    monkeypatch.setattr(procedural.ProceduralBank, "__init__", tiny)
    with torch.random.fork_rng(devices=[]):
        yield


@pytest.mark.parametrize("code", BLOCKS)
def test_python_block_runs_on_its_own(code, request, reader):
    name = request.node.callspec.id
    compiled = compile(code, name, "exec")
    if code.lstrip().startswith(USER_DATA):
        pytest.skip(code.lstrip().splitlines()[0].lstrip("# "))
    exec(compiled, {"__name__": "__docs__"})


def test_the_pages_have_python_blocks_and_the_quick_starts_are_among_them():
    ids = [block.id for block in BLOCKS]
    readme = [i for i in ids if i.startswith("README.md:")]
    assert len(readme) >= 5  # three quick starts and two "Use" blocks
    assert {page.split(":")[0] for page in ids} >= {"docs/pipeline.md", "docs/noise.md", "docs/rerender.md"}


def _flare_gallery():
    spec = importlib.util.spec_from_file_location("flare_gallery", ROOT / "examples" / "flare_gallery.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_flare_gallery_figure_records_what_its_seeds_still_draw(tmp_path, monkeypatch):
    """docs/images/bpg_examples.jpg is stale if its recorded draws no longer come from its seeds.

    The records are compared exactly: every sampled value is computed with the same bits on every
    CPU (``daynight_aug.sampling``; ``tests/test_cross_cpu.py``), so a difference means the
    sampling changed, not the machine. Regenerate with ``python examples/flare_gallery.py``.
    """
    monkeypatch.setenv("DAYNIGHT_AUG_CACHE", str(tmp_path))
    gallery = _flare_gallery()
    recorded = json.loads((ROOT / "docs" / "images" / "bpg_examples.json").read_text())
    assert recorded["bank"] == gallery.BANK
    bank = procedural.ProceduralBank(lazy=True, **gallery.BANK)  # draws need its length only
    draws = gallery.panel_draws(bank)
    assert [(p["colour"], p["seed"]) for p in recorded["panels"]] == [(c, s) for c, s, _ in draws]
    for (colour, seed, bpg), panel in zip(draws, recorded["panels"]):
        fresh = bpg.sample_params(1, torch.Generator().manual_seed(seed)).to_dict()
        stale = sorted(k for k, v in panel["params"].items() if fresh.get(k) != v)
        assert not stale, f"panel {colour}/{seed}: {stale} differ from the figure's; rerun examples/flare_gallery.py"
