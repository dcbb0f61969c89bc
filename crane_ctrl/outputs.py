"""Output folders that are complete or absent: checked before any run, staged, swapped in.

A report (``sim``, ``compare``) is written into a temporary sibling of its
``--out`` folder and renamed into place only when it is complete, so a failed,
interrupted or disk-full run leaves the earlier report untouched, and a new
report replaces the old one as a whole (no stale CSVs beside it). A folder is
replaced only if it is empty or carries :data:`MARKER` (written into every
report): an existing folder of other files is refused, never deleted.

The swap is two renames (old -> hidden ``.NAME.old-PID``, staged -> NAME) and a
removal. An interrupt between the two renames leaves the old report in the
hidden folder, never a mixed one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from .errors import OutputError

#: File marking a folder written by crane-hinf (so it may be replaced as a whole).
MARKER = ".crane-hinf-output"
_PACKAGE = Path(__file__).resolve().parent


def check_folder(path, *, option: str = "--out") -> Path:
    """The output folder ``path`` of a report (replaced as a whole), validated before
    anything runs: :func:`check_path`, and an existing non-empty folder must carry
    :data:`MARKER`.

    Raises
    ------
    OutputError
        As :func:`check_path`, or for a non-empty folder without :data:`MARKER`.
    """
    out = check_path(path, option=option)
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).exists():
        raise OutputError(f"{option} {str(path)!r} is a non-empty folder not written by "
                          f"crane-hinf (no {MARKER}); the report replaces its folder as a "
                          "whole, so give a new or empty folder")
    return out


def check_path(path, *, option: str = "--out") -> Path:
    """An output folder path that can be created and written.

    Raises
    ------
    OutputError
        For an empty path, a folder inside the installed package, a path that is
        (or lies under) a file, or a read-only parent.
    """
    text = str(path) if path is not None else ""
    if not text.strip():
        raise OutputError(f"{option} is empty; give a folder for the output (e.g. out/sim)")
    out = Path(text).expanduser()
    resolved = out.resolve()
    if resolved == _PACKAGE or _PACKAGE in resolved.parents:
        raise OutputError(f"{option} {text!r} is inside the crane_ctrl package; write the "
                          "output elsewhere")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {text!r} is a file; give a folder")
    base = out.parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise OutputError(f"{option} {text!r} cannot be created: {str(base)!r} is a file")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {text!r} cannot be written: {str(base)!r} is read-only")
    return out


@contextlib.contextmanager
def staged(out: Path, kind: str):
    """Yield a temporary sibling of ``out`` to write into; swap it in on success.

    On any exception (KeyboardInterrupt included) the staged folder is removed and
    ``out`` is left as it was; an ``OSError`` becomes one ``OutputError`` line
    naming the folder and the reason.
    """
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    except OSError as exc:
        raise OutputError(f"cannot create the output folder next to {str(out)!r}: "
                          f"{exc.strerror or exc}") from None
    try:
        yield tmp
        (tmp / MARKER).write_text(f"{kind}\n")
        _swap(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        kept = " (the earlier output is kept)" if out.exists() else ""
        raise OutputError(f"cannot write the output {str(out)!r}: {exc.strerror or exc}"
                          f"{kept}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap(tmp: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_text(path: Path, text: str) -> None:
    """Write a file atomically (temporary sibling + rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
