"""docs/architecture.md against the code: every module has a row, and every name a row gives as
its module's noun is there, so that moving or renaming code cannot leave the map of it behind."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARCHITECTURE = ROOT / "docs" / "architecture.md"
PACKAGES = ("sma_env", "sma_model", "trackers")


def module_rows(package: str) -> list[tuple[list[str], list[str]]]:
    """The rows of ``package``'s "module by module" table: the modules each names (``features``
    for the package ``features/``) and the backticked names of its "one noun" column."""
    text = ARCHITECTURE.read_text(encoding="utf-8")
    heading = f"## {package}, module by module\n"
    assert heading in text, f"docs/architecture.md has no section {heading.strip()!r}"
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if len(cells) < 3 or cells[0] in ("module", "---"):
            continue
        modules = [name.removesuffix(".py").removesuffix("/") for name in re.findall(r"`([\w/]+(?:\.py)?)`", cells[0])]
        nouns = re.findall(r"`(\w+)`", cells[1])
        rows.append((modules, nouns))
    return rows


def package_modules(package: str) -> set[str]:
    """The package's modules, and its subpackages by their folder's name."""
    folder = ROOT / package
    files = {path.stem for path in folder.glob("*.py") if path.name != "__init__.py"}
    return files | {path.parent.name for path in folder.glob("*/__init__.py")}


@pytest.mark.parametrize("package", PACKAGES)
def test_every_module_has_a_row(package):
    described = {module for modules, _ in module_rows(package) for module in modules}
    assert package_modules(package) - described == set(), "modules docs/architecture.md does not describe"
    assert described - package_modules(package) == set(), "rows of docs/architecture.md for no module"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_noun_is_in_its_module(package):
    for modules, nouns in module_rows(package):
        namespaces = [vars(importlib.import_module(f"{package}.{module}")) for module in modules]
        missing = [noun for noun in nouns if not any(noun in namespace for namespace in namespaces)]
        assert not missing, f"docs/architecture.md names {missing} in {package}'s row for {modules}"


@pytest.mark.parametrize("package, above", [("sma_env", ("sma_model", "trackers")), ("sma_model", ("trackers",))])
def test_the_packages_import_only_those_below_them(package, above):
    """docs/architecture.md: sma_env imports neither of the others, sma_model only sma_env."""
    import ast

    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module]
            else:
                continue
            wrong = [name for name in names if name.split(".")[0] in above]
            assert not wrong, f"{path.relative_to(ROOT)}, line {node.lineno}, imports {wrong}"
