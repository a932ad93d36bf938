"""Drive one ego car on the right lane's centre at 20 m/s with SUMO's speed and lane-change
checks off, until it has left the edge of the first tire, and record SUMO's collisions.

Used by tests/night_course.rs (run with Debian's /usr/bin/python3, which sees libsumo).
Arguments: SUMOCFG COLLISION_OUT STATISTIC_OUT FCD_OUT STOP_EDGE
Prints one line per collision SUMO reports through the API: "time collider victim".
"""
import sys

import libsumo as traci  # in-process SUMO; same API as traci, no socket

cfg, collisions, statistics, fcd, stop_edge = sys.argv[1:6]
traci.start([
    "sumo", "-c", cfg, "--no-step-log", "true",
    "--collision-output", collisions, "--statistic-output", statistics,
    "--fcd-output", fcd, "--device.fcd.explicit", "held",
])
traci.vehicle.add("held", "ego", typeID="ego", depart="now", departLane="0",
                  departPos="0", departSpeed="20")
traci.vehicle.setSpeedMode("held", 0)       # no safe-speed, no braking for leaders
traci.vehicle.setLaneChangeMode("held", 0)  # no lane changes, no sublane shifts
traci.vehicle.setSpeed("held", 20.0)
for _ in range(100000):
    traci.simulationStep()
    for c in traci.simulation.getCollisions():
        print(f"{traci.simulation.getTime():.1f} {c.collider} {c.victim}")
    if "held" not in traci.vehicle.getIDList() or traci.vehicle.getRoadID("held") == stop_edge:
        break
traci.close()
