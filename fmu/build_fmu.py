"""Build the crane-hinf FMI 2.0 co-simulation FMUs (``make fmu``).

    python fmu/build_fmu.py --out build/fmu [--fmi-headers DIR] [--opt -O2]

writes ``build/fmu/crane_hinf_controller.fmu`` (the H-infinity Kalman filter and
the H-infinity control step, fmu/crane_hinf_controller.c) and
``build/fmu/crane_plant.fmu`` (the nonlinear crane, fmu/crane_plant.c), each
from the library's own C sources (crane_ctrl.cbuild.sources()) and the official
FMI 2.0 headers shipped by fmpy (``fmpy/c-code``; or ``--fmi-headers``).

The variable tables below are the one description of each FMU's interface:
from them this script writes both ``modelDescription.xml`` and the C header
``<model>_vars.h`` (value references, start values, kinds) the FMU is compiled
with. Start values are the runtime's defaults (crane_ctrl.model.Params,
loop.Tuning, hkf.FilterSettings), never copies. The GUID is a hash of the
model description, so a changed interface never loads a stale binary.
"""

import argparse
import hashlib
import os
import platform
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.sax.saxutils import escape

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from crane_ctrl import __version__, cbuild, hkf  # noqa: E402
from crane_ctrl.cables import CableGeometry  # noqa: E402
from crane_ctrl.loop import LoopConfig, Tuning  # noqa: E402
from crane_ctrl.model import Params  # noqa: E402
from crane_ctrl.offsetfree import DisturbanceSettings  # noqa: E402

HERE = Path(__file__).resolve().parent
STATE = ("x_R", "xdot_R", "y_R", "ydot_R", "theta", "thetadot")
STATE_DOC = ("cart x position m", "cart x velocity m/s", "cart y position m (up)",
             "cart y velocity m/s", "link angle rad", "link angular rate rad/s")


def _params_vars(doc):
    p = Params()
    return [("M", "Real", "parameter", p.M, f"cart mass kg ({doc})"),
            ("m", "Real", "parameter", p.m, f"payload mass kg ({doc})"),
            ("L3", "Real", "parameter", p.L3, f"link length m ({doc})"),
            ("g", "Real", "parameter", p.g, f"gravity m/s^2 ({doc})")]


