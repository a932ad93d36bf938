"""The cost per attached ego-step from Python (riskfield.traci.attach in a user's libsumo
loop) beside the same egos driven by the Rust loop (`riskfield sumo bench`), measured in
alternating runs. Run from the repository root with target/release built:

    .venv/bin/python python/benches/ego_step.py [--egos 1,10] [--repeat 3] [--seconds 60]

The Python figure is the time inside `egos.step()` (the reads of the egos through their POI
contexts, the decisions, moveToXY + setSpeed + the POI's setPosition) per ego-step; the Rust
figure the same work
from `riskfield sumo bench` (decision + bridge own + SUMO inside the reads and inside
moveToXY/setSpeed). SUMO's own simulationStep is in neither.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
NIGHT = ROOT / "sumo-scenarios" / "night-course"

LOOP = r'''
import json, sys, time, libsumo, riskfield
n, seconds, spacing, cfg, scen = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4], sys.argv[5]
libsumo.start(["sumo", "-c", cfg, "--step-length", "0.1", "--step-method.ballistic", "true", "--lateral-resolution", "0.3",
               "--collision.action", "warn", "--collision.mingap-factor", "0", "--collision.check-junctions", "true",
               "--no-step-log", "true", "--no-warnings", "true", "--collision-output", "/dev/null",
               "--statistic-output", "/dev/null", "--fcd-output", "/dev/null", "--device.fcd.period", "1000000"])
course = riskfield.Course.from_scenario(scen)
for i in range(n):
    libsumo.vehicle.add(f"e{i}", "ego", typeID="ego", depart=repr(i * spacing), departPos="5.0", departSpeed="20.0", departLane="0")
    egos = riskfield.traci.attach(libsumo, f"e{i}", riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=riskfield.mix_seed(1, i)))
inside, steps, ego_steps = 0.0, 0, 0
t0 = time.perf_counter()
while libsumo.simulation.getTime() < seconds:
    libsumo.simulationStep()
    t = time.perf_counter()
    egos.step()
    inside += time.perf_counter() - t
    ego_steps += sum(1 for v in egos.vehicle_ids if egos.state(v) is not None and not egos.finished(v))
total = time.perf_counter() - t0
libsumo.close()
print(json.dumps({"inside": inside, "ego_steps": ego_steps, "total": total}))
'''


def python_run(n, seconds, spacing):
    p = subprocess.run([sys.executable, "-c", LOOP, str(n), str(seconds), str(spacing), str(NIGHT / "night-course.sumocfg"), str(NIGHT)],
                       capture_output=True, text=True, check=True)
    r = json.loads(p.stdout.strip().splitlines()[-1])
    return 1e6 * r["inside"] / r["ego_steps"], 1e6 * r["total"] / r["ego_steps"]


def rust_run(n, seconds, spacing):
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([str(ROOT / "target" / "release" / "riskfield"), "sumo", "bench", "--scenario", str(NIGHT), "--egos", str(n),
                        "--repeat", "1", "--seconds", str(seconds), "--spacing", str(spacing), "--out", out],
                       capture_output=True, text=True, check=True, cwd=ROOT)
        rows = json.load(open(pathlib.Path(out) / "bench.json"))
    c = next(r for r in rows if r["driver"] == "riskfield")["per_vehicle_step_us"]
    return c["decision"] + c["bridge_own"] + c["sumo_place"] + c["sumo_read"], 1e6 / c["vehicle_steps_per_sec"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--egos", default="1,10")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--spacing", type=float, default=0.5)
    a = ap.parse_args()
    print(f"load average at start {os.getloadavg()[0]:.1f}")
    print("| egos | loop | per ego-step: read + decide + place (us) | wall per ego-step (us) |\n|--:|---|--:|--:|")
    for n in map(int, a.egos.split(",")):
        py, rs = [], []
        for _ in range(a.repeat):
            py.append(python_run(n, a.seconds, a.spacing))
            rs.append(rust_run(n, a.seconds, a.spacing))
        for name, runs in (("Python, riskfield.traci.attach (libsumo)", py), ("Rust, riskfield sumo bench", rs)):
            med = np.median(np.array(runs), axis=0)
            lo, hi = np.min(runs, axis=0), np.max(runs, axis=0)
            print(f"| {n} | {name} | {med[0]:.1f} ({lo[0]:.1f}-{hi[0]:.1f}) | {med[1]:.1f} ({lo[1]:.1f}-{hi[1]:.1f}) |")
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
