"""The README's composition example runs as written (its "Add a task" example runs in
`tests/tasks/test_tasks.py`, with the MJX and MuJoCo C checks of the task it registers)."""

import re
from pathlib import Path


def test_readme_example_runs(capsys):
    text = (Path(__file__).parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python example"
    exec(compile(blocks[0], "README.md", "exec"), {})
    out = capsys.readouterr().out.split()
    assert len(out) >= 2 and float(out[0]) > 0 and -1 <= float(out[1]) <= 1


def _table_paths(text: str, heading: str) -> set[str]:
    """The backticked `cia_jax/...` paths in the first column of the table under `heading`."""
    section = text.split(heading, 1)[1]
    rows = []
    for line in section.splitlines()[1:]:
        if line.startswith("#"):
            break
        if line.startswith("|"):
            rows.append(line.split("|")[1])
    return {p.rstrip("/") for cell in rows for p in re.findall(r"`(cia_jax/[^`]*)`", cell)}


def test_layout_tables_match_the_tree():
    """README's "Layout" and docs/design.md's "Packages" list every package and top-level
    module under cia_jax/, and nothing that is not there."""
    root = Path(__file__).parents[1]
    tree = {
        f"cia_jax/{p.name}" for p in (root / "cia_jax").iterdir() if (p / "__init__.py").exists()
    }
    tree |= {
        f"cia_jax/{p.name}" for p in (root / "cia_jax").glob("*.py") if p.name != "__init__.py"
    }
    for doc, heading in (("README.md", "## Layout"), ("docs/design.md", "## 1. Packages")):
        listed = _table_paths((root / doc).read_text(), heading)
        assert listed - tree == set(), f"{doc} lists what the tree lacks: {sorted(listed - tree)}"
        assert tree - listed == set(), f"{doc} does not list: {sorted(tree - listed)}"
