"""The parts of one attached ego-step under libsumo, each timed alone in CPU time
(`time.thread_time`, so that waiting for a busy machine's cores is not counted), beside the
whole `egos.step()` in a running loop. Run from the repository root:

    .venv/bin/python python/benches/ego_parts.py [--egos 1,10] [--steps 1500]

The parts repeat one call on one ego (warm caches: a lower bound); the loop figure is the CPU
time inside `egos.step()` per ego-step, the paper's median driver on the night course (egos
0.5 s apart), SUMO's `simulationStep` not included.
"""

import argparse
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
NIGHT = ROOT / "sumo-scenarios" / "night-course"

CODE = r'''
import sys, time, os
os.environ.setdefault("SUMO_HOME", "/usr/share/sumo")
import libsumo, riskfield
night, n, steps, parts = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
libsumo.start(["sumo", "-c", night + "/night-course.sumocfg", "--step-method.ballistic", "true", "--lateral-resolution", "0.3",
               "--no-step-log", "true", "--no-warnings", "true", "--collision-output", "/dev/null", "--statistic-output", "/dev/null"])
course = riskfield.Course.from_scenario(night)
for i in range(n):
    libsumo.vehicle.add(f"e{i}", "ego", typeID="ego", depart=repr(i * 0.5), departPos="5.0", departSpeed="20.0", departLane="0")
    egos = riskfield.traci.attach(libsumo, f"e{i}", riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=i))
for _ in range(int(10 * n) + 30):
    libsumo.simulationStep(); egos.step()
T = 0.0
for _ in range(steps):
    libsumo.simulationStep()
    t = time.thread_time(); egos.step(); T += time.thread_time() - t
print(f"| {n} | egos.step() in the loop, per ego-step | {1e6 * T / steps / n:.1f} |")
if parts:
    x, y = libsumo.vehicle.getPosition("e0"); a = libsumo.vehicle.getAngle("e0")
    d = riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=0)
    def tm(name, fn, k=2000):
        t = time.thread_time()
        for _ in range(k): fn()
        print(f"| 1 | {name} | {1e6 * (time.thread_time() - t) / k:.2f} |")
    tm("decision (`Driver.decide`, 441 controls)", lambda: d.decide((x - 2.25, y, 20.0, 0.0)))
    tm("`vehicle.moveToXY`", lambda: libsumo.vehicle.moveToXY("e0", "", -1, x, y, a, 2, 10.0))
    tm("`poi.getAllContextSubscriptionResults` (per step, all egos)", libsumo.poi.getAllContextSubscriptionResults)
    tm("`poi.setPosition`", lambda: libsumo.poi.setPosition("riskfield:e0", x - 2.25, y))
    tm("`vehicle.setSpeed`", lambda: libsumo.vehicle.setSpeed("e0", 20.0))
libsumo.close()
'''


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--egos", default="1,10")
    ap.add_argument("--steps", type=int, default=1500)
    a = ap.parse_args()
    print(f"load average at start {os.getloadavg()[0]:.1f}")
    print("| egos | what | CPU us |\n|--:|---|--:|")
    for k, n in enumerate(map(int, a.egos.split(","))):
        p = subprocess.run([sys.executable, "-c", CODE, str(NIGHT), str(n), str(a.steps), "1" if k == 0 else "0"],
                           capture_output=True, text=True, check=True)
        print(p.stdout.strip())
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
