"""The servo's FMU in FMPy: the seed's sine through the FMU against ``sgcmg run``.

Build the FMU (the native unit; ``--python`` for the pythonfmu one), then run this script
(it writes the figure and prints the timings and the largest differences):

    sgcmg fmu --preset seed-harmonic --out out/servo.fmu
    python examples/fmu_fmpy.py out/servo.fmu out/fmu-fmpy.png     # --json: the numbers as JSON

FMPy is the master: ``simulate_fmu`` steps the FMU every 0.5 ms (the speed-loop
period) with the command as an input table.  Each value in the table is the run's
own sample of the command, δ̇_cmd(tick·dt) with dt = 1/current_loop_rate, so the FMU
sees exactly what the kernel of ``sgcmg run`` sees.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

import sgcmg  # noqa: E402
from sgcmg.sim.scenarios import Scenario  # noqa: E402

SIGNALS = ("gimbal_rate", "gimbal_angle", "motor_speed", "i_q", "flexspline_torque", "output_torque",
           "output_torque_x", "output_torque_y", "output_torque_z")


def compare(fmu_path: str, figure: str | None = None, duration: float = 20.0) -> dict:
    """Run the seed sine through the FMU in FMPy and through ``sgcmg run``'s engine; returns the step
    count, both wall times (s) and the largest relative difference of each compared signal."""
    p = sgcmg.with_overrides(sgcmg.preset("seed-harmonic"), {"scenario.name": "sine"})
    step = 1.0 / p.control.speed_loop_rate                       # 0.5 ms
    ticks_per_step = round(p.control.current_loop_rate * step)   # 10 ticks of 50 µs
    k = np.arange(round(duration / step) + 1)
    command = Scenario.from_params(p.scenario).command(k * ticks_per_step * (1.0 / p.control.current_loop_rate))
    table = np.array(list(zip(k * step, command)), dtype=[("time", float), ("gimbal_rate_cmd", float)])

    t0 = time.perf_counter()
    res = simulate_fmu(fmu_path, stop_time=duration, output_interval=step, input=table, output=list(SIGNALS))
    fmu_wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    run = sgcmg.simulate(p, duration)
    run_wall = time.perf_counter() - t0

    every = round(p.control.speed_loop_rate / p.solver.save_rate)  # FMU points per saved run sample
    n = len(run.t)
    worst = {}
    for name in SIGNALS[:6]:
        got, want = res[name][: n * every: every], run[name]
        worst[name] = float(np.max(np.abs(got - want)) / np.max(np.abs(want)))
    steps = len(k) - 1
    if figure:
        deg = 180.0 / math.pi
        agree = ("identical to the bit" if max(worst.values()) == 0.0
                 else f"largest difference {max(worst.values()):.2g} of the signal")
        fig, ax = plt.subplots(3, 1, figsize=(9, 8.5), constrained_layout=True)
        ax[0].plot(run.t, run["gimbal_rate_cmd"] * deg, "k--", lw=1, label="command")
        ax[0].plot(res["time"], res["gimbal_rate"] * deg, lw=1.6, label="FMU in FMPy")
        ax[0].plot(run.t, run["gimbal_rate"] * deg, "C1:", lw=1.2, label="sgcmg run")
        ax[0].set_ylabel("gimbal rate [deg/s]")
        ax[0].set_xlabel("time [s]")
        ax[0].legend(loc="upper right")
        ax[0].set_title(f"seed sine, geared servo: the FMU stepped by FMPy every 0.5 ms and sgcmg run, {agree}",
                        fontsize=10)
        zoom = (4.7, 5.3)  # the command's zero crossing at 5 s
        keep = (res["time"] >= zoom[0]) & (res["time"] <= zoom[1])
        ax[1].plot(res["time"][keep], res["flexspline_torque"][keep], lw=1.2, label="FMU in FMPy (every 0.5 ms)")
        keep = (run.t >= zoom[0]) & (run.t <= zoom[1])
        ax[1].plot(run.t[keep], run["flexspline_torque"][keep], "C1.", ms=3, label="sgcmg run (saved at 1 kHz)")
        ax[1].set_ylabel("flexspline torque [N·m]")
        ax[1].set_xlabel("time [s] (the zero crossing of the command)")
        ax[1].legend(loc="upper right")
        for name, style in (("output_torque_x", "C0"), ("output_torque_y", "C2"), ("output_torque_z", "C3")):
            ax[2].plot(res["time"], res[name], style, lw=1.0, label=name.replace("output_torque_", "FMU τ_"))
        ax[2].plot(run.t, run["output_torque"], "k:", lw=1.0, label="sgcmg run h·(δ̇ + ω_z) about −y_g")
        ax[2].set_ylabel("output torque in {g0} [N·m]")
        ax[2].set_xlabel("time [s]")
        low, high = ax[2].get_ylim()
        ax[2].set_ylim(low, high + 0.35 * (high - low))  # room for the legend above the curves
        ax[2].legend(loc="upper center", ncol=4, fontsize=8)
        for a in ax:
            a.grid(True, alpha=0.3)
        fig.savefig(figure, dpi=100)
        plt.close(fig)
    return {"steps": steps, "step": step, "duration": duration, "fmu_wall": fmu_wall,
            "kernel_wall": run.stats["wall_time"], "engine_wall": run_wall, "worst": worst}


def step_by_step(fmu_path: str, steps: int = 20000) -> dict:
    """FMPy's FMI 2.0 calls one by one: instantiate, initialise, then ``steps`` steps of 0.5 ms at 2 deg/s,
    each setting the command and reading six outputs; returns the wall times (s)."""
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu_path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="servo")
    t0 = time.perf_counter()
    fmu.instantiate()
    t1 = time.perf_counter()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    t2 = time.perf_counter()
    outputs = [vr[n] for n in SIGNALS[:6]]
    for k in range(steps):
        fmu.setReal([vr["gimbal_rate_cmd"]], [math.radians(2.0)])
        fmu.doStep(currentCommunicationPoint=k * 0.0005, communicationStepSize=0.0005)
        fmu.getReal(outputs)
    t3 = time.perf_counter()
    fmu.terminate()
    fmu.freeInstance()
    return {"instantiate": t1 - t0, "initialise": t2 - t1, "steps": steps, "loop": t3 - t2}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="the servo's FMU in FMPy against sgcmg run")
    ap.add_argument("fmu", help="the FMU, from sgcmg fmu --preset seed-harmonic")
    ap.add_argument("figure", nargs="?", help="where to draw the figure (PNG)")
    ap.add_argument("--json", action="store_true", help="print the measurements as JSON")
    args = ap.parse_args(argv)
    loop = step_by_step(args.fmu)          # first, in a fresh process: the cold start is the FMU's own
    r = compare(args.fmu, args.figure)
    if args.json:
        print(json.dumps({"compare": r, "step_by_step": loop}))
        return
    steps = r["steps"]
    print(f"instantiate {loop['instantiate']:.2f} s, initialise {loop['initialise']:.2f} s; "
          f"{loop['steps']} steps one by one: {1e6 * loop['loop'] / loop['steps']:.0f} µs per step")
    print(f"FMPy simulate_fmu: {r['duration']:g} s in {steps} steps of {r['step'] * 1e3:g} ms: "
          f"{r['fmu_wall']:.2f} s wall ({1e6 * r['fmu_wall'] / steps:.0f} µs per step)")
    print(f"sgcmg run's kernel: {r['kernel_wall']:.3f} s ({r['engine_wall']:.2f} s with the engine)")
    print("largest |FMU - run| / max |run|: " + ", ".join(f"{k} {v:.2g}" for k, v in r["worst"].items()))
    if args.figure:
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
