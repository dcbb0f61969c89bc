"""Close the loop with the two FMUs of `make fmu` and nothing else: fmpy as the FMI
master, crane_plant.fmu as the crane, crane_hinf_controller.fmu as the controller
(offset-free, as the runtime's default). Prints the state every second.

    make fmu && .venv/bin/python examples/fmu_closed_loop.py [build/fmu]

Co-simulation order per communication step t_k (the controller has direct
feedthrough): read the plant's outputs, set the controller's measured inputs,
read F1, F2, set them on the plant, then fmi2DoStep both from t_k to t_k + Ts.
"""

import sys
from pathlib import Path

import fmpy
from fmpy.fmi2 import FMU2Slave

STATE = ("x_R", "xdot_R", "y_R", "ydot_R", "theta", "thetadot")


def open_slave(path, name, params):
    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    for key, value in params.items():
        {"Real": slave.setReal, "Integer": slave.setInteger,
         "Boolean": slave.setBoolean}[types[key]]([vr[key]], [value])
    slave.exitInitializationMode()
    return slave, vr


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    folder = Path(argv[0] if argv else "build/fmu")
    for name in ("crane_plant.fmu", "crane_hinf_controller.fmu"):
        if not (folder / name).exists():
            raise SystemExit(f"error: {folder / name} not found; run `make fmu` first")
    Ts, duration = 0.01, 10.0
    plant, pv = open_slave(folder / "crane_plant.fmu", "plant", {"M": 1.3})  # heavier cart
    ctrl, cv = open_slave(folder / "crane_hinf_controller.fmu", "controller", {"Ts": Ts})
    # setpoint (0.5, 1.2) m at rest; feedforward = the model's holding force (M + m) g
    ctrl.setReal([cv[f"{s}_d"] for s in STATE], [0.5, 0.0, 1.2, 0.0, 0.0, 0.0])
    ctrl.setReal([cv["F1_ff"], cv["F2_ff"]], [0.0, 20.0])
    print("# t x_R y_R theta F1 F2 d_hat_y")
    for k in range(int(round(duration / Ts)) + 1):
        t = k * Ts
        x = plant.getReal([pv[s] for s in STATE])
        ctrl.setReal([cv["x_R_meas"], cv["y_R_meas"], cv["theta_meas"]], [x[0], x[2], x[4]])
        F1, F2, d_y = ctrl.getReal([cv["F1"], cv["F2"], cv["d_hat_y"]])
        if k % 100 == 0:
            print(f"{t:.2f} {x[0]:.6f} {x[2]:.6f} {x[4]:.6f} {F1:.4f} {F2:.4f} {d_y:.4f}")
        if k * Ts >= duration:
            break
        plant.setReal([pv["F1"], pv["F2"]], [F1, F2])
        ctrl.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)
    for slave in (ctrl, plant):
        slave.terminate()
        slave.freeInstance()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
