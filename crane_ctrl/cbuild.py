"""Building the C library for the Python backends: sources, flags, compiler, cache.

The C sources travel with the package (``csrc/`` in a source checkout,
``crane_ctrl/_csrc`` in an installed wheel; the generated model likewise), and
the shared library is compiled on first use into a per-user cache folder,
never into the source tree or site-packages::

    $CRANE_HINF_CACHE_DIR  (if set), else
    $XDG_CACHE_HOME/crane-hinf, else ~/.cache/crane-hinf
        /<key>/libcranehinf.so

``<key>`` is a hash of every source file, the compiler's identity and the
flags, so a changed source, compiler or flag builds a new library and two
installs never share a stale one. Clearing the cache is always safe
(``python -m crane_ctrl.cbuild --clear``, or delete the folder).

The flags come from ``csrc/flags.mk``, the one place they are written
(``csrc/Makefile`` includes the same file).
"""

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

from .errors import CBackendError
from .model import generated_dir, manifest

LIB_NAME = "libcranehinf.so"
FLAGS_FILE = "flags.mk"
#: csrc/files.mk: the library's headers and sources, the one list (Makefile, CMake and
#: the amalgamation read it too)
FILES_FILE = "files.mk"
FILE_LISTS = ("PUBLIC_HDRS", "INTERNAL_HDRS", "LIB_SRCS", "FLOAT32_HDRS", "DOUBLE_ONLY")


def csrc_dir() -> Path:
    """The folder holding the C sources: ``csrc/`` beside the package in a source
    checkout, else the package data ``crane_ctrl/_csrc`` of an installed wheel."""
    source_tree = Path(__file__).resolve().parent.parent / "csrc"
    if (source_tree / FLAGS_FILE).exists():
        return source_tree
    installed = Path(__file__).resolve().parent / "_csrc"  # a namespace package: no files()
    if (installed / FLAGS_FILE).exists():
        return installed
    raise CBackendError(f"the C sources were not found (looked in {source_tree} and "
                        "crane_ctrl/_csrc); reinstall crane-hinf")


@lru_cache(maxsize=None)
def file_lists() -> dict[str, list[str]]:
    """{"PUBLIC_HDRS": [...], "INTERNAL_HDRS": [...], "LIB_SRCS": [...],
    "FLOAT32_HDRS": [...], "DOUBLE_ONLY": [...]}: the assignments of csrc/files.mk
    (names in csrc/)."""
    text = (csrc_dir() / FILES_FILE).read_text()
    found = dict(re.findall(r"^CRANE_([A-Z0-9_]+)\s*:=\s*(.*?)\s*$", text, flags=re.M))
    if not set(FILE_LISTS) <= set(found):
        raise CBackendError(f"{csrc_dir() / FILES_FILE} must assign "
                            f"{', '.join('CRANE_' + n for n in FILE_LISTS)}; found {sorted(found)}")
    return {name: found[name].split() for name in FILE_LISTS}


def sources() -> list[Path]:
    """Every file the library is built from: the generated model (generated/c/
    crane_model.c, .h), then the headers and sources of csrc/files.mk."""
    src, gen = csrc_dir(), generated_dir() / "c"
    lists = file_lists()
    return [gen / "crane_model.c", gen / "crane_model.h"] + [
        src / name for name in lists["PUBLIC_HDRS"] + lists["INTERNAL_HDRS"] + lists["LIB_SRCS"]]


#: the assignments of csrc/flags.mk
FLAG_NAMES = ("WARN", "OPT", "LIB", "FLOAT32", "FLOAT32_MODEL")


@lru_cache(maxsize=None)
def flags() -> dict[str, list[str]]:
    """{"warn": [...], "opt": [...], "lib": [...], "float32": [...], "float32_model":
    [...]}: the assignments of csrc/flags.mk ("lib": flags for the library's own
    objects, e.g. symbol visibility; "float32", "float32_model": added for the
    single-precision build, see the file)."""
    text = (csrc_dir() / FLAGS_FILE).read_text()
    found = dict(re.findall(r"^CRANE_([A-Z0-9_]+)\s*:=\s*(.*?)\s*$", text, flags=re.M))
    if set(found) != set(FLAG_NAMES):
        raise CBackendError(f"{csrc_dir() / FLAGS_FILE} must assign "
                            f"{', '.join('CRANE_' + n for n in FLAG_NAMES)}; found {sorted(found)}")
    return {name.lower(): found[name].split() for name in FLAG_NAMES}


def compiler() -> str:
    """Path of the C compiler ($CC, else cc, else gcc); CBackendError in one line if none."""
    names = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc"]
    for name in names:
        path = shutil.which(name)
        if path:
            return path
    raise CBackendError(f"the C backend needs a C compiler and none was found "
                        f"(tried {', '.join(names)}); install gcc or set CC, or use "
                        f"another backend")


@lru_cache(maxsize=None)
def _compiler_identity(cc: str) -> str:
    proc = subprocess.run([cc, "--version"], capture_output=True, text=True)
    return proc.stdout.splitlines()[0] if proc.returncode == 0 and proc.stdout else cc


