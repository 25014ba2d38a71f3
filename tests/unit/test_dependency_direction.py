"""The packages' dependency direction, read from the source with ``ast`` (nothing is imported).

Rules (docs/architecture.md):

* ``pcatmd_sim -> pcatmd_control``, never back: no module of pcatmd_control imports pcatmd_sim.
* ``pcatmd_sim.cli`` is the top of the tree: no module outside it imports from it (domain logic
  lives in the module of its concept; a command module only parses options and prints).
* No private name (``_x``, dunders excepted) of one pcatmd module is used by another, neither
  imported (``from m import _x``) nor reached through a module (``m._x``).
* No import cycle between modules over module-level imports.

Which imports count: every ``import``/``from ... import`` of a package module, at any depth, for
the first three rules: an import inside a function is still a dependency. For the cycle rule only
the imports that run while the module itself is being imported: those of the module body,
including ``if``/``try`` blocks there, but not those under ``if TYPE_CHECKING:`` (never run) nor
those inside a function or class method body (they run when called, after every module of the
cycle finished initialising, so they cannot deadlock an import; they are the documented way to
import a heavy or optional module late, and the first three rules still hold for them).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("pcatmd_control", "pcatmd_sim", "pcatmd_msgs_json")


@dataclass(frozen=True)
class Use:
    """One use of another module: ``source`` (dotted module) at ``line`` uses ``target`` (a dotted
    module) and, when the use names something inside it, ``name``."""

    source: str
    line: int
    target: str
    name: str | None
    module_level: bool

    def __str__(self) -> str:
        what = self.target + (f".{self.name}" if self.name else "")
        return f"{self.source}:{self.line} -> {what}"


def package_modules(root: Path) -> dict[str, tuple[Path, bool]]:
    """dotted name -> (file, is a package ``__init__``) of every module of the packages under root
    (``<root>/<pkg>/<pkg>/...``)."""
    mods: dict[str, tuple[Path, bool]] = {}
    for pkg in PACKAGES:
        base = root / pkg / pkg
        for f in sorted(base.rglob("*.py")):
            parts = list(f.relative_to(base.parent).with_suffix("").parts)
            ispkg = parts[-1] == "__init__"
            mods[".".join(parts[:-1] if ispkg else parts)] = (f, ispkg)
    return mods


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _module_level_imports(body: list[ast.stmt]) -> set[int]:
    """ids of the import nodes that run when the module is imported."""
    found: set[int] = set()
    for node in body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.add(id(node))
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                found |= _module_level_imports(node.body)
            found |= _module_level_imports(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                found |= _module_level_imports(block)
        elif isinstance(node, ast.With):
            found |= _module_level_imports(node.body)
    return found


def uses(mods: dict[str, tuple[Path, bool]]) -> list[Use]:
    """Every use of a pcatmd module by another: imports (relative ones resolved) and attribute
    reads ``alias._x`` of a module bound by ``import a.b as alias`` / ``from a import b``."""
    out: list[Use] = []
    for mod, (path, ispkg) in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        top = _module_level_imports(tree.body)
        aliases: dict[str, str] = {}  # local name -> module it is bound to
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] in PACKAGES:
                        out.append(Use(mod, node.lineno, a.name, None, id(node) in top))
                        if a.asname:
                            aliases[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = mod.split(".") if ispkg else mod.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.split(".")[0] not in PACKAGES:
                    continue
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in mods:  # from pkg import module
                        out.append(Use(mod, node.lineno, sub, None, id(node) in top))
                        aliases[a.asname or a.name] = sub
                    else:
                        out.append(Use(mod, node.lineno, target, a.name, id(node) in top))
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")):
                out.append(Use(mod, node.lineno, aliases[node.value.id], node.attr, False))
    return [u for u in out if u.target != u.source]


def sim_imported_by_control(all_uses: list[Use]) -> list[Use]:
    return [u for u in all_uses if u.source.split(".")[0] == "pcatmd_control"
            and u.target.split(".")[0] == "pcatmd_sim"]


def cli_imported_outside_cli(all_uses: list[Use]) -> list[Use]:
    def in_cli(m: str) -> bool:
        return m == "pcatmd_sim.cli" or m.startswith("pcatmd_sim.cli.")

    return [u for u in all_uses if in_cli(u.target) and not in_cli(u.source)]


def private_names_across_modules(all_uses: list[Use]) -> list[Use]:
    def private(n: str) -> bool:
        return n.startswith("_") and not (n.startswith("__") and n.endswith("__"))

    return [u for u in all_uses
            if (u.name is not None and private(u.name))
            or any(private(p) for p in u.target.split("."))]


def import_cycles(all_uses: list[Use], mods: dict[str, tuple[Path, bool]]) -> list[list[str]]:
    """The strongly connected components of more than one module (or a module importing itself)
    of the module-level import graph (Tarjan)."""
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for u in all_uses:
        if u.module_level and u.target in mods:
            graph[u.source].add(u.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph[v]:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


@pytest.fixture(scope="module")
def tree() -> tuple[dict[str, tuple[Path, bool]], list[Use]]:
    mods = package_modules(REPO)
    assert len(mods) > 100, "the package sources were not found"
    return mods, uses(mods)


def test_pcatmd_control_never_imports_pcatmd_sim(tree):
    bad = sim_imported_by_control(tree[1])
    assert not bad, "pcatmd_control must not depend on pcatmd_sim:\n" + "\n".join(map(str, bad))


def test_only_the_cli_imports_from_the_cli(tree):
    bad = cli_imported_outside_cli(tree[1])
    assert not bad, "domain logic belongs outside pcatmd_sim.cli:\n" + "\n".join(map(str, bad))


def test_no_private_name_is_used_across_modules(tree):
    bad = private_names_across_modules(tree[1])
    assert not bad, "private names used by another module:\n" + "\n".join(map(str, bad))


def test_no_import_cycle_between_modules(tree):
    cycles = import_cycles(tree[1], tree[0])
    assert not cycles, "module-level import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def _write(root: Path, files: dict[str, str]) -> dict[str, tuple[Path, bool]]:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return package_modules(root)


def test_each_rule_sees_its_violation(tmp_path):
    """The rules on a small tree with one violation of each (and one allowed late import)."""
    mods = _write(tmp_path, {
        "pcatmd_control/pcatmd_control/__init__.py": "",
        "pcatmd_control/pcatmd_control/a.py": "from pcatmd_sim.plant import offline\n",
        "pcatmd_control/pcatmd_control/b.py": "from .c import X\n",
        "pcatmd_control/pcatmd_control/c.py": "from . import b\n\ndef f():\n    from .d import Y\n",
        "pcatmd_control/pcatmd_control/d.py": (
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .c import X\n"
            "import pcatmd_control.b as bb\nZ = bb._hidden\n"),
        "pcatmd_sim/pcatmd_sim/__init__.py": "",
        "pcatmd_sim/pcatmd_sim/cli/__init__.py": "",
        "pcatmd_sim/pcatmd_sim/cli/simulate.py": "from pcatmd_sim.plant.offline import _loop\n",
        "pcatmd_sim/pcatmd_sim/plant/__init__.py": "",
        "pcatmd_sim/pcatmd_sim/plant/offline.py": "from pcatmd_sim.cli import simulate\n",
    })
    found = uses(mods)
    assert [str(u) for u in sim_imported_by_control(found)] == [
        "pcatmd_control.a:1 -> pcatmd_sim.plant.offline"]
    assert [str(u) for u in cli_imported_outside_cli(found)] == [
        "pcatmd_sim.plant.offline:1 -> pcatmd_sim.cli.simulate"]
    assert sorted(str(u) for u in private_names_across_modules(found)) == [
        "pcatmd_control.d:5 -> pcatmd_control.b._hidden",
        "pcatmd_sim.cli.simulate:1 -> pcatmd_sim.plant.offline._loop"]
    # b <-> c at module level; c -> d only in a function and d -> c only under TYPE_CHECKING.
    assert sorted(import_cycles(found, mods)) == [["pcatmd_control.b", "pcatmd_control.c"],
                                          ["pcatmd_sim.cli.simulate", "pcatmd_sim.plant.offline"]]
