"""``daynight-aug render --engine ray``: a local Ray instance of 2 CPUs renders a folder into the
same files as the local engine, byte for byte, resumes the same way, and reports bad images.

One Ray instance for the module (starting one takes seconds); the pipeline's light-source bank is
tiny (2 of 32 px) and cached in a folder the actors are told about.
"""

import io
import os
import sys

import pytest

import daynight_aug.integrations
from daynight_aug.cli import main
from daynight_aug.render import PARAMS_FILE, render_folder
from test_render import GOOD, SMALL_BANK, _private_cache, cache_dir, hashes, make_tree, pipeline  # noqa: F401 (fixtures)

ARGS = ["--seed", "3", "--preset", "paper", "--no-progress", *SMALL_BANK]  # as test_render.pipeline()


@pytest.fixture(scope="module")
def local_ray(cache_dir):
    """A local Ray instance with 2 CPUs, no dashboard and no usage reporting (no network)."""
    ray = pytest.importorskip("ray")
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    ray.init(
        num_cpus=2, include_dashboard=False, log_to_driver=False,
        runtime_env={"env_vars": {"DAYNIGHT_AUG_CACHE": str(cache_dir), "RAY_USAGE_STATS_ENABLED": "0"}},
    )
    yield ray
    ray.shutdown()


def without_records(tree: dict) -> dict:
    return {path: digest for path, digest in tree.items() if path != PARAMS_FILE}


def record_lines(out) -> list[bytes]:
    return (out / PARAMS_FILE).read_bytes().splitlines(keepends=True)


def test_ray_engine_writes_the_local_engines_files_byte_for_byte_and_resumes(local_ray, tmp_path, capsys):
    source = make_tree(tmp_path / "in")  # four images of four formats, and one corrupt file
    assert main(["render", str(source), str(tmp_path / "local"), *ARGS]) == 0
    assert main(["render", str(source), str(tmp_path / "ray"), "--engine", "ray", "--workers", "2", *ARGS]) == 0
    err = capsys.readouterr().err
    assert err.count("skipped bad.png: ValueError") == 2  # reported (and skipped) by both engines

    local, ray_run = hashes(tmp_path / "local"), hashes(tmp_path / "ray")
    assert set(without_records(local)) == set(GOOD) | {"pipeline.json"}
    assert without_records(ray_run) == without_records(local)  # the images and pipeline.json
    # the local engine (one process) appends in listing order, Ray in order of completion
    assert sorted(record_lines(tmp_path / "ray")) == record_lines(tmp_path / "local")

    # resume: only the image whose output went missing is rendered again, into the same bytes
    (tmp_path / "ray" / GOOD[1]).unlink()
    log = io.StringIO()
    summary = render_folder(source, tmp_path / "ray", pipeline(), engine="ray", progress=False, log=log)
    assert (summary.rendered, summary.skipped, [path for path, _ in summary.failed]) == (1, 3, ["bad.png"])
    assert "skipped bad.png" in log.getvalue()
    assert without_records(hashes(tmp_path / "ray")) == without_records(local)
    assert sorted(set(record_lines(tmp_path / "ray"))) == record_lines(tmp_path / "local")


def test_without_the_ray_extra_the_engine_names_it_and_writes_nothing(tmp_path, monkeypatch, capsys):
    source = make_tree(tmp_path / "in", corrupt=False)
    for name in ("ray", "ray.data"):
        monkeypatch.setitem(sys.modules, name, None)  # import ray -> ImportError, as if not installed
    monkeypatch.delitem(sys.modules, "daynight_aug.integrations.ray", raising=False)
    if "ray" in vars(daynight_aug.integrations):  # not getattr: that imports the submodule lazily
        monkeypatch.delattr(daynight_aug.integrations, "ray")
    assert main(["render", str(source), str(tmp_path / "out"), "--engine", "ray", *ARGS]) == 2
    err = capsys.readouterr().err
    assert "daynight_aug.integrations.ray needs Ray Data" in err and "pip install -e '.[ray]'" in err
    assert not (tmp_path / "out").exists()


def test_engine_and_address_are_checked(tmp_path):
    source = make_tree(tmp_path / "in", corrupt=False)
    with pytest.raises(ValueError, match="engine: expected 'local' or 'ray', got 'spark'"):
        render_folder(source, tmp_path / "out", pipeline(), engine="spark")
    with pytest.raises(ValueError, match="address: only used with engine='ray'"):
        render_folder(source, tmp_path / "out", pipeline(), address="auto")
    assert not (tmp_path / "out").exists()
