"""An attached `path` ego chooses its lane and brakes in an emergency, as `riskfield sumo run`'s
ego does by default: a user-style script on a two-lane straight built with netconvert (the
scene of crates/cli/tests/lane_choice.rs), under `traci` and `libsumo` (each in a process of its
own: libsumo is one simulation per process)."""

import json
import subprocess
import sys

import pytest

#: The `human` population's median driver under `path` (A..F), as crates/cli/tests/lane_choice.rs.
MEDIAN = [0.544, 35.0, 0.2, 1.416, 40.782, 0.85]


def two_lane_road(d):
    """A 2 km two-lane straight (3.2 m lanes, 33.3 m/s), route `ego`, a slow car (10 m/s, no
    lane changes of its own) 150 m ahead of the ego's start in the right lane."""
    (d / "n.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/><node id="b" x="2000" y="0"/></nodes>')
    (d / "n.edg.xml").write_text('<edges><edge id="ab" from="a" to="b" numLanes="2" speed="33.3" width="3.2"/></edges>')
    subprocess.run(["netconvert", "--node-files", "n.nod.xml", "--edge-files", "n.edg.xml", "-o", "n.net.xml",
                    "--no-turnarounds", "--no-warnings"], cwd=d, check=True, capture_output=True)
    (d / "r.rou.xml").write_text("""<routes>
    <vType id="ego" length="4.5" width="1.8" maxSpeed="40"/>
    <vType id="slow" length="4.5" width="1.8" maxSpeed="10" speedDev="0" lcStrategic="-1" lcSpeedGain="0" lcKeepRight="0"/>
    <route id="ego" edges="ab"/>
    <vehicle id="slow" type="slow" route="ego" depart="0" departLane="0" departPos="150" departSpeed="10"/>
</routes>
""")
    (d / "s.sumocfg").write_text('<configuration><input><net-file value="n.net.xml"/>'
                                 '<route-files value="r.rou.xml"/></input><time><end value="200"/></time></configuration>')
    return d / "s.sumocfg"


SCRIPT = """
import json, sys
import riskfield
mode, cfg, net, lane_choice = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "on"
if mode == "libsumo":
    import libsumo as conn
else:
    import traci as conn
conn.start(["sumo", "-c", cfg, "--step-length", "0.1", "--step-method.ballistic", "true", "--no-step-log", "true",
            "--collision-output", cfg + "." + mode + ".coll.xml", "--statistic-output", "/dev/null"])
course = riskfield.Course.from_net(net, ["ab"])
lanes = riskfield.Course.lanes_from_net(net, ["ab"])
driver = riskfield.Driver(course, MEDIAN, risk="path", seed=3, lanes=lanes, lane_choice=lane_choice)
conn.vehicle.add("me", "ego", typeID="ego", departPos="20", departSpeed="20", departLane="0")
egos = riskfield.traci.attach(conn, "me", driver)
conn.addStepListener(egos)
track, hits = [], []
while conn.simulation.getTime() < 200 and not egos.finished("me"):
    conn.simulationStep()
    hits += [(c.collider, c.victim) for c in conn.simulation.getCollisions()]
    ids = conn.vehicle.getIDList()
    if "me" in ids and "slow" in ids:
        track.append((conn.simulation.getTime(), conn.vehicle.getPosition("me")[0],
                      conn.vehicle.getPosition("slow")[0], conn.vehicle.getLaneID("me"),
                      conn.vehicle.getSpeed("me")))
finished = egos.finished("me")
# Given back to SUMO at the course's end, it drives its last metres and arrives.
for _ in range(50):
    conn.simulationStep()
out = {"track": track, "hits": hits, "finished": finished, "lane_choice": driver.lane_choice,
       "braking": driver.emergency_braking, "arrived": "me" not in conn.vehicle.getIDList(),
       }
conn.close()
print(json.dumps(out))
""".replace("MEDIAN", repr(MEDIAN))


def drive(tmp_path, mode, lane_choice):
    cfg = two_lane_road(tmp_path)
    p = subprocess.run([sys.executable, "-c", SCRIPT, mode, str(cfg), str(tmp_path / "n.net.xml"),
                        "on" if lane_choice else "off"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, f"{mode}: exit {p.returncode}\n{p.stdout}\n{p.stderr}"
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("mode", ["traci", "libsumo"])
def test_an_attached_ego_overtakes_a_slow_car_and_returns_right(tmp_path, mode):
    out = drive(tmp_path, mode, True)
    assert out["lane_choice"] and out["braking"], "a path driver with lanes chooses lanes and brakes by default"
    track = out["track"]
    assert not out["hits"], f"collisions: {out['hits'][:3]}"
    # Behind the slow car at first, ahead of it later: passing in SUMO's left lane (the ego's
    # SUMO lane follows its lane changes), back in the right lane afterwards.
    assert track[0][1] < track[0][2], track[0]
    passed = next((p for p in track if p[1] > p[2]), None)
    assert passed is not None, f"the ego never got past the slow car: last {track[-1]}"
    assert passed[3] == "ab_1", f"passing on the left lane, SUMO has it on {passed[3]} at t = {passed[0]}"
    assert track[-1][3] == "ab_0", f"back in the right lane at the end: {track[-1]}"
    assert sum(p[4] for p in track) / len(track) > 14.0, "it did not crawl behind the slow car"
    assert {p[3] for p in track} == {"ab_0", "ab_1"}, "on a lane all the way"
    assert out["finished"] and out["arrived"], "finished at the course's end, then arrived"


@pytest.mark.parametrize("mode", ["traci", "libsumo"])
def test_without_lane_choice_it_queues_behind(tmp_path, mode):
    out = drive(tmp_path, mode, False)
    assert not out["lane_choice"] and out["braking"]
    track = out["track"]
    assert not out["hits"], f"collisions: {out['hits'][:3]}"
    assert all(p[3] == "ab_0" for p in track), "kept its lane"
    assert all(p[1] < p[2] for p in track), "stayed behind the slow car"
    assert all(p[1] < p[2] - 4.5 for p in track), "no contact"


BRAKE = """
import json, sys, pathlib, subprocess
import riskfield
mode, d, braking = sys.argv[1], pathlib.Path(sys.argv[2]), sys.argv[3] == "on"
if mode == "libsumo":
    import libsumo as conn
else:
    import traci as conn
conn.start(["sumo", "-c", str(d / "s.sumocfg"), "--step-length", "0.1", "--step-method.ballistic", "true",
            "--no-step-log", "true", "--no-warnings", "true", "--collision.action", "warn", "--collision.mingap-factor", "0",
            "--collision-output", "/dev/null", "--statistic-output", "/dev/null"])
net = str(d / "n.net.xml")
driver = riskfield.Driver(riskfield.Course.from_net(net, ["ab"]), MEDIAN, risk="path", seed=5,
                          lanes=riskfield.Course.lanes_from_net(net, ["ab"]), emergency_braking=braking)
# The user drives the car at 25 m/s past SUMO's checks, and hands it to the driver 70 m short of
# a parked car: too close for the grid's 3 m/s^2 (25^2 / (2 * 70) = 4.5 m/s^2 needed).
conn.vehicle.add("me", "ego", typeID="ego", departPos="0", departSpeed="25", departLane="0")
conn.vehicle.setSpeedMode("me", 0)
conn.vehicle.setSpeed("me", 25)
egos, hits, gap, t_attach = None, [], 1e9, None
while conn.simulation.getTime() < 40 and not (egos and egos.finished("me")):
    conn.simulationStep()
    if egos:
        egos.step()
    hits += [(c.collider, c.victim) for c in conn.simulation.getCollisions()]
    if "me" in conn.vehicle.getIDList():
        g = conn.vehicle.getPosition("parked")[0] - 4.5 - conn.vehicle.getPosition("me")[0]
        gap = min(gap, g)
        if egos is None and g <= 70:
            egos = riskfield.traci.attach(conn, "me", driver)
            t_attach = conn.simulation.getTime()
    if hits:
        break
print(json.dumps({"hits": hits, "gap": gap, "braking": driver.emergency_braking, "lane_choice": driver.lane_choice,
                  "t_attach": t_attach, "v": conn.vehicle.getSpeed("me")}))
conn.close()
""".replace("MEDIAN", repr(MEDIAN))


@pytest.mark.parametrize("mode", ["traci", "libsumo"])
def test_emergency_braking_stops_short_of_a_parked_car(tmp_path, mode):
    """A one-lane road, a car parked 70 m ahead of an ego doing 25 m/s: the grid's 3 m/s^2 cannot
    stop it in time, the reflex (on by default, as in `riskfield sumo run`) does; without it the
    ego hits the car."""
    (tmp_path / "n.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/><node id="b" x="1000" y="0"/></nodes>')
    (tmp_path / "n.edg.xml").write_text('<edges><edge id="ab" from="a" to="b" numLanes="1" speed="33.3" width="3.2"/></edges>')
    subprocess.run(["netconvert", "--node-files", "n.nod.xml", "--edge-files", "n.edg.xml", "-o", "n.net.xml",
                    "--no-turnarounds", "--no-warnings"], cwd=tmp_path, check=True, capture_output=True)
    (tmp_path / "r.rou.xml").write_text("""<routes>
    <vType id="ego" length="4.5" width="1.8" maxSpeed="40"/>
    <vType id="car" length="4.5" width="1.8"/>
    <route id="ego" edges="ab"/>
    <vehicle id="parked" type="car" route="ego" depart="0" departLane="0" departPos="400" departSpeed="0">
        <stop lane="ab_0" endPos="400" duration="1000"/>
    </vehicle>
</routes>
""")
    (tmp_path / "s.sumocfg").write_text('<configuration><input><net-file value="n.net.xml"/>'
                                        '<route-files value="r.rou.xml"/></input></configuration>')
    found = {}
    for braking in ("on", "off"):
        p = subprocess.run([sys.executable, "-c", BRAKE, mode, str(tmp_path), braking], capture_output=True,
                           text=True, timeout=600)
        assert p.returncode == 0, f"{mode}: exit {p.returncode}\n{p.stdout}\n{p.stderr}"
        found[braking] = json.loads(p.stdout.strip().splitlines()[-1])
    on, off = found["on"], found["off"]
    assert on["braking"] and not on["lane_choice"] and not off["braking"]
    assert on["t_attach"] is not None and off["t_attach"] is not None
    assert not on["hits"] and 0.0 < on["gap"] < 40.0 and on["v"] < 0.5, f"with emergency braking: {on}"
    assert off["hits"], f"without emergency braking the ego should hit the parked car: {off}"


def test_the_options_defaults_pickling_and_bad_lanes(tmp_path):
    import pickle

    import riskfield

    two_lane_road(tmp_path)
    net = str(tmp_path / "n.net.xml")
    course, lanes = riskfield.Course.from_net(net, ["ab"]), riskfield.Course.lanes_from_net(net, ["ab"])
    assert len(lanes) == 2 and lanes[1].centerline[0][1] > lanes[0].centerline[0][1], "rightmost first"
    d = riskfield.Driver(course, MEDIAN, risk="path", seed=4, lanes=lanes)
    assert (d.lane_choice, d.emergency_braking, len(d.lanes)) == (True, True, 2)
    # Without lanes a path driver has one lane: no choice, but the reflex.
    assert (riskfield.Driver(course, MEDIAN, risk="path").lane_choice,
            riskfield.Driver(course, MEDIAN, risk="path").emergency_braking) == (False, True)
    # paper drivers never choose lanes nor brake in an emergency.
    p = riskfield.Driver(course, riskfield.PAPER_MEDIAN, lanes=lanes)
    assert (p.lane_choice, p.emergency_braking) == (False, False)
    off = riskfield.Driver(course, MEDIAN, risk="path", lanes=lanes, lane_choice=False, emergency_braking=False)
    assert (off.lane_choice, off.emergency_braking) == (False, False)
    for drv in (d, off):
        q = pickle.loads(pickle.dumps(drv))
        assert (q.lane_choice, q.emergency_braking, len(q.lanes)) == (drv.lane_choice, drv.emergency_braking, 2)
        s = (100.0, -1.6, 20.0, 0.0)
        assert q.decide(s) == drv.decide(s)
    # The left lane's course is lane 1 of the road: the road's width is then beside it.
    assert riskfield.Driver(lanes[1], MEDIAN, risk="path", lanes=lanes).lane_choice
    with pytest.raises(ValueError, match="on none of the 2 lanes"):
        riskfield.Driver(riskfield.Course.from_json('{"centerline": [[0, 50], [2000, 50]], "obstacles": []}'),
                         MEDIAN, risk="path", lanes=lanes)
    with pytest.raises(TypeError, match="list of riskfield.Course"):
        riskfield.Driver(course, MEDIAN, risk="path", lanes=[1, 2])
