"""Turn the derived SymPy model into CasADi Functions, C source and a manifest.

All generated artifacts go to one folder (``generated/`` by default). The
translation SymPy -> CasADi SX goes through ``sympy.lambdify`` with a module
map of CasADi's elementwise functions, after SymPy's common-subexpression
elimination, so the CasADi graphs stay small.
"""

import hashlib
import json
import platform
import re
import sys
from pathlib import Path

import casadi as ca
import sympy as sp

from .flatness import ORDER, flat_maps
from .lagrange import derive
from .symbols import INPUT, PARAMS, STATE

GENERATED_BY = "python -m derive"
CASADI_MODULES = [
    {"sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "atan2": ca.atan2, "sqrt": ca.sqrt,
     "Abs": ca.fabs, "exp": ca.exp, "log": ca.log},
    "math",
]


class FreeSymbolError(ValueError):
    """An output depends on a symbol that is not one of the function's inputs."""


def to_casadi(name, inputs, outputs, in_names, out_names):
    """Build ``ca.Function(name, ...)`` from SymPy matrices.

    ``inputs``: list of SymPy matrices of symbols; ``outputs``: list of SymPy
    matrices. Raises FreeSymbolError naming any symbol that is not an input.
    """
    allowed = set().union(*(set(i) for i in inputs))
    for oname, out in zip(out_names, outputs):
        free = sorted(str(s) for s in sp.Matrix(out).free_symbols - allowed)
        if free:
            raise FreeSymbolError(
                f"{name}: output {oname!r} has free symbols {free} that are not inputs"
            )
    sx_in = [ca.SX.sym(n, *sp.Matrix(i).shape) for n, i in zip(in_names, inputs)]
    flat_syms = [s for i in inputs for s in sp.Matrix(i)]  # row-major, as flat_sx
    flat_sx = []
    for sx, i in zip(sx_in, inputs):
        rows, cols = sp.Matrix(i).shape
        flat_sx += [sx[r, c] for r in range(rows) for c in range(cols)]
    results = []
    for out in outputs:
        out = sp.Matrix(out)
        fn = sp.lambdify(flat_syms, list(out), modules=CASADI_MODULES, cse=True)
        vals = fn(*flat_sx)
        mat = ca.SX(out.rows, out.cols)
        for k, v in enumerate(vals):
            mat[k // out.cols, k % out.cols] = v
        results.append(ca.densify(mat))
    return ca.Function(name, sx_in, results, in_names, out_names)


def build_functions():
    """All generated model functions, in the order they appear in the C file."""
    d = derive()
    fm = flat_maps()
    x, u, p = STATE, INPUT, PARAMS
    funcs = [
        to_casadi("xdot", [x, u, p], [d.xdot], ["x", "u", "p"], ["xdot"]),
        to_casadi("f", [x, p], [d.f], ["x", "p"], ["f"]),
        to_casadi("g", [x, p], [d.g], ["x", "p"], ["g"]),
        to_casadi("linearize", [x, u, p], [d.A, d.B], ["x", "u", "p"], ["A", "B"]),
        to_casadi("mass_matrix", [x, p], [d.mass_matrix], ["x", "p"], ["M"]),
        to_casadi("energy", [x, p], [sp.Matrix([d.energy])], ["x", "p"], ["E"]),
        to_casadi("flat_state", [fm.jet, p], [fm.state], ["Y", "p"], ["x"]),
        to_casadi("flat_input", [fm.jet, p], [fm.input], ["Y", "p"], ["u"]),
    ]
    # One classical RK4 step of the plant with zero-order hold on u; the runtime
    # and the C example call it with substeps (error checked in the tests).
    xs, us, ps, h = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("p", 4), ca.SX.sym("h")
    rhs = funcs[0]
    k1 = rhs(xs, us, ps)
    k2 = rhs(xs + h / 2 * k1, us, ps)
    k3 = rhs(xs + h / 2 * k2, us, ps)
    k4 = rhs(xs + h * k3, us, ps)
    x_next = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    funcs.append(ca.Function("rk4_step", [xs, us, ps, h], [x_next],
                             ["x", "u", "p", "h"], ["x_next"]))
    return funcs


# What the C header says about each array (length, order, units).
ARRAY_DOCS = {
    "x": "state, 6: [x_R m, xdot_R m/s, y_R m (up), ydot_R m/s, theta rad, thetadot rad/s]",
    "u": "input, 2: [F1 N (force on the cart along x), F2 N (along y)]",
    "p": "parameters, 4: [M kg (cart), m kg (payload), L3 m (link), g m/s^2]",
    "h": "scalar, integration step s",
    "Y": "flat-output jet, 2x5 column-major: column k = k-th time derivative of "
         "(x_p, y_p), the payload position, in m/s^k; i.e. [x_p, y_p, x_p', y_p', ...]",
    "xdot": "6: time derivative of x",
    "f": "6: drift f(x) of xdot = f(x) + g(x) u",
    "g": "6x2 column-major: input matrix g(x)",
    "A": "6x6 column-major: d(f + g u)/dx at (x, u) (paper Eq 33)",
    "B": "6x2 column-major: g(x) (paper Eq 34)",
    "M": "3x3 column-major: mass matrix M(q), q = [x_R, y_R, theta]",
    "E": "1: total energy K + P in J",
    "x_next": "6: state after one RK4 step of length h with u held",
}


_FUNC_DEF = re.compile(r"^(?:static |CASADI_SYMBOL_EXPORT )[\w\s\*]*?\b\w+\(([^)]*)\) \{$")


def silence_unused_parameters(c_source: str) -> str:
    """Mark every parameter of every generated C function as used.

    CasADi's generated functions share one signature and leave some of its
    parameters (work arrays, memory index) unused, which `-Wextra -Werror`
    rejects; `(void)name;` is the standard C idiom and changes no code.
    """
    out = []
    for line in c_source.splitlines(keepends=True):
        out.append(line)
        match = _FUNC_DEF.match(line.rstrip("\n"))
        if match and match.group(1).strip() not in ("", "void"):
            names = [arg.replace("*", " ").split()[-1] for arg in match.group(1).split(",")]
            out.append("  " + " ".join(f"(void){n};" for n in names) + "\n")
    return "".join(out)


def inputs_sha256() -> str:
    """Hash of the generator's inputs: every .py file of derive/ and its subpackages
    (derive/crosscheck/), by path relative to derive/ and content."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py"), key=lambda p: p.relative_to(root).as_posix()):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def header_banner(source, comment="//"):
    return (
        f"{comment} GENERATED FILE - DO NOT EDIT.\n"
        f"{comment} Made by `{GENERATED_BY}` (make derive) from {source}.\n"
        f"{comment} Inputs (the .py files of derive/) sha256: {inputs_sha256()}\n"
    )


def c_header_doc(funcs):
    lines = [
        "/*",
        " * crane_model: the two-cable 3-DOF crane model, generated by CasADi's code",
        " * generator from the SymPy derivation in derive/. GENERATED FILE - DO NOT EDIT;",
        f" * regenerate with `{GENERATED_BY}` (make derive).",
        f" * Inputs (the .py files of derive/) sha256: {inputs_sha256()}",
        " *",
        " * Calling convention (CasADi): int NAME(const casadi_real** arg,",
        " *   casadi_real** res, casadi_int* iw, casadi_real* w, int mem);",
        " * arg[i] / res[i] point to dense arrays, matrices column-major. Work sizes from",
        " * NAME_work(); these functions need no work arrays beyond those (sz_w, sz_iw).",
        " * They return 0 on success. No heap allocation, no global mutable state.",
        " *",
        " * Functions and arrays:",
    ]
    for f in funcs:
        ins = ", ".join(f.name_in())
        outs = ", ".join(f.name_out())
        lines.append(f" *   crane_{f.name()}({ins}) -> ({outs})")
    lines.append(" *")
    for k, v in ARRAY_DOCS.items():
        lines.append(f" *   {k:7s} {v}")
    lines.append(" */")
    return "\n".join(lines) + "\n"


def sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_all(out: Path, extra_writers=()):
    """Write every artifact into ``out`` (created if needed)."""
    out = Path(out)
    for sub in ("casadi", "c"):  # no stale artifacts from an earlier run
        (out / sub).mkdir(parents=True, exist_ok=True)
        for old in (out / sub).iterdir():
            if old.is_file():
                old.unlink()
    funcs = build_functions()
    for f in funcs:
        f.save(str(out / "casadi" / f"{f.name()}.casadi"))

    cg = ca.CodeGenerator("crane_model.c", {"with_header": True, "casadi_int": "int"})
    for f in funcs:
        # C symbols get a crane_ prefix: a bare `f` or `g` would collide in firmware.
        cg.add(ca.Function(f"crane_{f.name()}", f.sx_in() if f.is_a("SXFunction") else
                           f.mx_in(), f.call(f.sx_in() if f.is_a("SXFunction") else
                                             f.mx_in()), f.name_in(), f.name_out()))
    cg.generate(str(out / "c") + "/")
    c_path, h_path = out / "c" / "crane_model.c", out / "c" / "crane_model.h"
    c_path.write_text(header_banner("derive/codegen.py")
                      + silence_unused_parameters(c_path.read_text()))
    h_path.write_text(c_header_doc(funcs) + h_path.read_text())

    (out / "__init__.py").write_text(
        header_banner("derive/codegen.py", "#")
        + '"""Generated model artifacts (read by crane_ctrl.model)."""\n'
    )
    (out / "README.md").write_text(
        "# generated/\n\n"
        f"Everything here is written by `{GENERATED_BY}` (`make derive`): do not edit.\n"
        f"Inputs (the .py files of derive/) sha256: {inputs_sha256()}.\n"
        "`make check-generated` regenerates into a temporary folder and diffs.\n\n"
        "- `casadi/*.casadi`: serialized CasADi Functions (`Function.save`); the\n"
        "  format is tied to the CasADi version recorded in `MANIFEST.json`.\n"
        "- `c/crane_model.c`, `c/crane_model.h`: the same functions as C99.\n"
        "- `crosscheck.md`, `crosscheck.json`: the paper checked against the derivation.\n"
        "- `MANIFEST.json`: sha256 of every file, tool versions, the command.\n"
    )
    for writer in extra_writers:
        writer(out)

    files = sorted(
        p.relative_to(out).as_posix() for p in out.rglob("*")
        if p.is_file() and p.name != "MANIFEST.json" and "__pycache__" not in p.parts
    )
    manifest = {
        "generated_by": GENERATED_BY,
        "inputs_sha256": inputs_sha256(),
        "note": "GENERATED FILE - DO NOT EDIT",
        "versions": {
            "python": platform.python_version(),
            "sympy": sp.__version__,
            "casadi": ca.__version__,
        },
        "functions": {
            f.name(): {"inputs": f.name_in(), "outputs": f.name_out(),
                       "input_shapes": [list(f.size_in(i)) for i in range(f.n_in())],
                       "output_shapes": [list(f.size_out(i)) for i in range(f.n_out())]}
            for f in funcs
        },
        "flat_output": {"name": "payload position (x_p, y_p)", "order": ORDER},
        "files": {name: sha256(out / name) for name in files},
    }
    (out / "MANIFEST.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return funcs


def check_versions(manifest_path: Path):
    """Warn (stderr) when installed tool versions differ from the manifest's."""
    if not manifest_path.exists():
        return
    want = json.loads(manifest_path.read_text()).get("versions", {})
    have = {"sympy": sp.__version__, "casadi": ca.__version__}
    for tool, version in have.items():
        if want.get(tool) not in (None, version):
            print(f"warning: {tool} {version} installed, generated/ was made with "
                  f"{want[tool]}: output will not be byte-identical", file=sys.stderr)
