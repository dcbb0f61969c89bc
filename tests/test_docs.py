"""`make docs`: the reference builds with mkdocs --strict (no broken link, every
docstring parsed), and the API page carries the public entry points."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_reference_builds_without_warnings(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    for name in ("solve_hinf_are", "run_scenario", "linearize", "LoopConfig", "settled"):
        assert name in api, name


def test_every_docs_page_is_in_the_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert [p for p in pages if f": {p}" not in nav] == []


def test_every_module_has_an_api_section():
    api = (ROOT / "docs" / "api.md").read_text()
    modules = sorted(p.stem for p in (ROOT / "crane_ctrl").glob("*.py")
                     if not p.stem.startswith("__"))
    assert [m for m in modules if f"\n::: crane_ctrl.{m}\n" not in api] == []
