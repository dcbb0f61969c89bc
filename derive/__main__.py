"""`python -m derive [--out DIR]`: regenerate the model artifacts (make derive)."""

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    # SymPy iterates over sets in places; fix the hash seed so two runs give
    # byte-identical output.
    if os.environ.get("PYTHONHASHSEED") != "0":
        env = dict(os.environ, PYTHONHASHSEED="0")
        args = sys.argv[1:] if argv is None else list(argv)
        os.execve(sys.executable, [sys.executable, "-m", "derive", *args], env)

    parser = argparse.ArgumentParser(prog="python -m derive", description=__doc__)
    parser.add_argument("--out", type=Path, default=ROOT / "generated",
                        help="output folder (default: generated/ in the source tree)")
    args = parser.parse_args(argv)
    try:
        import sympy  # noqa: F401
    except ImportError:
        raise SystemExit("error: python -m derive needs SymPy; install the `derive` extra "
                         "(pip install -e '.[derive]') or run `make derive`") from None

    from . import codegen, crosscheck

    codegen.check_versions(ROOT / "generated" / "MANIFEST.json")
    funcs = codegen.write_all(args.out, extra_writers=[crosscheck.write_report])
    print(f"wrote {len(funcs)} functions and their C source to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