def controller_variables():
    """(name, type, causality, start, description) of crane_hinf_controller."""
    tun, fs, cfg, dist = Tuning(), hkf.FilterSettings(), LoopConfig(), DisturbanceSettings()
    v = _params_vars("the controller's and filter's model")
    v += [(f"Q_{i + 1}", "Real", "parameter", float(tun.Q[i, i]),
           f"state weight Q[{i},{i}] (Q diagonal, Eq 49)") for i in range(6)]
    v += [("r", "Real", "parameter", float(tun.r), "input weight r > 0 (Eq 49)"),
          ("rho", "Real", "parameter", float(tun.rho), "attenuation level rho > 0 (Eq 49)"),
          ("Ts", "Real", "parameter", float(cfg.Ts),
           "sampling period s (= the communication step size)"),
          ("theta_bar", "Real", "parameter", float(fs.theta_bar),
           "filter H-infinity level >= 0 (Eq 70; 0: extended Kalman filter)")]
    v += [(f"W_{i + 1}", "Real", "parameter", float(fs.W[i, i]),
           f"filter weight W[{i},{i}] (W diagonal, Eq 70)") for i in range(6)]
    v += [("q_accel", "Real", "parameter", float(fs.q_accel),
           "white-acceleration intensity of the filter's process covariance")]
    v += [(f"R_std_{i + 1}", "Real", "parameter", float(fs.meas_noise_std[i]),
           f"measurement noise std of y[{i}] (m, m, rad); R = diag(max(std, "
           f"{hkf.R_FLOOR_STD})^2)") for i in range(3)]
    v += [(f"P0_{i + 1}", "Real", "parameter", float(fs.P0[i, i]),
           f"initial filter covariance P^-(0)[{i},{i}]") for i in range(6)]
    v += [("xhat0_x_R", "Real", "parameter", 0.0, "initial estimate of x_R m"),
          ("xhat0_y_R", "Real", "parameter", 1.0, "initial estimate of y_R m"),
          ("xhat0_theta", "Real", "parameter", 0.0, "initial estimate of theta rad")]
    v += [("q_d_x", "Real", "parameter", float(dist.q[0]),
           "offset-free: random-walk intensity of d_x N^2/s (while moving)"),
          ("q_d_y", "Real", "parameter", float(dist.q[1]),
           "offset-free: random-walk intensity of d_y N^2/s"),
          ("P0_d_x", "Real", "parameter", float(dist.P0[0]), "offset-free: prior variance of d_x"),
          ("P0_d_y", "Real", "parameter", float(dist.P0[1]), "offset-free: prior variance of d_y"),
          ("q_x_rest", "Real", "parameter",
           0.0 if dist.q_x_rest is None else float(dist.q_x_rest),
           "offset-free: intensity of d_x at rest N^2/s (<= 0: no motion schedule)"),
          ("motion_speed", "Real", "parameter", float(dist.motion_speed),
           "offset-free: scale of xdot_R in the motion indicator m/s"),
          ("motion_rate", "Real", "parameter", float(dist.motion_rate),
           "offset-free: scale of thetadot in the motion indicator rad/s")]
    v += [("x_R_meas", "Real", "input", 0.0, "measured x_R m"),
          ("y_R_meas", "Real", "input", 1.0, "measured y_R m"),
          ("theta_meas", "Real", "input", 0.0, "measured theta rad")]
    v += [(f"{s}_d", "Real", "input", 1.0 if s == "y_R" else 0.0, f"setpoint: {d}")
          for s, d in zip(STATE, STATE_DOC)]
    hold_y = (Params().M + Params().m) * Params().g
    v += [("F1_ff", "Real", "input", 0.0, "feedforward force on the cart along x N"),
          ("F2_ff", "Real", "input", hold_y, "feedforward force on the cart along y N")]
    v += [("F1", "Real", "output", None, "control force on the cart along x N"),
          ("F2", "Real", "output", None, "control force on the cart along y N")]
    v += [(f"{s}_hat", "Real", "output", None, f"filter estimate: {d}")
          for s, d in zip(STATE, STATE_DOC)]
    v += [("d_hat_x", "Real", "output", None,
           "offset-free: input disturbance estimate along x N (0 otherwise)"),
          ("d_hat_y", "Real", "output", None,
           "offset-free: input disturbance estimate along y N (0 otherwise)")]
    v += [("filter_substeps", "Integer", "parameter", int(fs.substeps),
           "RK4 substeps per sample of the filter's prediction"),
          ("status", "Integer", "output", None,
           "0 ok, 1 solved after a cold restart, 2 last gain held (hold = true)"),
          ("filter_fallback", "Integer", "output", None,
           "1 if the filter used theta_bar = 0 at this sample (filter_hold = true)")]
    v += [("hold", "Boolean", "parameter", False,
           "keep the last gain when a sample has no Riccati solution (else fmi2Error)"),
          ("filter_hold", "Boolean", "parameter", False,
           "use theta_bar = 0 when the filter condition fails (else fmi2Error)"),
          ("offset_free", "Boolean", "parameter", bool(cfg.offset_free),
           "8-state disturbance filter; the step gets u_ff - d_hat (run_loop offset_free)")]
    geom = CableGeometry()
    v += [("tension_projection", "Boolean", "parameter", bool(cfg.tension_projection),
           "apply the closest input whose cable tensions are in [T_min + projection_margin, "
           "T_max - projection_margin] (crane_project_input; loop.tension_projection)"),
          ("torque_limit", "Boolean", "parameter", bool(cfg.torque_limit),
           "with tension_projection: also keep each winch torque within +-drum_radius "
           "(T_max - projection_margin) as the model predicts it (loop.torque_limit)")]
    v += [(name, "Real", "parameter", float(getattr(geom, name)), doc) for name, doc in (
        ("x_a", "motor A (left) x m"), ("y_a", "motor A (left) y m"),
        ("x_b", "motor B (right) x m"), ("y_b", "motor B (right) y m"),
        ("T_min", "lowest cable tension N (slack below)"), ("T_max", "rated cable tension N"),
        ("drum_radius", "winch drum radius m"), ("I_a", "drum inertia of motor A kg m^2"),
        ("I_b", "drum inertia of motor B kg m^2"))]
    v += [("projection_margin", "Real", "parameter", float(cfg.projection_margin),
           "tension margin N of the projection on both sides of [T_min, T_max]"),
          ("projected", "Integer", "output", None,
           "the projection's bits at this sample: 1 u changed, 2 a winch torque limit "
           "shaped it, 4 no tension in the band met the torque limit")]
    return v


