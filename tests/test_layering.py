"""The import layering of docs/design.md, section 2, read from the source.

Every `import cia_jax...` / `from cia_jax... import` in `cia_jax/`, `experiments/` and
`benchmarks/` (module level and function-local alike) is an edge from the importing module's
stage to the imported one's. The test fails on an edge to a higher stage, on an edge between
two packages of one stage that the table does not allow, and on any import cycle between
modules. A second test holds the file-size rule: a module over `MAX_LINES` states at the top
of its docstring why it is longer.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 400

# Stage of every top-level unit, lowest first (docs/design.md, "Import layering"). A module may
# import its own package and any lower stage; packages that share a stage do not import
# each other.
STAGES = {
    "cia_jax.fault": 0,
    "cia_jax.checkpoint": 0,
    "cia_jax.seeds": 0,
    "cia_jax.kinematics": 0,
    "cia_jax.tasks": 1,
    "cia_jax.priors": 2,
    "cia_jax.sim": 3,
    "cia_jax.align": 4,
    "cia_jax.trajgan": 4,
    "cia_jax.hardware": 5,
    "cia_jax.adapt": 6,
    "cia_jax.baselines": 7,
    "cia_jax.parallel": 7,
    "experiments": 8,
    "benchmarks": 8,
}
# Same-stage packages that may import the other (importer, imported).
SAME_STAGE_ALLOWED = {("benchmarks", "experiments")}  # benchmarks.pipeline times experiments.run
# Leaf modules of stage 0 that import nothing of ours at all.
LEAVES = ("cia_jax.fault", "cia_jax.checkpoint", "cia_jax.seeds", "cia_jax.kinematics.rotations")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    files = {}
    for top in ("cia_jax", "experiments", "benchmarks"):
        for path in sorted((ROOT / top).rglob("*.py")):
            files[_module_name(path)] = path
    return files


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """Modules of ours that `path` imports (resolved to the longest known module name)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # `from pkg import sub` is an edge to the submodule alone (a package's
            # `__init__` runs before any of its submodules anyway); `from mod import name`
            # an edge to the module.
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in known]
            targets = subs + ([mod] if len(subs) < len(node.names) else [])
        for t in targets:
            if t.split(".")[0] not in ("cia_jax", "experiments", "benchmarks"):
                continue
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def _unit(module: str) -> str:
    for unit in sorted(STAGES, key=len, reverse=True):
        if module == unit or module.startswith(unit + "."):
            return unit
    return module


def _graph() -> dict[str, set[str]]:
    files = _sources()
    known = set(files)
    return {name: _imports(path, name, known) for name, path in files.items()}


GRAPH = _graph()


def test_every_module_has_a_stage():
    unstaged = sorted(m for m in GRAPH if m != "cia_jax" and _unit(m) not in STAGES)
    assert not unstaged, f"modules outside the stage table: {unstaged}"


def _violations(graph: dict[str, set[str]]) -> list[str]:
    bad = []
    for mod, deps in graph.items():
        if mod == "cia_jax":
            continue
        src = _unit(mod)
        for dep in deps:
            dst = _unit(dep)
            if dep == "cia_jax" or dst == src:
                continue
            if STAGES[dst] > STAGES[src]:
                bad.append(f"{mod} -> {dep} (stage {STAGES[src]} imports stage {STAGES[dst]})")
            elif STAGES[dst] == STAGES[src] and (src, dst) not in SAME_STAGE_ALLOWED:
                bad.append(f"{mod} -> {dep} (two packages of stage {STAGES[src]})")
    return sorted(bad)


def test_no_import_goes_up_or_sideways():
    bad = _violations(GRAPH)
    assert not bad, "imports against docs/design.md's layering:\n" + "\n".join(bad)


def test_checker_finds_planted_upward_and_sideways_imports(tmp_path):
    src = tmp_path / "cia_jax" / "priors" / "planted.py"
    src.parent.mkdir(parents=True)
    src.write_text("def f():\n    from cia_jax.sim import scenes\n    from ..align import model\n")
    deps = _imports(src, "cia_jax.priors.planted", {"cia_jax.sim.scenes", "cia_jax.align.model"})
    assert deps == {"cia_jax.sim.scenes", "cia_jax.align.model"}
    assert len(_violations({"cia_jax.priors.planted": deps})) == 2
    assert _violations({"cia_jax.align.model": {"cia_jax.trajgan.model"}})  # sideways
    assert not _violations({"cia_jax.sim.scenes": {"cia_jax.tasks", "cia_jax.priors.format"}})


def test_leaf_modules_import_nothing_of_ours():
    for leaf in LEAVES:
        if leaf in GRAPH:
            assert not GRAPH[leaf], f"{leaf} imports {sorted(GRAPH[leaf])}"


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_cycle_between_modules():
    # A package's `__init__` is the package itself; its submodules importing it is no cycle
    # unless `__init__` imports them back (which the graph then shows).
    cycle = _cycle(GRAPH)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_cycle_finder_finds_a_planted_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize(
    "path", sorted(_sources().values()), ids=lambda p: str(p.relative_to(ROOT))
)
def test_long_modules_say_why(path: Path):
    n = len(path.read_text().splitlines())
    if n <= MAX_LINES:
        return
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    first = " ".join(doc.split("\n\n")[0].split())
    assert "lines" in first.lower() and "because" in first.lower(), (
        f"{path.relative_to(ROOT)}: {n} lines (over {MAX_LINES}); the first paragraph of its "
        'docstring must say why it is this long ("... lines because ...")'
    )
