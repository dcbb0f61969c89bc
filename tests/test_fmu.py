"""The FMI 2.0 co-simulation FMUs (fmu/build_fmu.py, make fmu), loaded by fmpy, an
independent FMI implementation: validation, the controller FMU in closed loop with
the Python plant against run_loop with the C backend, the controller and plant
FMUs together, and the FMU's error handling."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crane_ctrl import hkf
from crane_ctrl.fast import FastPlant
from crane_ctrl.loop import LoopConfig, run_loop
from crane_ctrl.model import Params, holding_input

fmpy = pytest.importorskip("fmpy", reason="fmpy not installed (pip install fmpy; dev extra)")
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler to build the FMUs")

X0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
X_D = np.array([0.5, 0.0, 1.2, 0.0, 0.0, 0.0])
DURATION = 2.0


class Setpoint:
    """A constant setpoint with the holding feedforward (run_loop's reference protocol)."""

    def __init__(self, x_d, params):
        self.x_d, self.u_d = np.array(x_d), holding_input(x_d, params)

    def at(self, t):
        return self.x_d, self.u_d


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmu")
    proc = subprocess.run([sys.executable, str(ROOT / "fmu" / "build_fmu.py"), "--out",
                           str(out), "--opt=-O1"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return {name: out / f"{name}.fmu" for name in ("crane_hinf_controller", "crane_plant")}


class Slave:
    """An fmpy FMU2Slave with value references by name."""

    def __init__(self, path, name, **params):
        md = fmpy.read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**params)
        self.fmu.exitInitializationMode()

    def set(self, **values):
        for name, value in values.items():
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean}[self.types[name]]
            setter([self.vr[name]], [value])

    def real(self, *names):
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


STATE = ("x_R", "xdot_R", "y_R", "ydot_R", "theta", "thetadot")
SETPOINT = tuple(f"{s}_d" for s in STATE)


def test_fmus_pass_fmpy_validation(fmus):
    for path in fmus.values():
        assert validate_fmu(str(path)) == [], path.name


@pytest.mark.parametrize("offset_free", [False, True])
def test_controller_fmu_with_the_python_plant_equals_run_loop_c(fmus, offset_free):
    """Measurement noise from the same seeded generator, the same plant (30 % heavier
    cart than the model, so the offset-free filter has a disturbance to find): u, x
    (and d_hat) of the FMU loop equal run_loop(backend="c") to 1e-9."""
    params = Params()
    cfg = LoopConfig(backend="c", offset_free=offset_free, duration=DURATION)
    ref = Setpoint(X_D, params)
    plant_params = Params(M=1.3)
    res = run_loop(ref, X0, params=params, plant_params=plant_params, config=cfg, seed=7)
    assert not res.riccati_failures and not res.filter_fallbacks

    ctrl = Slave(fmus["crane_hinf_controller"], "ctrl", offset_free=offset_free)
    plant = FastPlant(plant_params, Ts=cfg.Ts, substeps=cfg.substeps)
    rng = np.random.default_rng(7)
    std = hkf.FilterSettings().meas_noise_std
    x = X0.copy()
    U, X, D = [], [], []
    for k in range(cfg.n_samples):
        y = hkf.measure(x, rng, std)
        x_d, u_ff = ref.at(k * cfg.Ts)
        ctrl.set(x_R_meas=y[0], y_R_meas=y[1], theta_meas=y[2], F1_ff=u_ff[0], F2_ff=u_ff[1],
                 **dict(zip(SETPOINT, x_d)))
        u = ctrl.real("F1", "F2")
        assert ctrl.fmu.getInteger([ctrl.vr["status"]]) == [0]
        U.append(u)
        X.append(x)
        D.append(ctrl.real("d_hat_x", "d_hat_y"))
        x = plant.step(x, u)
        ctrl.fmu.doStep(currentCommunicationPoint=k * cfg.Ts, communicationStepSize=cfg.Ts)
    ctrl.close()
    assert np.max(np.abs(np.array(U) - res.u)) <= 1e-9
    assert np.max(np.abs(np.array(X) - res.x)) <= 1e-9
    assert res.x[-1, 0] > 0.4  # it did move the crane (toward x_R = 0.5 m)
    if offset_free:
        np.testing.assert_allclose(np.array(D), res.extra["d_hat"], rtol=0, atol=1e-9)
        assert abs(res.extra["d_hat"][-1, 1]) > 1.0  # the heavier cart's weight, found
    else:
        assert not np.any(np.array(D))


def test_controller_and_plant_fmus_close_the_loop_without_python_model(fmus):
    """Two FMUs, no Python plant: with exact measurements (R_std = 0) the loop equals
    run_loop with the C backend and meas_noise_std = 0 to 1e-9."""
    params = Params()
    cfg = LoopConfig(backend="c", offset_free=False, duration=DURATION)
    fs = hkf.FilterSettings(meas_noise_std=(0.0, 0.0, 0.0))
    ref = Setpoint(X_D, params)
    res = run_loop(ref, X0, params=params, config=cfg, filter_settings=fs)
    ctrl = Slave(fmus["crane_hinf_controller"], "ctrl", R_std_1=0.0, R_std_2=0.0,
                 R_std_3=0.0, offset_free=False)
    plant = Slave(fmus["crane_plant"], "plant", **dict(zip((f"x0_{s}" for s in STATE), X0)))
    x_d, u_ff = ref.at(0.0)
    ctrl.set(F1_ff=u_ff[0], F2_ff=u_ff[1], **dict(zip(SETPOINT, x_d)))
    U = []
    for k in range(cfg.n_samples):
        x = plant.real(*STATE)
        ctrl.set(x_R_meas=x[0], y_R_meas=x[2], theta_meas=x[4])
        u = ctrl.real("F1", "F2")
        plant.set(F1=u[0], F2=u[1])
        U.append(u)
        t = k * cfg.Ts
        ctrl.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=cfg.Ts)
        plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=cfg.Ts)
    x_final = plant.real(*STATE)
    ctrl.close()
    plant.close()
    assert np.max(np.abs(np.array(U) - res.u)) <= 1e-9
    assert np.max(np.abs(x_final - res.x_final)) <= 1e-9


