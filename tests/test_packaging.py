"""What a user installs: the sdist and wheel contents, their metadata, the extras, ``python -m``.

The sdist is built from a copy of the project with setuptools' own PEP 517 hooks (no network, no
build isolation), and the wheel is built from the unpacked sdist, as ``pip`` would build it.
"""

import ast
import email
import importlib.metadata
import runpy
import shutil
import subprocess
import sys
import tarfile
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import daynight_aug

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())

# Everything the build reads; the rest of a checkout (.git, virtual environments, outputs) is not
# copied, so the build stays fast and never writes into the checkout.
PROJECT_FILES = ["pyproject.toml", "MANIFEST.in", "README.md", "LICENSE", "CHANGELOG.md",
                 "src", "tests", "docs", "examples", "benchmarks"]
BUILD_JUNK = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", ".hypothesis", ".pytest_cache")


def _build(hook: str, source: Path, out: Path) -> Path:
    """Run ``setuptools.build_meta.<hook>(out)`` in ``source``; return the file it wrote."""
    code = f"import sys; from setuptools import build_meta; print(build_meta.{hook}(sys.argv[1]))"
    done = subprocess.run([sys.executable, "-c", code, str(out)], cwd=source, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    return out / done.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def dists(tmp_path_factory):
    """``(sdist member names, wheel member names, wheel METADATA)``; sdist paths lose their top folder."""
    tmp = tmp_path_factory.mktemp("packaging")
    source = tmp / "checkout"
    source.mkdir()
    for name in PROJECT_FILES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name, ignore=BUILD_JUNK)
        else:
            shutil.copy2(ROOT / name, source / name)
    sdist = _build("build_sdist", source, tmp / "dist")
    with tarfile.open(sdist) as tar:
        safe = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}  # Python >= 3.11.4
        tar.extractall(tmp / "unpacked", **safe)
        sdist_names = {name.split("/", 1)[1] for name in tar.getnames() if "/" in name}
    (unpacked,) = (tmp / "unpacked").iterdir()
    wheel = _build("build_wheel", unpacked, tmp / "dist")
    with zipfile.ZipFile(wheel) as archive:
        wheel_names = set(archive.namelist())
        (metadata,) = [n for n in wheel_names if n.endswith(".dist-info/METADATA")]
        message = email.message_from_bytes(archive.read(metadata))
    return sdist_names, wheel_names, message


def _relative_files(folder: str, pattern: str = "*") -> set[str]:
    return {p.relative_to(ROOT).as_posix() for p in (ROOT / folder).rglob(pattern)
            if p.is_file() and "__pycache__" not in p.parts and ".hypothesis" not in p.parts}


def test_sdist_holds_the_tests_docs_examples_and_changelog(dists):
    sdist_names, _, _ = dists
    for name in ["tests/conftest.py", "tests/synthetic.py", "CHANGELOG.md", "LICENSE", "README.md",
                 "src/daynight_aug/py.typed", "src/daynight_aug/__main__.py"]:
        assert name in sdist_names
    for folder in ["tests", "docs", "examples", "benchmarks"]:
        missing = _relative_files(folder) - sdist_names
        assert _relative_files(folder) and not missing, f"{folder}/ files not in the sdist: {sorted(missing)}"
    assert not [n for n in sdist_names if "__pycache__" in n or n.endswith(".pyc")]


def test_wheel_holds_py_typed_main_and_the_camera_data(dists):
    _, wheel_names, _ = dists
    cameras = {f"daynight_aug/{p.split('src/daynight_aug/', 1)[1]}"
               for p in _relative_files("src/daynight_aug/cameras/data", "*.json")}
    assert cameras and cameras <= wheel_names
    assert {"daynight_aug/py.typed", "daynight_aug/__main__.py"} <= wheel_names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in wheel_names)
    assert not [n for n in wheel_names if n.startswith("tests/")]


