"""The package's layout rules (DESIGN.md, "Layers"), checked on its source: no module uses another
module's private names, kernels depend only on numpy, numba and the shared constants, and no
source file grows past 600 lines."""

import ast
from pathlib import Path

import daynight_aug

PACKAGE = Path(daynight_aug.__file__).parent
SOURCES = sorted(p for p in PACKAGE.rglob("*.py"))
MAX_LINES = 600


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _resolve(module: str, level: int, path: Path) -> str:
    """The absolute name of ``from <level dots><module> import`` inside ``path``."""
    if level == 0:
        return module
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    base = package[: len(package) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _violations(path: Path) -> list[str]:
    """``from x import _y`` and ``alias._y`` where ``x`` / ``alias`` is another module of the package."""
    tree = ast.parse(path.read_text())
    here = _module_name(path)
    aliases = {}  # local name -> package module it refers to
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            source = _resolve(node.module or "", node.level, path)
            if not source.startswith("daynight_aug"):
                continue
            for alias in node.names:
                target = f"{source}.{alias.name}"
                if _private(alias.name) and source != here:
                    found.append(f"{here}: from {source} import {alias.name}")
                aliases[alias.asname or alias.name] = target
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("daynight_aug"):
                    aliases[alias.asname or alias.name.split(".")[0]] = alias.name
    modules = {str(p.relative_to(PACKAGE.parent).with_suffix("")).replace("/", ".").removesuffix(".__init__") for p in SOURCES}
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and _private(node.attr):
            target = aliases.get(node.value.id)
            if target in modules and target != here:
                found.append(f"{here}: {node.value.id}.{node.attr} ({target})")
    return found


def test_no_module_uses_another_modules_private_names():
    found = [v for path in SOURCES for v in _violations(path)]
    assert not found, "\n".join(found)


def test_the_checker_sees_a_private_import_and_a_private_attribute(tmp_path):
    """The rule above can fail: a module written like the old ImagingNoise is caught."""
    fake = PACKAGE / "transforms" / "imaging_noise.py"
    source = "from ..functional import isp as gamma_isp\nfrom ..render import _build\nx = gamma_isp._rgb_to_dark_raw\n"
    probe = tmp_path / "probe.py"
    probe.write_text(source)
    tree_path = fake.with_name("_probe_for_test.py")
    tree_path.write_text(source)
    try:
        found = _violations(tree_path)
    finally:
        tree_path.unlink()
    assert any("import _build" in v for v in found) and any("gamma_isp._rgb_to_dark_raw" in v for v in found)


def test_kernels_import_only_numpy_numba_and_the_shared_constants():
    # llvmlite is numba's own LLVM binding (installed with it): intrinsics build their IR with it
    allowed = {"numpy", "numba", "llvmlite", "math", "__future__", "daynight_aug.constants", "daynight_aug.functional.kernels"}
    for path in sorted((PACKAGE / "functional" / "kernels").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = [_resolve(node.module or "", node.level, path)]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                assert any(name == a or name.startswith(a + ".") for a in allowed), f"{path.name} imports {name}"


def test_no_source_file_is_over_600_lines():
    long = {p.relative_to(PACKAGE).as_posix(): n for p in SOURCES if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long