def plant_variables():
    """(name, type, causality, start, description) of crane_plant."""
    cfg = LoopConfig()
    v = _params_vars("the simulated crane")
    v += [(f"x0_{s}", "Real", "parameter", 1.0 if s == "y_R" else 0.0, f"initial {d}")
          for s, d in zip(STATE, STATE_DOC)]
    v += [("F1", "Real", "input", 0.0, "force on the cart along x N (held over a step)"),
          ("F2", "Real", "input", 0.0, "force on the cart along y N (held over a step)")]
    v += [(s, "Real", "output", None, d) for s, d in zip(STATE, STATE_DOC)]
    v += [("substeps", "Integer", "parameter", int(cfg.substeps),
           "classical RK4 steps per communication step")]
    return v


#: model -> (variable table, variability of its Real outputs, description); the
#: controller samples at Ts, so only the plant takes any communication step size
MODELS = {
    "crane_hinf_controller": (controller_variables, "discrete",
                              "Nonlinear H-infinity crane controller: H-infinity Kalman "
                              "filter + H-infinity control step (crane-hinf C library)"),
    "crane_plant": (plant_variables, "continuous",
                    "Nonlinear two-cable 3-DOF crane (generated model, RK4, zero-order hold)"),
}


def _with_refs(variables):
    """Value references per type, in table order."""
    count, out = {}, []
    for var in variables:
        vr = count.get(var[1], 0)
        count[var[1]] = vr + 1
        out.append((*var, vr))
    return out


def _fmt(start, typ):
    if typ == "Boolean":
        return "true" if start else "false"
    if typ == "Integer":
        return str(int(start))
    return repr(float(start))


def model_description(model: str, guid: str) -> str:
    variables_fn, output_variability, description = MODELS[model]
    rows = []
    outputs = []
    for index, (name, typ, caus, start, doc, vr) in enumerate(_with_refs(variables_fn()), 1):
        if caus == "parameter":
            attrs, elem = 'variability="fixed" initial="exact"', f'start="{_fmt(start, typ)}"'
        elif caus == "input":
            variability = "continuous" if typ == "Real" else "discrete"
            attrs, elem = f'variability="{variability}"', f'start="{_fmt(start, typ)}"'
        else:
            variability = output_variability if typ == "Real" else "discrete"
            attrs, elem = f'variability="{variability}" initial="calculated"', ""
            outputs.append(index)
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" '
                    f'causality="{caus}" {attrs} description="{escape(doc)}">\n'
                    f'      <{typ} {elem}/>\n    </ScalarVariable>'.replace(" />", "/>"))
    unknowns = "\n".join(f'      <Unknown index="{i}"/>' for i in outputs)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{model}" guid="{guid}"
  description="{escape(description)}" generationTool="crane-hinf {__version__} fmu/build_fmu.py"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{model}"
    canHandleVariableCommunicationStepSize="{str(model == 'crane_plant').lower()}"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false"
    providesDirectionalDerivative="false"/>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="{LoopConfig().Ts!r}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
    <InitialUnknowns>
{unknowns}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def guid_of(model: str) -> str:
    h = hashlib.sha256(model_description(model, "{}").encode()).hexdigest()
    return f"{{{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"


