"""`python tools/readme_check.py [--write]`: the README's result tables against a fresh run.

Every fenced block in README.md and docs/experiments.md whose first line is
the title of a table that `make sim` prints (e.g. "Table I (ours): ...") or
that `python -m crane_ctrl.compare --nominal-only` writes (Table C, the
baselines' settling; run only when a block needs it) must equal that table as
a fresh run renders it. Without `--write` a drift is a unified diff and exit
status 1 (`make readme-check`, run by CI); with `--write` the blocks are
replaced by the fresh tables (`make readme-update`), so the numbers always come
from a command.
"""

import argparse
import difflib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: the files whose result-table blocks are checked
CHECKED = (README, ROOT / "docs" / "experiments.md")


#: the command of each table source and the JSON file (in its --out folder) and key
#: holding its tables; the compare run only when a block needs one of its tables
SOURCES = {
    "sim": (["crane_ctrl.sim", "--no-plots"], "results.json", "tables"),
    "compare": (["crane_ctrl.compare", "--nominal-only", "--jobs", "2", "--quiet"],
                "tables.json", None),
}


def fresh_tables(source: str = "sim") -> dict[str, str]:
    """{title: rendered text} of every table of one fresh run of ``source``."""
    from crane_ctrl.report import Table

    args, name, key = SOURCES[source]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        cmd = [sys.executable, "-m", *args[:1], "--out", str(out), *args[1:]]
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"error: {' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
        tables = json.loads((out / name).read_text())
        tables = tables[key] if key else tables
    return {t["title"]: Table(t["title"], t["header"], t["rows"]).text() + "\n"
            for t in tables.values()}


def table_blocks(text: str):
    """(start, end, body) of each fenced block whose first line is a table title."""
    pos, start, fence_open = 0, None, False
    for line in text.splitlines(keepends=True):
        if line.startswith("```"):
            if not fence_open:
                start = pos + len(line)
            else:
                body = text[start:pos]
                if body.startswith("Table "):
                    yield start, pos, body
            fence_open = not fence_open
        pos += len(line)


def render_block(body: str, tables: dict[str, str]) -> str:
    """The same tables (found by their titles) as the fresh run renders them."""
    titles = [ln for ln in body.splitlines() if ln.startswith("Table ")]
    missing = [t for t in titles if t not in tables]
    if missing:
        raise SystemExit(f"error: README table {missing[0]!r} is produced neither by make sim "
                         f"nor by compare --nominal-only (produced: {', '.join(tables)})")
    return "\n".join(tables[t] for t in titles)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python tools/readme_check.py", description=__doc__)
    ap.add_argument("--write", action="store_true", help="update README.md in place")
    args = ap.parse_args(argv)
    texts = {path: path.read_text(encoding="utf-8") for path in CHECKED}
    if not any(list(table_blocks(text)) for text in texts.values()):
        raise SystemExit("error: README.md has no result-table block to check")
    tables = fresh_tables("sim")
    wanted = {ln for text in texts.values() for _, _, body in table_blocks(text)
              for ln in body.splitlines() if ln.startswith("Table ")}
    if wanted - set(tables):  # e.g. Table C: the baselines' settling (crane_ctrl.compare)
        tables.update(fresh_tables("compare"))
    diffs, n_blocks = [], 0
    for path, text in texts.items():
        new, pos = [], 0
        for start, end, body in table_blocks(text):
            fresh = render_block(body, tables)
            new += [text[pos:start], fresh]
            pos, n_blocks = end, n_blocks + 1
            if fresh != body:
                diffs += difflib.unified_diff(body.splitlines(), fresh.splitlines(),
                                              str(path.relative_to(ROOT)), "fresh run",
                                              lineterm="")
        new.append(text[pos:])
        if args.write:
            tmp = path.with_suffix(".md.tmp")
            tmp.write_text("".join(new), encoding="utf-8")
            os.replace(tmp, path)  # atomic: never a half-written README
    if args.write:
        print(f"{n_blocks} table block(s) written from a fresh run")
        return 0
    if diffs:
        print("\n".join(diffs))
        print("error: result tables differ from a fresh run; "
              "run `make readme-update` and commit")
        return 1
    print(f"{n_blocks} table block(s) in README.md and docs/ equal a fresh run")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