def test_wheel_metadata_license_urls_python_versions_and_extras(dists):
    _, _, metadata = dists
    assert metadata["Version"] == daynight_aug.__version__
    assert metadata["License-Expression"] == "MIT"
    assert metadata.get_all("License-File") == ["LICENSE"]
    assert {url.split(",")[0] for url in metadata.get_all("Project-URL")} >= {"Source", "Documentation"}
    classifiers = metadata.get_all("Classifier")
    for version in ["3.11", "3.12", "3.13"]:
        assert f"Programming Language :: Python :: {version}" in classifiers
    assert not [c for c in classifiers if c.startswith("License ::")]  # the SPDX expression says it
    assert {"albumentations", "torchvision", "all", "dev"} <= set(metadata.get_all("Provides-Extra"))


def _requirements() -> list[Requirement]:
    project = PYPROJECT["project"]
    extras = project["optional-dependencies"].values()
    return [Requirement(text) for text in project["dependencies"] + [t for extra in extras for t in extra]]


def test_torch_and_the_integrations_have_lower_bounds_only():
    bounded = {"torch", "torchvision", "albumentations"}
    seen = set()
    for requirement in _requirements():
        if requirement.name in bounded:
            seen.add(requirement.name)
            operators = {spec.operator for spec in requirement.specifier}
            assert operators == {">="}, f"{requirement}: expected a lower bound only"
    assert seen == bounded




def _expanded(names: list[str]) -> set[str]:
    """Distribution names that installing the project with these extras asks for (directly)."""
    project = PYPROJECT["project"]
    wanted, done = set(), set()
    todo = [Requirement(text) for text in project["dependencies"]]
    if names:
        todo.append(Requirement(f"{project['name']}[{','.join(names)}]"))
    while todo:
        requirement = todo.pop()
        if canonicalize_name(requirement.name) != canonicalize_name(project["name"]):
            wanted.add(canonicalize_name(requirement.name))
            continue
        for extra in sorted(requirement.extras - done):
            done.add(extra)
            todo += [Requirement(text) for text in project["optional-dependencies"][extra]]
    return wanted


def test_each_integration_extra_installs_its_library_and_all_and_dev_install_every_one():
    assert "albumentations" in _expanded(["albumentations"]) - _expanded([])
    assert "torchvision" in _expanded(["torchvision"]) - _expanded([])
    integrations = _expanded(["albumentations", "torchvision"])
    assert integrations <= _expanded(["all"]) <= _expanded(["dev"])


def _modules_the_tests_import() -> set[str]:
    # the tests' own modules and the examples' (tests/test_train_depth.py imports
    # examples/train_depth/data.py as ``data``)
    local = {p.stem for p in (ROOT / "tests").glob("*.py")} | {p.stem for p in (ROOT / "examples").rglob("*.py")}
    local.add("daynight_aug")
    modules = set()
    for path in (ROOT / "tests").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                modules |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                modules.add(node.module)
            elif (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "importorskip"
                  and node.args and isinstance(node.args[0], ast.Constant)):
                modules.add(node.args[0].value)
    tops = {name.split(".")[0] for name in modules}
    return {m for m in tops if m not in local and m not in sys.stdlib_module_names}


def test_dev_extra_installs_every_module_the_tests_import():
    providers = importlib.metadata.packages_distributions()
    wanted = _expanded(["dev"])
    for module in sorted(_modules_the_tests_import()):
        distributions = {canonicalize_name(d) for d in providers.get(module, [])}
        assert distributions & wanted, (
            f"the tests import {module!r} (from {sorted(distributions) or 'no installed distribution'}),"
            f" which pyproject's [dev] extra does not install"
        )


def test_python_m_daynight_aug_runs_the_cli(monkeypatch, capsys):
    # runpy.run_module is what ``python -m`` calls; in-process, it skips a second torch import.
    monkeypatch.setattr(sys, "argv", ["daynight_aug", "--version"])
    with pytest.raises(SystemExit) as done:
        runpy.run_module("daynight_aug", run_name="__main__", alter_sys=True)
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"daynight-aug {daynight_aug.__version__}"
