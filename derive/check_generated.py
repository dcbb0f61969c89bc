"""`python -m derive.check_generated`: regenerate into a temporary folder and diff.

Exits 1 with a unified diff naming each stale file when generated/ differs from
what `make derive` would write now.
"""

import difflib
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def compare(committed: Path, fresh: Path) -> list[str]:
    """Return one message (with a diff for text files) per stale file."""
    problems = []
    names = {p.relative_to(d).as_posix() for d in (committed, fresh) for p in d.rglob("*")
             if p.is_file() and "__pycache__" not in p.parts}
    for name in sorted(names):
        a, b = committed / name, fresh / name
        if not a.exists():
            problems.append(f"missing from generated/: {name}")
        elif not b.exists():
            problems.append(f"not produced by `make derive` (stale extra file): {name}")
        elif a.read_bytes() != b.read_bytes():
            try:
                diff = difflib.unified_diff(
                    a.read_text().splitlines(), b.read_text().splitlines(),
                    f"committed/{name}", f"regenerated/{name}", lineterm="", n=1)
                text = "\n".join(list(diff)[:40])
            except UnicodeDecodeError:
                text = "(binary files differ)"
            problems.append(f"stale: {name}\n{text}")
    return problems


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    committed = Path(args[0]) if args else ROOT / "generated"
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "derive", "--out", tmp], check=True,
                       cwd=ROOT, stdout=subprocess.DEVNULL)
        problems = compare(committed, Path(tmp))
    if problems:
        print("\n".join(problems))
        print(f"error: {len(problems)} generated file(s) stale: run `make derive` and commit")
        return 1
    print("generated/ is up to date")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
