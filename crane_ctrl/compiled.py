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


#: The fast control path's step and filter (crane_ctrl.fast, crane_ctrl.hkf): -O3
#: vectorises the C LU of the fused step (~25 % fewer instructions per step than -O1,
#: valgrind/callgrind); no contraction into fused multiply-adds, so that the compiled
#: SX functions do the same IEEE operations as CasADi's VM whatever the compiler targets.
FAST_OPT_FLAGS = ("-O3", "-ffp-contract=off")


def library_key(code: str, cc: str, opt_flags=OPT_FLAGS) -> str:
    """Hash of the generated code, the compiler's identity and the flags."""
    h = hashlib.sha256(code.encode())
    h.update(b"\0" + cbuild._compiler_identity(cc).encode() + b"\0" + " ".join(opt_flags).encode())
    return h.hexdigest()[:16]


def compiled_functions(functions: list[ca.Function], name: str,
                       opt_flags=OPT_FLAGS) -> list[ca.Function]:
    """The functions compiled into one shared library (built unless cached), loaded.

    Parameters
    ----------
    functions : list of casadi.Function
        Functions with distinct names.
    name : str
        The library's base name.
    opt_flags : tuple of str, default OPT_FLAGS
        The compiler's optimisation flags (part of the cache key).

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
    out_dir = cbuild.cache_root() / "casadi" / library_key(code, cc, opt_flags)
    lib = out_dir / f"{name}.so"
    if not lib.exists():
        _build(code, cc, out_dir, lib, opt_flags)
    try:
        return [ca.external(f.name(), str(lib)) for f in functions]
    except RuntimeError as e:  # e.g. a library from another platform in a shared cache
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CBackendError(f"loading {lib} failed: {first}; delete it to rebuild") from None


def _build(code: str, cc: str, out_dir: Path, lib: Path, opt_flags) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        src = out_dir / f".{lib.stem}.{os.getpid()}.c"
        src.write_text(code)
    except OSError as e:
        raise CBackendError(f"cannot write the compiled-function folder {out_dir}: "
                            f"{e.strerror}; set CRANE_HINF_CACHE_DIR to a writable folder"
                            ) from None
    tmp = out_dir / f".{lib.name}.{os.getpid()}.tmp"
    cmd = [cc, *opt_flags, "-fPIC", "-shared", str(src), "-o", str(tmp), "-lm"]
    try:
        cbuild.compile_into(cmd, tmp, lib, f"compiling {lib.name}")
    finally:
        src.unlink(missing_ok=True)