def test_controller_fmu_rejects_misuse(fmus):
    """Reading outputs twice does not advance the filter; a wrong step size, a
    parameter set in step mode and a wrong GUID are errors, not silent."""
    ctrl = Slave(fmus["crane_hinf_controller"], "ctrl")
    u1 = ctrl.real("F1", "F2")
    assert np.array_equal(ctrl.real("F1", "F2"), u1)
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        ctrl.set(rho=5.0)  # a fixed parameter after initialisation
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        ctrl.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.02)
    ctrl.fmu.freeInstance()
    md = fmpy.read_model_description(str(fmus["crane_hinf_controller"]))
    bad = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}",
                    unzipDirectory=fmpy.extract(str(fmus["crane_hinf_controller"])),
                    modelIdentifier=md.coSimulation.modelIdentifier)
    with pytest.raises(Exception, match="[Ff]ailed to instantiate"):
        bad.instantiate()


@pytest.mark.parametrize("name,torque_limit", [("s3_down_left", False),
                                               ("s4_long_diagonal", True)])
def test_controller_fmu_projects_like_run_loop(fmus, name, torque_limit):
    """The FMU's tension projection (on by default, as loop.tension_projection) and its
    winch torque limit: on setpoint steps where they act (s3 asks a cable to push, s4
    the right winch for 7.5 N m), u and the projected samples of the FMU loop equal
    run_loop(backend="c")'s, offset-free, with the filter's estimate."""
    from crane_ctrl import scenarios

    sc = scenarios.get([name])[0]
    params = Params()
    cfg = LoopConfig(backend="c", duration=DURATION, torque_limit=torque_limit)
    ref = Setpoint([sc.target[0], 0.0, sc.target[1], 0.0, 0.0, 0.0], params)
    x0 = sc.x0()
    res = run_loop(ref, x0, params=params, config=cfg, seed=7)
    ctrl = Slave(fmus["crane_hinf_controller"], "ctrl", torque_limit=torque_limit,
                 xhat0_x_R=x0[0], xhat0_y_R=x0[2], xhat0_theta=x0[4])
    plant = FastPlant(params, Ts=cfg.Ts, substeps=cfg.substeps)
    rng = np.random.default_rng(7)
    std = hkf.FilterSettings().meas_noise_std
    x, U, bits = x0.copy(), [], []
    for k in range(cfg.n_samples):
        y = hkf.measure(x, rng, std)
        x_d, u_ff = ref.at(k * cfg.Ts)
        ctrl.set(x_R_meas=y[0], y_R_meas=y[1], theta_meas=y[2], F1_ff=u_ff[0], F2_ff=u_ff[1],
                 **dict(zip(SETPOINT, x_d)))
        u = ctrl.real("F1", "F2")
        U.append(u)
        bits.append(ctrl.fmu.getInteger([ctrl.vr["projected"]])[0])
        x = plant.step(x, u)
        ctrl.fmu.doStep(currentCommunicationPoint=k * cfg.Ts, communicationStepSize=cfg.Ts)
    ctrl.close()
    bits = np.array(bits)
    assert np.max(np.abs(np.array(U) - res.u)) <= 1e-9
    np.testing.assert_array_equal(np.nonzero(bits & 1)[0], res.extra["tension_projected"])
    assert res.extra["tension_projected"].size >= 1
    if torque_limit:
        np.testing.assert_array_equal(np.nonzero(bits & 2)[0], res.extra["torque_limited"])
        assert res.extra["torque_limited"].size >= 1
    else:
        assert not np.any(bits & 6)


@pytest.mark.parametrize("params", [{"tension_projection": False, "torque_limit": True},
                                    {"torque_limit": True, "drum_radius": 0.0},
                                    {"projection_margin": 60.0}, {"T_min": -1.0}])
def test_controller_fmu_rejects_bad_cable_parameters(fmus, params):
    """Cable parameters out of range fail the initialisation (fmi2Error), not a run."""
    with pytest.raises(Exception, match=r"status 3 \(error\)"):
        Slave(fmus["crane_hinf_controller"], "ctrl", **params)
