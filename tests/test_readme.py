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
