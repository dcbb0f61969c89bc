"""README tooling: tools/readme_check.py finds and rewrites the result-table blocks."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("readme_check", ROOT / "tools" / "readme_check.py")
readme_check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(readme_check)

TEXT = """intro
```sh
make sim
```
text
```
Table I (ours): x
a  b
----
s  1

Table IV (ours): y
c
-
2
```
```python
print("Table I")
```
"""


def test_table_blocks_are_the_fences_that_start_with_a_title():
    blocks = list(readme_check.table_blocks(TEXT))
    assert len(blocks) == 1
    start, end, body = blocks[0]
    assert body.startswith("Table I (ours): x\n") and body.endswith("2\n")
    assert TEXT[start:end] == body


def test_render_block_uses_the_fresh_tables_by_title():
    fresh = {"Table I (ours): x": "Table I (ours): x\nNEW\n",
             "Table IV (ours): y": "Table IV (ours): y\nNEW4\n", "Table II (ours)": "unused\n"}
    body = next(readme_check.table_blocks(TEXT))[2]
    assert readme_check.render_block(body, fresh) == ("Table I (ours): x\nNEW\n\n"
                                                      "Table IV (ours): y\nNEW4\n")


def test_a_table_the_run_does_not_produce_is_an_error():
    import pytest
    body = next(readme_check.table_blocks(TEXT))[2]
    with pytest.raises(SystemExit, match="Table I \\(ours\\): x"):
        readme_check.render_block(body, {})


def test_the_readme_has_result_tables_to_check():
    assert list(readme_check.table_blocks((ROOT / "README.md").read_text()))


def _python_blocks(text):
    blocks, current = [], None
    for line in text.splitlines(keepends=True):
        if current is None and line.startswith("```python"):
            current = []
        elif current is not None and line.startswith("```"):
            blocks.append("".join(current))
            current = None
        elif current is not None:
            current.append(line)
    return blocks


def test_readme_example_runs_as_written(tmp_path):
    """Every Python block of the README front page runs unchanged from a folder
    outside the repo (the first program a user copies)."""
    import subprocess
    import sys
    blocks = _python_blocks((ROOT / "README.md").read_text())
    assert blocks
    for i, code in enumerate(blocks):
        proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                              text=True)
        assert proc.returncode == 0, f"README python block {i + 1}:\n{proc.stderr}"


def test_readme_is_a_front_page():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
