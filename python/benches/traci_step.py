"""What attaching one ego costs a traci user's simulationStep, against the number of vehicles
in the network. Run from the repository root:

    .venv/bin/python python/benches/traci_step.py [--vehicles 0,100,400] [--steps 300] [--repeat 3]

Each run starts `sumo` over TraCI on night-course-traffic with its flows scaled to 0
(`--scale 0`) and without the sublane model (`--lateral-resolution 0`, so that SUMO's own
cost per vehicle is small and the subscriptions' cost shows), adds N background cars of vType `car` spread over both lanes of the 4.8 km
route, and one `path` ego, then times `traci.simulationStep()` and `egos.step()` separately over
`--steps` steps (after 20 warm-up steps). Modes, alternating:

- `none`: no riskfield (the ego is SUMO-driven): the baseline;
- `attached`: `riskfield.traci.attach` on the ego;
- `subscribe-all`: the baseline plus a subscription of every vehicle to position, angle,
  speed, lane and stop state, which is what the package's attach did before (its helper
  subscribed every vehicle), for comparison.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
TRAFFIC = ROOT / "sumo-scenarios" / "night-course-traffic"

LOOP = r'''
import json, sys, time, os
os.environ.setdefault("SUMO_HOME", "/usr/share/sumo")
import traci, riskfield
mode, n, steps, cfg, scen = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
traci.start(["sumo", "-c", cfg, "--scale", "0", "--step-method.ballistic", "true", "--lateral-resolution", "0", "--no-step-log", "true",
             "--no-warnings", "true", "--collision-output", "/dev/null", "--statistic-output", "/dev/null",
             "--tripinfo-output", "/dev/null"])
for i in range(n):
    traci.vehicle.add(f"bg{i}", "ego", typeID="car", departPos=repr(300.0 + 4000.0 * (i // 2) / max(1, n // 2)),
                      departLane=str(i % 2), departSpeed="15")
traci.vehicle.add("me", "ego", typeID="ego", departPos="100", departSpeed="20", departLane="0")
course = riskfield.Course.from_scenario(scen)
egos = None
if mode == "attached":
    egos = riskfield.traci.attach(traci, "me", riskfield.Driver(course, [0.544, 50, 0.05, 1.416, 40.782, 5], risk="path", seed=1))
traci.simulationStep()
if mode == "subscribe-all":
    for v in traci.vehicle.getIDList():
        traci.vehicle.subscribe(v, [0x42, 0x43, 0x40, 0x51, 0xb5])
for _ in range(20):
    traci.simulationStep()
    if egos: egos.step()
t_step = t_ego = 0.0
for _ in range(steps):
    t0 = time.perf_counter(); traci.simulationStep(); t1 = time.perf_counter()
    if egos: egos.step()
    t_ego += time.perf_counter() - t1; t_step += t1 - t0
running = traci.vehicle.getIDCount()
traci.close()
print(json.dumps({"step": 1e6 * t_step / steps, "ego": 1e6 * t_ego / steps, "running": running}))
'''


def run(mode, n, steps):
    p = subprocess.run([sys.executable, "-c", LOOP, mode, str(n), str(steps), str(TRAFFIC / "night-course-traffic.sumocfg"), str(TRAFFIC)],
                       capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", default="0,100,400")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    print(f"load average at start {os.getloadavg()[0]:.1f}")
    print("| vehicles | mode | simulationStep (us) | egos.step (us) |\n|--:|---|--:|--:|")
    modes = ("none", "attached", "subscribe-all")
    for n in map(int, a.vehicles.split(",")):
        got = {m: [] for m in modes}
        for _ in range(a.repeat):
            for m in modes:
                got[m].append(run(m, n, a.steps))
        for m in modes:
            st = np.median([r["step"] for r in got[m]])
            eg = np.median([r["ego"] for r in got[m]])
            print(f"| {n} | {m} | {st:.0f} ({min(r['step'] for r in got[m]):.0f}-{max(r['step'] for r in got[m]):.0f}) | "
                  f"{eg:.0f} |" if m == "attached" else
                  f"| {n} | {m} | {st:.0f} ({min(r['step'] for r in got[m]):.0f}-{max(r['step'] for r in got[m]):.0f}) | - |")
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