def cache_root() -> Path:
    """The per-user cache folder of built libraries (see the module docstring)."""
    if os.environ.get("CRANE_HINF_CACHE_DIR"):
        return Path(os.environ["CRANE_HINF_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "crane-hinf"


def build_command(cc: str, opt: list[str], out: Path) -> list[str]:
    """The compiler command that builds the shared library into ``out``."""
    srcs = sources()
    c_files = [str(s) for s in srcs if s.suffix == ".c"]
    includes = sorted({f"-I{s.parent}" for s in srcs})
    return [cc, *flags()["warn"], *opt, *flags()["lib"], "-fPIC", "-shared", *includes,
            *c_files, "-o", str(out), "-lm"]


def library_key(cc: str, opt: list[str]) -> str:
    """Hash of the sources' bytes, the compiler's identity and the flags."""
    h = hashlib.sha256()
    for s in sources():
        h.update(s.name.encode() + b"\0" + s.read_bytes() + b"\0")
    h.update(_compiler_identity(cc).encode() + b"\0")
    h.update(" ".join(flags()["warn"] + opt + flags()["lib"]).encode())
    return h.hexdigest()[:16]


def build_library(out_dir=None, *, opt=None, force=False) -> Path:
    """Compile the library (csrc + generated model) unless an identical build exists.

    Parameters
    ----------
    out_dir : path, optional
        Where to put it; default ``cache_root() / library_key(...)``.
    opt : str, optional
        Optimisation flags; default CRANE_OPT of csrc/flags.mk.
    force : bool
        Rebuild even if the library exists.

    Returns
    -------
    Path
        The library's path.

    Raises
    ------
    CBackendError
        One line naming the cause: no compiler, a folder that is not writable, or
        a compilation that fails.
    """
    manifest()  # the generated C is verified against MANIFEST.json like every generated file
    cc = compiler()
    opt_flags = flags()["opt"] if opt is None else opt.split()
    out_dir = (Path(out_dir) if out_dir is not None
               else cache_root() / library_key(cc, opt_flags))
    return _build_into(out_dir / LIB_NAME, lambda tmp: build_command(cc, opt_flags, tmp),
                       "the C library", force)


def _build_into(target: Path, command, what: str, force: bool) -> Path:
    """``target``, compiled by ``command(tmp)`` (a compiler command writing ``tmp``) unless
    it exists (or ``force``); ``what`` names it in the errors (CBackendError)."""
    if target.exists() and not force:
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CBackendError(f"cannot create the folder of {what} {target.parent}: "
                            f"{e.strerror}; set CRANE_HINF_CACHE_DIR to a writable "
                            "folder") from None
    tmp = target.parent / f".{target.name}.{os.getpid()}.tmp"
    compile_into(command(tmp), tmp, target, f"building {what}")
    return target


def compile_into(cmd: list, tmp: Path, lib: Path, what: str) -> None:
    """Run the compiler command ``cmd`` (which writes ``tmp``) and move ``tmp`` to ``lib``
    atomically, so that concurrent builders never load a half-written file.

    Raises CBackendError "<what> failed: <the compiler's first error line>"."""
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        first = next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr[:200])
        raise CBackendError(f"{what} failed: {first.strip()} (command: {' '.join(cmd)})")
    os.replace(tmp, lib)


#: the Python extension of the C step's hot call (crane_ctrl/_pystep.c; cbackend)
EXTENSION_SOURCE = Path(__file__).resolve().parent / "_pystep.c"


def extension_command(cc: str, out: Path) -> list[str]:
    """The compiler command that builds the ``_pystep`` extension into ``out``: the
    library's warnings and optimisation, Python's headers, nothing linked (it calls the
    step through the loaded library's function pointer)."""
    import sysconfig

    return [cc, *flags()["warn"], *flags()["opt"], "-fPIC", "-shared",
            f"-I{sysconfig.get_paths()['include']}", str(EXTENSION_SOURCE), "-o", str(out)]


def build_extension(out_dir=None, *, force=False) -> Path:
    """Compile ``crane_ctrl/_pystep.c`` into a CPython extension (the C step's call from
    Python without ctypes) unless an identical build exists; its key hashes the source,
    the compiler, the flags, the interpreter and its extension suffix.

    Returns
    -------
    Path
        The extension's path (``_pystep<EXT_SUFFIX>``).

    Raises
    ------
    CBackendError
        One line naming the cause: no compiler, Python's headers missing (``Python.h``,
        e.g. a distribution's python3-dev not installed), an unwritable folder, or a
        compilation that fails.
    """
    import sysconfig

    cc = compiler()
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").exists():
        raise CBackendError(f"building the _pystep extension needs Python's headers, and "
                            f"{include / 'Python.h'} does not exist (install the "
                            "interpreter's development package)")
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    h = hashlib.sha256(EXTENSION_SOURCE.read_bytes())
    for part in (_compiler_identity(cc), " ".join(flags()["warn"] + flags()["opt"]),
                 sys.version, suffix, str(include)):
        h.update(b"\0" + part.encode())
    out_dir = Path(out_dir) if out_dir is not None else cache_root() / h.hexdigest()[:16]
    return _build_into(out_dir / f"_pystep{suffix}", lambda tmp: extension_command(cc, tmp),
                       "the _pystep extension", force)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crane_ctrl.cbuild",
                                 description="Build, locate or clear the cached C library.")
    ap.add_argument("--clear", action="store_true",
                    help=f"delete the cache folder ({cache_root()}) and exit")
    args = ap.parse_args(argv)
    if args.clear:
        shutil.rmtree(cache_root(), ignore_errors=True)
        print(f"removed {cache_root()}")
        return 0
    try:
        print(build_library())
    except CBackendError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
