"""CasADi functions compiled to C once per machine, kept in the user cache.

The planner's per-grid-point derivatives (``planner._point_hessian``,
``planner._point_jacobian``) run ~4x faster compiled than in CasADi's SX virtual
machine. Compiling costs a few seconds, so the shared library is kept in the
cache folder of the C library (``cbuild.cache_root()``)::

    <cache_root>/casadi/<key>/<name>.so

``<key>`` is a hash of the generated C code (which holds every expression and
CasADi's version), the compiler's identity and the flags: a changed expression
builds a new library, an unchanged one is loaded (a fresh machine pays the
compile once). Clearing the cache is always safe.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import casadi as ca

from . import cbuild
from .errors import CBackendError

#: -O1: compiles as fast as -O2 here and ran the planner's Hessian kernel faster
#: (measured 2.1 against 2.5 ms for 81 points, docs/planner.md)
OPT_FLAGS = ("-O1",)


def library_key(code: str, cc: str) -> str:
    """Hash of the generated code, the compiler's identity and the flags."""
    h = hashlib.sha256(code.encode())
    h.update(b"\0" + cbuild._compiler_identity(cc).encode() + b"\0" + " ".join(OPT_FLAGS).encode())
    return h.hexdigest()[:16]


def compiled_functions(functions: list[ca.Function], name: str) -> list[ca.Function]:
    """The functions compiled into one shared library (built unless cached), loaded.

    Parameters
    ----------
    functions : list of casadi.Function
        Functions with distinct names.
    name : str
        The library's base name.

    Returns
    -------
    list of casadi.Function
        ``casadi.external`` functions, same names, inputs and outputs.

    Raises
    ------
    CBackendError
        One line naming the cause: no compiler, a folder that is not writable, a
        compilation that fails, or a cached library that does not load.
    """
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        gen.add(f)
    code = gen.dump()
    cc = cbuild.compiler()
    out_dir = cbuild.cache_root() / "casadi" / library_key(code, cc)
    lib = out_dir / f"{name}.so"
    if not lib.exists():
        _build(code, cc, out_dir, lib)
    try:
        return [ca.external(f.name(), str(lib)) for f in functions]
    except RuntimeError as e:  # e.g. a library from another platform in a shared cache
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CBackendError(f"loading {lib} failed: {first}; delete it to rebuild") from None


def _build(code: str, cc: str, out_dir: Path, lib: Path) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        src = out_dir / f".{lib.stem}.{os.getpid()}.c"
        src.write_text(code)
    except OSError as e:
        raise CBackendError(f"cannot write the compiled-function folder {out_dir}: "
                            f"{e.strerror}; set CRANE_HINF_CACHE_DIR to a writable folder"
                            ) from None
    tmp = out_dir / f".{lib.name}.{os.getpid()}.tmp"
    cmd = [cc, *OPT_FLAGS, "-fPIC", "-shared", str(src), "-o", str(tmp), "-lm"]
    try:
        cbuild.compile_into(cmd, tmp, lib, f"compiling {lib.name}")
    finally:
        src.unlink(missing_ok=True)
