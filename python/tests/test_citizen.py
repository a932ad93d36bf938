"""riskfield.traci as a good TraCI citizen, in user-style scripts under both connections:
the user's own removals and subscriptions keep working, nothing of the simulation changes
beyond the attached vehicles, detach gives a vehicle back, each simulation has its own state.

Each script runs in a process of its own (libsumo is one simulation per process; SUMO 1.15's
libsumo crashes on a second start after moveToXY) and prints one JSON line of findings.
"""

import json
import subprocess
import sys

import pytest

from conftest import NIGHT, PATH_WEIGHTS, TRAFFIC

CFG = TRAFFIC / "night-course-traffic.sumocfg"

PRELUDE = f"""
import json, sys, os
os.environ.setdefault("SUMO_HOME", "/usr/share/sumo")
import riskfield
MODE = sys.argv[1]
if MODE == "libsumo":
    import libsumo as conn
else:
    import traci as conn
ARGS = ["sumo", "-c", {str(CFG)!r}, "--no-step-log", "true", "--no-warnings", "true",
        "--collision-output", "/dev/null", "--statistic-output", "/dev/null", "--tripinfo-output", "/dev/null"]
COURSE = riskfield.Course.from_scenario({str(TRAFFIC)!r})
PATH = {PATH_WEIGHTS!r}
out = {{}}
"""


