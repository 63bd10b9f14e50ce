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


def module_rows(package: str) -> list[dict]:
    """The rows of ``package``'s "module by module" table: the entries its module column names
    (``skeleton.py`` a module, ``features/`` a subpackage), the backticked words of its "one noun"
    column, and its third column (where a subpackage's row names the subpackage's modules)."""
    text = ARCHITECTURE.read_text(encoding="utf-8")
    heading = f"## {package}, module by module\n"
    assert heading in text, f"docs/architecture.md has no section {heading.strip()!r}"
    section = text.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        if not line.startswith("|"):
            continue
        cells = [cell.strip() for cell in re.split(r"(?<!\\)\|", line.strip().strip("|"))]  # \| is a pipe
        if cells[0] in ("module", "---"):
            continue
        assert len(cells) == 3, f"docs/architecture.md: a row of {package}'s table without three cells: {line}"
        entries = re.findall(r"`([^`]+)`", cells[0])
        nouns = re.findall(r"`([^`]+)`", cells[1])
        odd = [entry for entry in entries if not re.fullmatch(r"\w+(\.py|/)", entry)]
        assert not odd, f"docs/architecture.md: {odd} in {package}'s module column are not a module.py or a folder/"
        unnamed = [noun for noun in nouns if not re.fullmatch(r"\w+", noun)]
        assert not unnamed, f"docs/architecture.md: {unnamed} in {package}'s noun column are not bare names"
        rows.append({"entries": entries, "nouns": nouns, "holds": cells[2]})
    return rows


def entries_of(folder: Path) -> set[str]:
    """A package folder's modules as the table writes them: ``name.py``, and ``name/`` for a subpackage."""
    files = {path.name for path in folder.glob("*.py") if path.name != "__init__.py"}
    return files | {f"{path.parent.name}/" for path in folder.glob("*/__init__.py")}


@pytest.mark.parametrize("package", PACKAGES)
def test_every_module_has_a_row(package):
    rows = module_rows(package)
    described = {entry for row in rows for entry in row["entries"]}
    assert entries_of(ROOT / package) - described == set(), "modules docs/architecture.md does not describe"
    assert described - entries_of(ROOT / package) == set(), "rows of docs/architecture.md for no module"
    for row in rows:  # a subpackage's row names each of its modules in its third column
        for subpackage in [entry for entry in row["entries"] if entry.endswith("/")]:
            inside = entries_of(ROOT / package / subpackage)
            named = set(re.findall(r"`(\w+\.py)`", row["holds"]))
            assert inside - named == set(), f"{package}.{subpackage}'s modules its row does not name"
            assert named - inside == set(), f"modules {package}.{subpackage}'s row names that are not there"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_noun_is_in_its_module(package):
    for row in module_rows(package):
        modules = [entry.removesuffix(".py").removesuffix("/") for entry in row["entries"]]
        namespaces = [vars(importlib.import_module(f"{package}.{module}")) for module in modules]
        missing = [noun for noun in row["nouns"] if not any(noun in namespace for namespace in namespaces)]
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


def test_the_import_walk_follows_every_form_of_import(tmp_path, monkeypatch):
    """``conftest.imported_modules``, which the cache keys' tests trust to find every module."""
    from conftest import imported_modules

    package = tmp_path / "walked"
    package.mkdir()
    sources = {
        "__init__": "from walked.exported import Exported\n",
        "start": "from . import relative\nimport walked.plain\nfrom walked import Exported\n"
        "def later():\n    from walked.inside import value\n",
        "relative": "from .deeper import thing\n",
        "deeper": "thing = 1\n",
        "plain": "",
        "inside": "value = 2\n",
        "exported": "class Exported:\n    pass\n",
        "unused": "",
    }
    for module, source in sources.items():
        (package / f"{module}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    walked = imported_modules("walked.start", ("walked",))
    assert walked == {f"walked.{module}" for module in sources} - {"walked.__init__", "walked.unused"}