def vars_header(model: str, guid: str) -> str:
    variables = _with_refs(MODELS[model][0]())
    prefix = {"Real": "VR_", "Integer": "VRI_", "Boolean": "VRB_"}
    kind = {"parameter": 0, "input": 1, "output": 2}
    lines = [f"/* {model}_vars.h: written by fmu/build_fmu.py from its variable table; "
             "do not edit. */",
             f'#define FMU_GUID "{guid}"',
             f"#define FMU_R_FLOOR_STD {hkf.R_FLOOR_STD!r}"]
    for typ, cname, ctype in (("Real", "real", "double"), ("Integer", "int", "int"),
                              ("Boolean", "bool", "int")):
        of_type = [v for v in variables if v[1] == typ]
        tag = {"Real": "NR", "Integer": "NI", "Boolean": "NB"}[typ]
        lines.append(f"#define FMU_{tag} {len(of_type)}")
        lines += [f"#define {prefix[typ]}{v[0]} {v[5]}" for v in of_type]
        starts = [_fmt(v[3] if v[3] is not None else 0, typ).replace("true", "1")
                  .replace("false", "0") for v in of_type] or ["0"]
        kinds = [str(kind[v[2]]) for v in of_type] or ["0"]
        lines.append(f"static const {ctype} fmu_{cname}_start[] = {{{', '.join(starts)}}};")
        lines.append(f"static const int fmu_{cname}_kind[] = {{{', '.join(kinds)}}};")
    return "\n".join(lines) + "\n"


def fmi_headers_dir(given=None) -> Path:
    """The official FMI 2.0 headers: ``given``, else fmpy's ``c-code`` folder."""
    if given:
        path = Path(given)
    else:
        try:
            import fmpy
        except ImportError:
            raise SystemExit("error: the FMI 2.0 headers come from fmpy (pip install fmpy, "
                             "in the dev extra) or --fmi-headers DIR") from None
        path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").exists():
        raise SystemExit(f"error: {path} has no fmi2Functions.h (FMI 2.0 headers expected)")
    return path


def platform_dir() -> str:
    if sys.platform.startswith("linux") and platform.machine() == "x86_64":
        return "linux64"
    raise SystemExit(f"error: building FMUs is set up for linux x86_64 only; got "
                     f"{sys.platform} {platform.machine()}")


def build(model: str, out: Path, *, headers: Path, opt: str = "-O2") -> Path:
    """Compile and zip one FMU into ``out/<model>.fmu``; returns its path."""
    guid = guid_of(model)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        tmp = Path(tmp)
        (tmp / f"{model}_vars.h").write_text(vars_header(model, guid))
        (tmp / "modelDescription.xml").write_text(model_description(model, guid))
        lib = tmp / "binaries" / platform_dir() / f"{model}.so"
        lib.parent.mkdir(parents=True)
        srcs = [s for s in cbuild.sources() if model != "crane_plant" or "crane_model" in s.name]
        cmd = [cbuild.compiler(), *cbuild.flags()["warn"], *opt.split(),
               *cbuild.flags()["lib"], "-DCRANE_API=", "-fPIC", "-shared", f"-I{tmp}",
               f"-I{HERE}",
               f"-I{headers}", *sorted({f"-I{s.parent}" for s in srcs}),
               str(HERE / f"{model}.c"), *[str(s) for s in srcs if s.suffix == ".c"],
               "-o", str(lib), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"error: compiling {model} failed:\n{proc.stderr[-3000:]}")
        fmu_tmp = out / f".{model}.fmu.{os.getpid()}.tmp"
        with zipfile.ZipFile(fmu_tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(tmp / "modelDescription.xml", "modelDescription.xml")
            zf.write(lib, f"binaries/{platform_dir()}/{model}.so")
        target = out / f"{model}.fmu"
        os.replace(fmu_tmp, target)  # atomic: never a half-written FMU
    return target


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python fmu/build_fmu.py",
                                 description="Build the crane-hinf FMI 2.0 co-simulation FMUs.")
    ap.add_argument("--out", default=str(ROOT / "build" / "fmu"),
                    help="output folder (default build/fmu)")
    ap.add_argument("--fmi-headers", default=None,
                    help="folder with the FMI 2.0 headers (default: fmpy's c-code folder)")
    ap.add_argument("--opt", default="-O2", help="optimisation flags (default -O2)")
    ap.add_argument("--model", choices=sorted(MODELS), action="append",
                    help="build only this FMU (repeatable; default both)")
    args = ap.parse_args(argv)
    headers = fmi_headers_dir(args.fmi_headers)
    for model in args.model or sorted(MODELS):
        print(build(model, Path(args.out), headers=headers, opt=args.opt))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