def run_script(body, mode):
    p = subprocess.run([sys.executable, "-c", PRELUDE + body + "\nprint(json.dumps(out))\n", mode],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, f"{mode}: exit {p.returncode}\n{p.stdout}\n{p.stderr}"
    return json.loads(p.stdout.strip().splitlines()[-1]), p.stderr


MODES = ["libsumo", "traci"]

REMOVE = """
conn.start(ARGS + ["--step-method.ballistic", "true"])
conn.vehicle.add("me", "ego", typeID="ego", departPos="50", departSpeed="20")
conn.vehicle.add("you", "ego", typeID="ego", departPos="5", departSpeed="20", departLane="1")
# The user's own subscriptions, which must stay alive and keep giving results.
conn.simulation.subscribe([0x74])          # VAR_DEPARTED_VEHICLES_IDS
conn.vehicle.subscribe("leader", [0x40])   # the slow leader's speed
egos = riskfield.traci.attach(conn, "me", riskfield.Driver(COURSE, PATH, risk="path", seed=1))
egos.add("you", riskfield.Driver(COURSE, PATH, risk="path", seed=2))
for _ in range(50):
    conn.simulationStep(); egos.step()
victim = sorted(v for v in conn.vehicle.getIDList() if v.startswith("left."))[0]
conn.vehicle.remove(victim)               # a background car the user never gave us
for _ in range(20):
    conn.simulationStep(); egos.step()
conn.vehicle.remove("me")                 # an attached ego
for _ in range(30):
    conn.simulationStep(); egos.step()
out["victim_gone"] = victim not in conn.vehicle.getIDList()
out["me_finished"] = egos.finished("me")
out["you_state"] = list(egos.state("you"))
out["you_moving"] = conn.vehicle.getSpeed("you")
out["leader_speed"] = conn.vehicle.getSubscriptionResults("leader")[0x40]
out["sim_sub"] = conn.simulation.getSubscriptionResults() is not None
out["vehicle_subs"] = sorted(conn.vehicle.getAllSubscriptionResults())
out["pois"] = sorted(p for p in conn.poi.getIDList() if p.startswith("riskfield:"))
out["time"] = conn.simulation.getTime()
conn.close()
"""


@pytest.mark.parametrize("mode", MODES)
def test_user_removes_a_background_car_and_an_ego_mid_run(mode):
    out, err = run_script(REMOVE, mode)
    assert out["time"] > 9.9, "the user's loop ran to its end"
    assert out["victim_gone"] and out["me_finished"]
    assert out["you_moving"] > 5.0, "the other ego drives on"
    assert abs(out["leader_speed"] - 10.0) < 1.0, "the user's own vehicle subscription gives results"
    assert out["sim_sub"], "the user's own simulation subscription is alive"
    assert out["vehicle_subs"] == ["leader"], "riskfield subscribes no vehicle of its own"
    assert out["pois"] == ["riskfield:you"], "the removed ego's POI went with it"
    assert "not known" not in err, err


SHARED = """
conn.start(ARGS + ["--step-method.ballistic", "true"])
for _ in range(30):
    conn.simulationStep()
car = sorted(v for v in conn.vehicle.getIDList() if v.startswith("left."))[0]
before = {t: conn.vehicletype.getActionStepLength(t) for t in ("car", "ego", "slow")}
# An ego of the background traffic's own vType: attach a driver to a flow's car.
egos = riskfield.traci.attach(conn, car, riskfield.Driver(COURSE, PATH, risk="path", seed=1))
for _ in range(150):
    conn.simulationStep(); egos.step()
out["types_after"] = {t: conn.vehicletype.getActionStepLength(t) for t in ("car", "ego", "slow")}
out["types_before"] = before
out["ego_type"] = conn.vehicle.getTypeID(car)
out["ego_action_step"] = conn.vehicle.getActionStepLength(car)
others = [v for v in conn.vehicle.getIDList() if conn.vehicle.getTypeID(v) == "car"]
out["n_others"] = len(others)
out["others_action_step"] = sorted({conn.vehicle.getActionStepLength(v) for v in others})
out["ballistic"] = conn.simulation.getOption("step-method.ballistic")
conn.close()
"""


@pytest.mark.parametrize("mode", MODES)
def test_a_shared_vtype_is_not_changed(mode):
    out, _ = run_script(SHARED, mode)
    assert out["types_after"] == out["types_before"], "no vType of the simulation changed"
    assert out["ego_type"].endswith("@" + out["ego_type"].split("@")[-1]) and "@" in out["ego_type"], \
        "the ego got a vType copy of its own"
    assert out["ego_action_step"] == 1.0
    assert out["n_others"] >= 1 and out["others_action_step"] == [0.1], "the flow's other cars keep SUMO's action step"
    assert out["ballistic"] == "true"


EULER = """
conn.start(ARGS)          # SUMO's default euler update
conn.vehicle.add("me", "ego", typeID="ego", departPos="50", departSpeed="20")
try:
    riskfield.traci.attach(conn, "me", riskfield.Driver(COURSE, PATH, risk="path", seed=1), action_step=1.0)
    out["explicit"] = "accepted"
except ValueError as e:
    out["explicit"] = str(e)
egos = riskfield.traci.attach(conn, "me", riskfield.Driver(COURSE, PATH, risk="path", seed=1))
for _ in range(50):
    conn.simulationStep(); egos.step()
out["ballistic"] = conn.simulation.getOption("step-method.ballistic")
out["action_step"] = conn.vehicle.getActionStepLength("me")
out["type"] = conn.vehicle.getTypeID("me")
out["v"] = egos.state("me")[2]
conn.close()
"""


@pytest.mark.parametrize("mode", MODES)
def test_the_update_method_is_never_switched(mode):
    out, err = run_script(EULER, mode)
    assert "--step-method.ballistic true" in out["explicit"], out["explicit"]
    assert out["ballistic"] == "false", "SUMO's euler update stays"
    assert out["action_step"] == 0.1 and out["type"] == "ego", "under euler the ego keeps its action step and vType"
    assert out["v"] > 5.0
    assert "Setting it now" not in err, err


DETACH = """
conn.start(ARGS + ["--step-method.ballistic", "true"])
conn.vehicle.add("me", "ego", typeID="ego", departPos="50", departSpeed="20")
conn.vehicle.add("you", "ego", typeID="ego", departPos="5", departSpeed="20", departLane="1")
conn.vehicle.setColor("you", (10, 20, 30, 255))
conn.simulationStep()
def modes(v):
    return [conn.vehicle.getSpeedMode(v), conn.vehicle.getLaneChangeMode(v), list(conn.vehicle.getColor(v)),
            conn.vehicle.getActionStepLength(v), conn.vehicle.getParameter(v, "laneChangeModel.lcStrategic")]
before = {v: modes(v) for v in ("me", "you")}
out["type_color"] = list(conn.vehicletype.getColor("ego"))
d1 = riskfield.Driver(COURSE, PATH, risk="path", seed=1)
egos = riskfield.traci.attach(conn, "me", d1)
egos.add("you", riskfield.Driver(COURSE, PATH, risk="path", seed=2))
out["during"] = modes("me")
for _ in range(100):
    conn.simulationStep(); egos.step()
egos.detach("me")
out["after_me"] = modes("me")
out["ids_after_detach"] = egos.vehicle_ids
speeds = []
for _ in range(150):
    conn.simulationStep(); egos.step()
    speeds.append(conn.vehicle.getSpeed("me"))
out["speeds"] = speeds
egos.detach_all()
out["after_you"] = modes("you")
out["before"] = before
# The same vehicle and driver attached again, then given back for good.
egos2 = riskfield.traci.attach(conn, "me", d1)
out["same_object"] = egos2 is egos
for _ in range(10):
    conn.simulationStep(); egos2.step()
out["reattached_color"] = list(conn.vehicle.getColor("me"))
riskfield.traci.detach_all(conn)
out["pois"] = [p for p in conn.poi.getIDList() if p.startswith("riskfield:")]
conn.close()
"""


@pytest.mark.parametrize("mode", MODES)
def test_detach_gives_the_vehicle_back_to_sumo(mode):
    out, _ = run_script(DETACH, mode)
    assert out["during"][:3] == [0, 0, [255, 0, 255, 255]] and out["during"][3] == 1.0
    # SUMO's strategic lane changing is off while attached (SUMO 1.15 aborts on it for a
    # slow car pulling out across a lane line), and given back on detach (below).
    assert float(out["during"][4]) == -1.0 and float(out["before"]["me"][4]) != -1.0
    # "me" had no colour of its own (SUMO reports its default yellow) and sumo-gui drew its
    # vType's colour: that is what it gets back.
    assert out["before"]["me"][2] == [255, 255, 0, 255]
    want = list(out["before"]["me"])
    want[2] = out["type_color"]
    assert out["after_me"] == want, "speed mode, lane-change mode, colour, action step as before"
    assert out["after_you"] == out["before"]["you"], "the user's own colour comes back"
    assert out["ids_after_detach"] == ["you"]
    # SUMO's car following drives it again: behind the slow leader (10 m/s) or at its own
    # speed, not at the driver's last setSpeed held for ever.
    assert len({round(s, 3) for s in out["speeds"]}) > 5, "SUMO's model decides its speed again"
    assert out["same_object"] and out["reattached_color"] == [255, 0, 255, 255]
    assert out["pois"] == []


LISTENER = """
conn.start(ARGS + ["--step-method.ballistic", "true"])
conn.vehicle.add("me", "ego", typeID="ego", departPos="50", departSpeed="20")
egos = riskfield.traci.attach(conn, "me", riskfield.Driver(COURSE, PATH, risk="path", seed=4))
conn.addStepListener(egos)
err, prev = 0.0, None
for _ in range(100):
    conn.simulationStep()                  # the listener drives the ego
    if prev is not None:                   # SUMO shows where the driver placed it last step
        x, y = conn.vehicle.getPosition("me")
        fx, fy, angle = riskfield.to_sumo(prev.x, prev.y, prev.psi, 4.5)
        err = max(err, abs(x - fx) + abs(y - fy))
    prev = egos.state("me")
out["state"] = list(egos.state("me"))
out["pose_err"] = err
conn.close()
"""


@pytest.mark.parametrize("mode", MODES)
def test_attached_is_a_step_listener(mode):
    out, _ = run_script(LISTENER, mode)
    assert COURSE_STATION(out["state"]) > 150.0, "the ego drove on, stepped by the listener alone"
    assert out["pose_err"] < 1e-6


def COURSE_STATION(state):
    import riskfield

    return riskfield.Course.from_scenario(str(TRAFFIC)).station(state[0], state[1])


TWO_SIMS = """
import traci
traci.start(ARGS + ["--step-method.ballistic", "true"], label="one")
traci.start(ARGS + ["--step-method.ballistic", "true"], label="two")
a, b = traci.getConnection("one"), traci.getConnection("two")
a.vehicle.add("blind", "ego", typeID="ego", departPos="50", departSpeed="20")
b.vehicle.add("blind", "ego", typeID="ego", departPos="50", departSpeed="20")
ea = riskfield.traci.attach(a, "blind", riskfield.Driver(COURSE, PATH, risk="path", seed=1))
eb = riskfield.traci.attach(b, "blind", riskfield.Driver(COURSE, PATH, risk="path", seed=2))
out["distinct"] = ea is not eb
for _ in range(50):
    a.simulationStep(); ea.step(); b.simulationStep(); eb.step()
out["differ"] = list(ea.state("blind")) != list(eb.state("blind"))
a.close(); b.close()
# A new simulation on the traci module itself, after one that was never detached.
traci.start(ARGS + ["--step-method.ballistic", "true"])
traci.vehicle.add("a", "ego", typeID="ego", departPos="50", departSpeed="20")
e1 = riskfield.traci.attach(traci, "a", riskfield.Driver(COURSE, PATH, risk="path", seed=1))
for _ in range(20):
    traci.simulationStep(); e1.step()
traci.close()
traci.start(ARGS + ["--step-method.ballistic", "true"])
traci.vehicle.add("b", "ego", typeID="ego", departPos="50", departSpeed="20")
e2 = riskfield.traci.attach(traci, "b", riskfield.Driver(COURSE, PATH, risk="path", seed=1))
out["second_ids"] = e2.vehicle_ids
traci.vehicle.add("a", "ego", typeID="ego", departPos="5", departSpeed="20", departLane="1")
e2.add("a", riskfield.Driver(COURSE, PATH, risk="path", seed=3))
for _ in range(20):
    traci.simulationStep(); e2.step()
out["both"] = e2.vehicle_ids
traci.close()
# The traci module with a labelled connection: attach follows traci's current connection.
traci.start(ARGS + ["--step-method.ballistic", "true"], label="three")
traci.vehicle.add("c", "ego", typeID="ego", departPos="50", departSpeed="20")
e3 = riskfield.traci.attach(traci, "c", riskfield.Driver(COURSE, PATH, risk="path", seed=1))
for _ in range(20):
    traci.simulationStep(); e3.step()
out["labelled"] = [e3.vehicle_ids, e3._conn is traci.getConnection("three"), e3.state("c") is not None]
traci.close()
"""


def test_each_simulation_has_its_own_egos():
    out, _ = run_script(TWO_SIMS, "traci")
    assert out["distinct"] and out["differ"]
    assert out["second_ids"] == ["b"], "a new traci.start begins with no attached vehicle"
    assert out["both"] == ["b", "a"], "an id attached in an earlier simulation attaches again"
    assert out["labelled"] == [["c"], True, True]


PAPER = """
conn.start(["sumo", "-c", {night!r}, "--no-step-log", "true", "--step-method.ballistic", "true",
            "--collision-output", "/dev/null", "--statistic-output", "/dev/null"])
course = riskfield.Course.from_scenario({nightdir!r})
conn.vehicle.add("me", "ego", typeID="ego", departPos="5", departSpeed="20")
egos = riskfield.traci.attach(conn, "me", riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=1))
for _ in range(200):
    conn.simulationStep(); egos.step()
out["pois"] = list(conn.poi.getIDList())
out["x"] = COURSE.station(*egos.state("me")[:2])
conn.vehicle.remove("me")
conn.simulationStep(); egos.step()
out["finished"] = egos.finished("me")
conn.close()
""".format(night=str(NIGHT / "night-course.sumocfg"), nightdir=str(NIGHT))


@pytest.mark.parametrize("mode", MODES)
def test_a_paper_driver_sees_only_itself(mode):
    out, err = run_script(PAPER, mode)
    assert [p for p in out["pois"] if p.startswith("riskfield:")] == ["riskfield:me"]
    assert out["finished"] and out["x"] > 100.0
    assert "not known" not in err, err
