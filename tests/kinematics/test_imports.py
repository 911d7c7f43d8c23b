"""`cia_jax.kinematics` is the ground floor: its modules import nothing of cia-jax outside it
(function-local imports included)."""

import ast
from pathlib import Path

import cia_jax.kinematics as pkg


def test_kinematics_imports_only_itself():
    bad = []
    for path in sorted(Path(pkg.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.ImportFrom) and node.level:
                bad.append(f"{path.name}: relative import")
            for n in names:
                if n.startswith("cia_jax") and not n.startswith("cia_jax.kinematics"):
                    bad.append(f"{path.name}: {n}")
                if n.split(".")[0] not in ("cia_jax", "jax", "numpy", "__future__"):
                    bad.append(f"{path.name}: {n}")
    assert not bad, bad
