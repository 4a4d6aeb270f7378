"""Driving an FMU step by step through FMPy's FMI 2.0 API, and comparing what it gives with a run."""

from __future__ import annotations

import ctypes

import fmpy
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

from sgcmg.cli import main
from sgcmg.sim.scenarios import Scenario

#: Six outputs a system engineer reads first, and the rest of the plant's.
MAIN = ("gimbal_angle", "gimbal_rate", "motor_speed", "i_q", "flexspline_torque", "output_torque")
PLANT = MAIN + ("motor_angle", "i_d", "twist", "bearing_friction", "mesh_friction", "dahl_torque", "motor_friction")


class Session:
    """One FMU instance driven step by step through FMPy's FMI 2.0 API, its log kept."""

    def __init__(self, path, parameters=None, start_time=0.0, initialise=True):
        self.md = read_model_description(path)
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        # FMPy's proxy formats the message as a printf string, as C importers do.
        addLoggerProxy(ctypes.byref(self._callbacks))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(path),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="servo")
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        for name, value in (parameters or {}).items():
            self.set(name, value)
        self.t = start_time
        if initialise:
            self.fmu.exitInitializationMode()

    def _logger(self, env, instance, status, category, message):
        self.log.append((status, message.decode("utf-8")))

    def messages(self):
        return " | ".join(m for _, m in self.log)

    def set(self, name, value):
        v = self.var[name]
        setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                  "String": self.fmu.setString}[v.type]
        setter([v.valueReference], [value])

    def get(self, names):
        return self.fmu.getReal([self.var[n].valueReference for n in names])

    def step(self, size, **inputs):
        for name, value in inputs.items():
            self.set(name, value)
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=size)
        self.t += size


def drive(session, p, duration, base=(0.0, 0.0, 0.0), names=PLANT):
    """Step ``session`` at the speed-loop period through ``duration`` s, each step holding the scenario's
    command at its start (the run's sample); returns float[n_steps + 1, len(names)] from t = 0."""
    sc = Scenario.from_params(p.scenario)
    rate = p.control.current_loop_rate
    speed_div = round(rate / p.control.speed_loop_rate)
    n = round(duration * p.control.speed_loop_rate)
    rows = [session.get(names)]
    for k in range(n):
        t_run = k * speed_div * (1.0 / rate)  # the run's time of this speed sample, tick · dt, to the bit
        cmd = float(sc.command(np.array([t_run]))[0])
        session.step(speed_div / rate, gimbal_rate_cmd=cmd, base_rate_x=base[0], base_rate_y=base[1],
                     base_rate_z=base[2])
        rows.append(session.get(names))
    return np.array(rows)


def compare(rows, run, names, every):
    """Largest relative difference per signal between FMU rows (one per communication step, every
    ``every``-th a run sample) and the run's saved samples."""
    m = min(len(run.t), (len(rows) - 1) // every + 1)
    out = {}
    for j, name in enumerate(names):
        want = run[name][:m]
        got = rows[: m * every: every, j]
        scale = np.max(np.abs(want))
        out[name] = float(np.max(np.abs(got - want)) / scale) if scale > 0 else float(np.max(np.abs(got)))
    return out


def build_presets(folder, *options) -> dict:
    """The two presets built into ``folder`` through the command line (``sgcmg fmu`` with ``options``)."""
    out = {}
    for name in ("seed-harmonic", "seed-direct"):
        path = folder / f"{name}.fmu"
        assert main(["fmu", *options, "--preset", name, "--out", str(path)]) == 0
        out[name] = path
    return out
