"""riskfield.traci in a user's own TraCI loop, against SUMO itself and the command line."""

import math
import pathlib

import pytest
import traci

import riskfield
from conftest import NIGHT, PATH_WEIGHTS, TRAFFIC, fcd_records, run_cli, sumo_run_args

CFG = TRAFFIC / "night-course-traffic.sumocfg"


def test_user_script_on_the_night_course_with_sumo_traffic(tmp_path):
    """A user-style script: the user's own loop, SUMO's traffic, one attached ego."""
    traci.start(["sumo", "-c", str(CFG), "--no-step-log", "true", "--no-warnings", "true",
                 "--step-method.ballistic", "true", "--tripinfo-output", str(tmp_path / "trips.xml"),
                 "--collision-output", str(tmp_path / "coll.xml"), "--statistic-output", str(tmp_path / "stat.xml")],
                label="user")
    conn = traci.getConnection("user")
    try:
        course = riskfield.Course.from_scenario(str(NIGHT))
        conn.vehicle.add("me", "ego", typeID="ego", departPos="5", departSpeed="20", departLane="0")
        egos = riskfield.traci.attach(conn, "me", riskfield.Driver(course, PATH_WEIGHTS, risk="path", seed=7))
        max_off, max_pose_err, others, prev, hits = 0.0, 0.0, set(), None, []
        while conn.simulation.getTime() < 60.0:
            conn.simulationStep()
            egos.step()
            others.update(v for v in conn.vehicle.getIDList() if v != "me")
            hits += [c for c in conn.simulation.getCollisions() if "me" in (c.collider, c.victim)]
            s = egos.state("me")
            if s is None or prev is None:
                prev = s
                continue
            # SUMO reports the pose the driver placed last step (front bumper, compass angle).
            x, y = conn.vehicle.getPosition("me")
            cx, cy = prev[0] + 2.25 * math.cos(prev[3]), prev[1] + 2.25 * math.sin(prev[3])
            max_pose_err = max(max_pose_err, math.hypot(x - cx, y - cy))
            max_off = max(max_off, course.distance(s[0], s[1]))
            prev = s
        x, y, v, psi = egos.state("me")
        # The scenario's slow leader in the right lane holds the ego to about 10 m/s.
        assert course.station(x, y) > 400.0, "the ego should drive on along the course"
        assert 2.0 < v < 30.0
        assert not hits, f"the ego collided: {hits[:3]}"
        assert max_off < 1.5, f"the ego left its lane: {max_off} m from the centre line"
        assert max_pose_err < 1e-6, f"SUMO's pose differs from the driver's by {max_pose_err} m"
        assert len(others) >= 3, "SUMO's own traffic should be around the ego"
        assert conn.vehicle.getColor("me")[:3] == (255, 0, 255), "egos get their own colour"
    finally:
        riskfield.traci.detach_all(conn)
        conn.close()


@pytest.mark.parametrize("tactics", ["on", "off"])
def test_same_seed_same_poses_as_riskfield_sumo_run(tmp_path, tactics):
    """One ego through our own TraCI loop and through `riskfield sumo run`: identical FCD, with
    lane choice and emergency braking (both on: the defaults of both) and without (both off).
    The command line's ego aims at the course's 20 m/s as the attached one does (without
    `--target-speed` it would aim at the lane's limit times its speed factor, which an attached
    driver does not read)."""
    seed, weights = 3, PATH_WEIGHTS
    cli = tmp_path / "cli"
    run_cli("sumo", "run", "--scenario", TRAFFIC, "--params", ",".join(map(str, weights)), "--seed", seed,
            "--lane-choice", tactics, "--emergency-braking", tactics, "--max-time", 40, "--target-speed", 20,
            "--out", cli)
    ours = tmp_path / "ours"
    ours.mkdir()
    traci.start(sumo_run_args(CFG, seed, ours, ["d00000"]), label=f"same-seed-{tactics}")
    conn = traci.getConnection(f"same-seed-{tactics}")
    try:
        conn.vehicle.add("d00000", "ego", typeID="ego", depart="0.0", departPos="5.0", departSpeed="20.0", departLane="0")
        course = riskfield.Course.from_scenario(str(TRAFFIC))
        on = tactics == "on"
        driver = riskfield.Driver(course, weights, risk="path", seed=riskfield.mix_seed(seed, 0),
                                  lanes=riskfield.Course.lanes_from_scenario(str(TRAFFIC)),
                                  lane_choice=on, emergency_braking=on)
        assert (driver.lane_choice, driver.emergency_braking) == (on, on)
        egos = riskfield.traci.attach(conn, "d00000", driver)
        # SUMO inserts the ego when the flows leave room (t = 6.1 s); the command line gives up
        # on it 40 s later.
        while conn.simulation.getTime() < 50.0:
            conn.simulationStep()
            egos.step()
    finally:
        riskfield.traci.detach_all(conn)
        conn.close()
    a = fcd_records(cli / "runs" / "run-00000" / "fcd.xml", "d00000")
    b = fcd_records(ours / "fcd.xml", "d00000")
    common = sorted(set(a) & set(b))
    assert len(common) == len(a) >= 390, f"{len(a)} FCD records from the command line, {len(common)} in common"
    for t in common:
        assert a[t] == b[t], f"t = {t}: riskfield sumo run put the ego at {a[t]}, our loop at {b[t]}"


def test_libsumo_as_the_connection():
    """The same attach with the libsumo module (no GUI, in this process)."""
    import subprocess
    import sys

    code = f"""
import libsumo, riskfield
libsumo.start(["sumo", "-c", {str(NIGHT / 'night-course.sumocfg')!r}, "--no-step-log", "true",
               "--collision-output", "/dev/null", "--statistic-output", "/dev/null", "--fcd-output", "/dev/null"])
libsumo.vehicle.add("me", "ego", typeID="ego", departPos="5", departSpeed="20")
course = riskfield.Course.from_scenario({str(NIGHT)!r})
egos = riskfield.traci.attach(libsumo, "me", riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=1))
for _ in range(300):
    libsumo.simulationStep()
    egos.step()
x, y, v, psi = egos.state("me")
print(course.station(x, y))
libsumo.close()
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert float(p.stdout.strip().splitlines()[-1]) > 400.0
