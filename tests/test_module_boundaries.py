"""No module of the package uses another module's private names (``_name``): what crosses a module
boundary is public and documented."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "vibro_openmm"


def private_uses(path):
    """(line, text) of each private name of another package module that ``path`` imports or reads
    as an attribute of an imported package module."""
    tree = ast.parse(path.read_text())
    modules, found = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "")
                                                 .startswith("vibro_openmm")):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append((node.lineno, f"import {alias.name}"))
                modules.add(alias.asname or alias.name)
        elif isinstance(node, ast.Import):
            modules.update(a.asname or a.name for a in node.names
                           if a.name.startswith("vibro_openmm"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and \
                node.value.id in modules and node.attr.startswith("_") and \
                not node.attr.startswith("__"):
            found.append((node.lineno, f"{node.value.id}.{node.attr}"))
    return found


def test_no_module_uses_another_modules_private_names():
    uses = {str(p.relative_to(PACKAGE.parent)): private_uses(p) for p in PACKAGE.rglob("*.py")}
    assert {p: u for p, u in uses.items() if u} == {}


def test_the_check_sees_both_forms(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("from .job import _settle\nfrom . import job as J\nJ._say(1)\n")
    assert [text for _, text in private_uses(source)] == ["import _settle", "J._say"]
