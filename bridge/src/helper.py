# Embedded by riskfield-bridge: thin, per-step bulk calls into libsumo, so that Rust crosses
# into Python a constant number of times per step, not per vehicle.
import os
import sys
import types
from time import perf_counter

DEBIAN_DIST = "/usr/lib/python3/dist-packages"


def _import_libsumo():
    """Returns (SWIG module, raw step function).

    Debian's package is preferred (built for this very interpreter); a pip-installed libsumo
    (with eclipse-sumo) elsewhere on sys.path is the fallback. For Debian's we load only the
    SWIG module, not the package's __init__: that one imports traci (~0.1 s per process) and
    wraps simulationStep to poll all 24 domains' subscriptions after every step.
    """
    chosen = os.environ.get("RISKFIELD_LIBSUMO")
    if chosen:
        # An explicit choice: the folder holding the libsumo package (e.g. a pip --target).
        sys.path.insert(0, chosen)
        import libsumo  # noqa: E402

        if not os.path.abspath(libsumo.__file__).startswith(os.path.abspath(chosen)):
            raise ImportError("no libsumo package in RISKFIELD_LIBSUMO=" + chosen)
        return libsumo, getattr(libsumo, "_libsumo_step", libsumo.simulation.step)
    pkg_dir = os.path.join(DEBIAN_DIST, "libsumo")
    if os.path.isfile(os.path.join(pkg_dir, "libsumo.py")):
        os.environ.setdefault("SUMO_HOME", "/usr/share/sumo")
        pkg = types.ModuleType("libsumo")
        pkg.__path__ = [pkg_dir]
        sys.modules["libsumo"] = pkg
        try:
            import libsumo.libsumo as raw  # noqa: E402

            return raw, raw.simulation.step
        except ImportError:
            del sys.modules["libsumo"]
    import libsumo  # noqa: E402

    return libsumo, getattr(libsumo, "_libsumo_step", libsumo.simulation.step)


# The SUMO API module this helper drives (libsumo, traci, or a traci connection) and its
# raw step; chosen by use_libsumo(), use_traci() or use() before anything else is called.
ls = None
raw_step = None
_start = None


def use_libsumo():
    """SUMO in this process (the co-simulation's default)."""
    global ls, raw_step, _start
    ls, raw_step = _import_libsumo()
    _start = ls.simulation.start


def use_traci():
    """SUMO (or sumo-gui) as a separate process over TraCI: the same API as libsumo, so the
    same reads and placements, with a window to watch."""
    global ls, raw_step, _start
    import traci  # noqa: E402

    ls = traci
    raw_step = traci.simulation.step
    _start = traci.start


def use(conn):
    """A connection the caller owns and steps (the riskfield Python package's attach): the
    traci or libsumo module, or a traci.Connection."""
    global ls, raw_step, _start
    ls, raw_step, _start = conn, None, None
# traci.constants: VAR_POSITION, VAR_ANGLE, VAR_SPEED, VAR_LANE_ID, VAR_STOPSTATE,
# VAR_LANEPOSITION.
P, A, S, L, ST, LP = 0x42, 0x43, 0x40, 0x51, 0xb5, 0x56
# Bulk perception (the default): every vehicle is subscribed once, as it departs; the egos'
# reads and the perception of the whole traffic then come from one getAllSubscriptionResults
# per step.
VARS = [P, A, S, L, ST]
# The watched vehicles (egos) also report their lane position, for place()'s lane-end check.
EGO_VARS = VARS + [LP]
# Context perception (perceive_near): only the watched vehicles are subscribed, each also with
# a context subscription (SUMO searches its lanes' R-tree for the vehicles whose front bumper
# is within range of the watched vehicle's front bumper), read with one
# getAllContextSubscriptionResults per step.
CMD_GET_VEHICLE_VARIABLE = 0xa4
CONTEXT_VARS = [P, A, S, ST]
context_radius = None
# The context range: the perception radius (centre to centre) plus the longest vehicle seen
# so far, so that every vehicle whose centre is within the radius of a watched vehicle's
# centre is found (fronts differ from centres by half a length each); Rust then applies the
# exact radius, as in bulk mode. It grows (and the contexts are subscribed again) when a
# longer vehicle departs.
context_range = 0.0
longest = 0.0
contexts = set()
# Perception: a stable handle per vehicle id, its size (read once), ids not yet sent to Rust.
handles = {}
handle_ids = []
sizes = {}
new_ids = []
results = {}
ids = []
index = {}
# Seconds spent inside libsumo calls made by read() (subscription results) and place()
# (moveToXY + setSpeed: SUMO's own work, mostly moveToXY's map matching), so the bridge's own
# overhead (this Python and the pyo3 marshalling) can be told apart.
inside_read = 0.0
inside_place = 0.0


def take_inside():
    global inside_read, inside_place
    t = (inside_read, inside_place)
    inside_read = inside_place = 0.0
    return t


def origin():
    return ls.__file__


def start(args):
    _start(list(args))
    # Another simulation: its lanes and vehicles are read afresh.
    lane_limits.clear()
    lane_limits[""] = 0.0
    speed_params.clear()


def time():
    return ls.simulation.getTime()


def perceive_near(radius):
    """From now on read_traffic holds only the vehicles near the watched ones (see above)."""
    global context_radius
    context_radius = float(radius)


def _subscribe_context(v):
    ls.vehicle.subscribeContext(v, CMD_GET_VEHICLE_VARIABLE, context_range, CONTEXT_VARS)
    contexts.add(v)


def _widen_contexts(length):
    """A vehicle of this length departed: widens every context range if it is the longest."""
    global longest, context_range
    if length <= longest:
        return
    old, longest = context_range, length
    context_range = context_radius + longest
    present = set(ls.vehicle.getIDList())
    for v in list(contexts):
        contexts.discard(v)
        if v in present:
            ls.vehicle.unsubscribeContext(v, CMD_GET_VEHICLE_VARIABLE, old)
            _subscribe_context(v)


def _subscribe(v):
    """Subscribes vehicle v (bulk mode: every vehicle; context mode: the watched ones, with
    their context), reads its size once and gives it a handle for perception."""
    sizes[v] = (ls.vehicle.getLength(v), ls.vehicle.getWidth(v))
    if context_radius is None:
        ls.vehicle.subscribe(v, EGO_VARS if v in index else VARS)
    else:
        _widen_contexts(sizes[v][0])
        if v in index:
            ls.vehicle.subscribe(v, EGO_VARS)
            _subscribe_context(v)
    if v not in handles:
        handles[v] = len(handle_ids)
        handle_ids.append(v)
        new_ids.append(v)


def step():
    """One simulation step; returns the simulation time after it."""
    raw_step(0.0)
    return after_step()


def after_step():
    """What follows each simulation step (whoever made it); returns the simulation time."""
    global results
    # Subscribe every vehicle as it departs (here, so no departure is ever missed).
    for v in ls.simulation.getDepartedIDList():
        _subscribe(v)
    results = {}
    return ls.simulation.getTime()


def _results():
    global results, inside_read
    if not results:
        t0 = perf_counter()
        results = ls.vehicle.getAllSubscriptionResults()
        inside_read += perf_counter() - t0
    return results


def _near_watched():
    """Context mode: the vehicles of every watched vehicle's context, and the watched vehicles
    themselves (one that is off the road is on no lane, so no context finds it), in id order
    as getAllSubscriptionResults gives them in bulk mode (so that both modes give Rust the
    same vehicles in the same order)."""
    global inside_read
    t0 = perf_counter()
    ctx = ls.vehicle.getAllContextSubscriptionResults()
    inside_read += perf_counter() - t0
    near = {}
    for found in ctx.values():
        near.update(found)
    own = _results()
    for v in ids:
        r = own.get(v)
        if r is not None:
            near[v] = r
    return {v: near[v] for v in sorted(near)}


def read_traffic():
    """(ids first seen since the last call, flat [handle, x, y, angle, speed, length, width,
    stopped] of every vehicle in the network, or in context mode of those near a watched
    vehicle)."""
    global new_ids
    res = _results() if context_radius is None else _near_watched()
    out = []
    ext = out.extend
    for v, r in res.items():
        h = handles.get(v)
        if h is None:
            continue
        p = r[P]
        ln, w = sizes[v]
        ext((h, p[0], p[1], r[A], r[S], ln, w, r[ST] & 1))
    fresh, new_ids = new_ids, []
    return fresh, out


# Action step length (s) of the vTypes of vehicles driven from outside. SUMO runs a vehicle's
# car-following plan and its (sublane) lane-change model only on its action steps, even for a
# vehicle placed by moveToXY with lane changing off, whose pose and speed we overwrite every
# step: that was most of SUMO's step cost of an ego (~73k of ~117k instructions per ego-step
# on the night course). Placement (moveToXY, setSpeed), collision checks and everything SUMO
# reports about the ego still happen every step; a test checks that SUMO's FCD (lane, pos,
# posLat, x, y, angle, speed), collision and statistic output equal those with SUMO's default
# of one action per step, with no emergency stop. It is set on the vType (once), not per
# vehicle: a per-vehicle setActionStepLength gives each ego its own vType copy ("ego@id"),
# which then appears in the FCD and collision output. A very long action step is not safe:
# with 1000 s SUMO emergency-stops egos at lane transitions (their drive plan runs out).
# 0 keeps SUMO's default. RISKFIELD_EGO_ACTION_STEP overrides it.
EGO_ACTION_STEP = float(os.environ.get("RISKFIELD_EGO_ACTION_STEP", "1.0"))
# The vType of each vehicle driven from outside, and the action step its vType has now (s;
# absent: SUMO's default of one action per step).
ego_types = {}
action_steps = {}
external_types = set()
builtin_types = set()


def add(vid, route, vtype, depart, pos, speed, lane, external):
    if (vtype in builtin_types) if external else (vtype in external_types):
        raise ValueError("vType " + vtype + " is used both by vehicles driven from outside and by "
                         "SUMO-driven ones; give the externally driven vehicles a vType of their own")
    ls.vehicle.add(vid, route, typeID=vtype, depart=repr(depart), departPos=repr(pos),
                   departSpeed=repr(speed), departLane=str(lane))
    if external:
        drive_from_outside(vid, vtype)
    else:
        builtin_types.add(vtype)


# Egos' colour in sumo-gui (RGBA): SUMO's own vehicles are yellow by default.
EGO_COLOR = (255, 0, 255, 255)


def drive_from_outside(vid, vtype=None):
    """Vehicle vid (added, departed or not) is driven from outside from now on."""
    if vtype is None:
        vtype = ls.vehicle.getTypeID(vid)
    if vtype in builtin_types:
        raise ValueError("vType " + vtype + " is used both by vehicles driven from outside and by "
                         "SUMO-driven ones; give the externally driven vehicles a vType of their own")
    # No speed checks (max speed, accel/decel, safe gap), no lane changing of SUMO's own;
    # these persist, so they are issued once here, not per step.
    ls.vehicle.setSpeedMode(vid, 0)
    ls.vehicle.setLaneChangeMode(vid, 0)
    # SUMO 1.15's sublane model still plans its strategic manoeuvres for a vehicle whose lane
    # changing is off, and for a slow ego angled across a lane line behind a stopped vehicle
    # that plan aborts SUMO (an assertion, a NaN in MSCFModel::maximumSafeFollowSpeed called
    # from MSLCM_SL2015::commitFollowSpeed). The plan is never carried out, so it is switched
    # off for the vehicle (the test `a_slow_ego_pulling_out_round_a_tire...` in
    # crates/cli/tests/lane_choice.rs reproduces the abort without this).
    ls.vehicle.setParameter(vid, "laneChangeModel.lcStrategic", "-1")
    ls.vehicle.setColor(vid, EGO_COLOR)
    ego_types[vid] = vtype
    if vtype not in external_types:
        external_types.add(vtype)
        if EGO_ACTION_STEP > 0:
            ls.vehicletype.setActionStepLength(vtype, EGO_ACTION_STEP, True)
            action_steps[vtype] = EGO_ACTION_STEP


def watch(new_ids):
    global ids, index
    ids = list(new_ids)
    index = {v: i for i, v in enumerate(ids)}
    for v in ls.vehicle.getIDList():
        _subscribe(v)


# Speed limit per lane id (m/s), read once per lane (lane.getMaxSpeed); a junction's internal
# lane (":...") and no lane ("") give 0: the egos keep the limit of the last normal lane.
lane_limits = {"": 0.0}
# Per watched vehicle: (speed factor SUMO drew for it, its vType's maxSpeed), read once.
speed_params = {}


def _lane_limit(lane):
    lim = lane_limits.get(lane)
    if lim is None:
        lim = lane_limits[lane] = 0.0 if lane.startswith(":") else ls.lane.getMaxSpeed(lane)
    return lim


def _speed_params(v):
    sp = speed_params.get(v)
    if sp is None:
        sp = speed_params[v] = (ls.vehicle.getSpeedFactor(v), ls.vehicle.getMaxSpeed(v))
    return sp


def read():
    """Per watched vehicle: present, x, y, angle, speed, on a lane, the lane's speed limit,
    the vehicle's speed factor and maxSpeed (the last three 0 when unknown)."""
    if handed:
        _arrivals()
    res = _results()
    out = []
    ext = out.extend
    for v in ids:
        r = res.get(v)
        if r is None:
            ext((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        else:
            p = r[P]
            lane = r[L]
            f, m = _speed_params(v)
            ext((1.0, p[0], p[1], r[A], r[S], 1.0 if lane else 0.0, _lane_limit(lane), f, m))
    return out


# moveToXY's map-matching radius (m; SUMO's default is 100). With keepRoute=2 the radius only
# selects the candidate lanes (an R-tree query on their boxes); each candidate is then scored
# over its whole shape (several nearest-point passes, plus a shape copy moved sideways for the
# chosen one), so the cost grows with the shape points of the lanes near the ego (at most 23 per
# lane on the night course's curves, 134 before they were cut into edges of at most 100 m with
# 2 cm chords), not with the radius. Instructions per moveToXY, 100 egos on that earlier night
# course (callgrind): 271k at 100 m, 185k at 10 m, 180k at 4 m, 178k at 2.5 m
# (about a step's travel plus half a lane): below 10 m the ego's own edge's lanes dominate, so
# the 4 % is not taken (the radius also decides which lanes compete, i.e. which lane SUMO puts
# an ego on). keepRoute=3 (route-restricted matching) scans the whole route: 518k. Lane ids
# reported off the road are the same as with 100 m. RISKFIELD_MATCH_THRESHOLD overrides it.
MATCH_THRESHOLD = float(os.environ.get("RISKFIELD_MATCH_THRESHOLD", "10"))


# Lane ends and a long action step. In the step after a moveToXY, SUMO first moves the
# vehicle itself, by the distance along its route to the new pose (MSVehicle::executeMove,
# Influencer::implicitDeltaPosRemote), and passes lane ends along the drive items (the links
# ahead) planned on its last action step (MSVehicle::processLaneAdvances); only then does it
# put the vehicle where moveToXY said. With the egos' 1 s action step those items had run out at
# lane ends into junctions whenever the ego drove off its lane's centre (seen at 0.5 m, not at
# 0.1 m, with and without the sublane model, with action steps of 0.2 s and more, never with one
# per step): SUMO then logged "performs emergency stop at the end of lane ... for unknown
# reasons" and counted an emergency stop, 1-2 per ego on sumo-scenarios/highway. So an ego whose
# front may pass its lane's end in the coming step gets an action step in it:
# vehicle.setActionStepLength with the length its vType has (MSVehicle::setActionStepLength
# then copies no vType, it only resets the action offset), so SUMO plans its links afresh.
# LANE_END_STEPS: how many steps' travel (plus 1 m) ahead of the lane end that starts.
LANE_END_STEPS = 2.0
lane_lengths = {}
step_length = None


def _lane_end_near(v, s):
    """Whether ego v, placed this step and driving at s m/s, may pass its lane's end in the
    coming step while its vType plans only every few steps."""
    vt = ego_types.get(v)
    if vt is None or v in handed or action_steps.get(vt, 0.0) <= step_length:
        return False
    r = results.get(v)
    if r is None or not r[L] or LP not in r:
        return False
    lane = r[L]
    n = lane_lengths.get(lane)
    if n is None:
        n = lane_lengths[lane] = ls.lane.getLength(lane)
    reach = LANE_END_STEPS * step_length * max(s, r[S]) + 1.0
    return r[LP] + reach >= n


def place(slots, xs, ys, angles, speeds):
    global inside_place, step_length
    mv = ls.vehicle.moveToXY
    ss = ls.vehicle.setSpeed
    pc = perf_counter
    thr = MATCH_THRESHOLD
    if step_length is None:
        step_length = ls.simulation.getDeltaT()
    t = 0.0
    for v, x, y, a, s in zip(map(ids.__getitem__, slots), xs, ys, angles, speeds):
        t0 = pc()
        mv(v, "", -1, x, y, a, 2, thr)
        ss(v, s)
        if action_steps and _lane_end_near(v, s):
            ls.vehicle.setActionStepLength(v, action_steps[ego_types[v]], True)
        t += pc() - t0
    inside_place += t


def take_over(slot):
    """A vehicle SUMO inserted itself (a flow's) is driven from outside from now on."""
    v = ids[slot]
    ls.vehicle.setSpeedMode(v, 0)
    ls.vehicle.setLaneChangeMode(v, 0)
    ls.vehicle.setColor(v, EGO_COLOR)


def hand_back(slot):
    """A vehicle driven from outside is SUMO's again for the rest of its route (the last metres
    of its last edge), so that it arrives there: SUMO's speed checks and its own speed, no lane
    changes (lane-change mode stays 0)."""
    v = ids[slot]
    ls.vehicle.setSpeedMode(v, 31)
    ls.vehicle.setSpeed(v, -1.0)
    # SUMO drives it now, so its vType takes SUMO's default of one action per step again until
    # it has arrived (the long action step would change its last metres: a test compares SUMO's
    # outputs with and without it). Not per vehicle: that gives it a vType copy ("ego@id"),
    # which FCD output then names. The type's other vehicles, driven from outside, report the
    # same either way.
    if EGO_ACTION_STEP > 0:
        vt = ls.vehicle.getTypeID(v)
        if vt not in handed.values():
            ls.vehicletype.setActionStepLength(vt, ls.simulation.getDeltaT(), True)
            action_steps.pop(vt, None)
        handed[v] = vt


# Vehicles handed back to SUMO and not yet arrived: their vTypes (see hand_back).
handed = {}


def _arrivals():
    """Gives each vType whose handed-back vehicles have all arrived its long action step back."""
    for v in ls.simulation.getArrivedIDList():
        vt = handed.pop(v, None)
        if vt is not None and vt not in handed.values():
            ls.vehicletype.setActionStepLength(vt, EGO_ACTION_STEP, True)
            action_steps[vt] = EGO_ACTION_STEP


def remove(slot):
    v = ids[slot]
    if v in ls.vehicle.getIDList():
        # SUMO 1.15: removing a vehicle that still has a subscription makes every later
        # simulationStep fail with "Vehicle ... is not known"; unsubscribe first.
        ls.vehicle.unsubscribe(v)
        if v in contexts:
            ls.vehicle.unsubscribeContext(v, CMD_GET_VEHICLE_VARIABLE, context_range)
            contexts.discard(v)
        ls.vehicle.remove(v)
        results.pop(v, None)


def collisions():
    return [(c.collider, c.victim, c.type, c.lane) for c in ls.simulation.getCollisions()]


def close():
    # traci.close() ends the TraCI connection (and sumo-gui with --quit-on-end); libsumo's
    # simulation.close() the simulation in this process.
    if ls is not None and getattr(ls, "close", None) is not None and not hasattr(ls.simulation, "close"):
        ls.close()
    else:
        ls.simulation.close()


# Replay (riskfield sumo replay): a finished run's FCD records placed again, step by step, in a
# sumo-gui whose scenario demand is scaled to 0 (its vTypes, routes and drawings stay, its own
# vehicles are not inserted).
replayed = set()
replay_route = None


def _replay_route():
    global replay_route
    if replay_route is None:
        edge = next(e for e in ls.edge.getIDList() if not e.startswith(":"))
        replay_route = "riskfield_replay"
        ls.route.add(replay_route, [edge])
    return replay_route


def replay_frame(t, vids, types, xs, ys, angles, speeds, egos):
    """Steps until time t - one step, places the vehicles of the FCD record of time t (others
    leave), then steps once: sumo-gui then shows the record of time t."""
    dt = ls.simulation.getDeltaT()
    while ls.simulation.getTime() < t - 1.5 * dt:
        raw_step(0.0)
    known_types = set(ls.vehicletype.getIDList())
    for v, ty, x, y, a, s in zip(vids, types, xs, ys, angles, speeds):
        if v not in replayed:
            ls.vehicle.add(v, _replay_route(), typeID=ty if ty in known_types else "DEFAULT_VEHTYPE", depart="now")
            ls.vehicle.setSpeedMode(v, 0)
            ls.vehicle.setLaneChangeMode(v, 0)
            if v in egos:
                ls.vehicle.setColor(v, EGO_COLOR)
            replayed.add(v)
        ls.vehicle.moveToXY(v, "", -1, x, y, a, 2)
        ls.vehicle.setSpeed(v, max(s, 0.0))
    gone = replayed - set(vids)
    if gone:
        present = set(ls.vehicle.getIDList())
        for v in gone:
            if v in present:
                ls.vehicle.remove(v)
            replayed.discard(v)
    raw_step(0.0)
    return ls.simulation.getTime()


def focus(x, y, zoom):
    ls.gui.setOffset("View #0", x, y)
    ls.gui.setZoom("View #0", zoom)


def screenshot(path):
    """A picture of the main view, written during the next step."""
    ls.gui.screenshot("View #0", path)
    raw_step(0.0)


# Log replay (riskfield realism): recorded vehicles placed each step, one vehicle driven by
# SUMO's own model from a recorded pose. Replayed vehicles are added on first sight with their
# recorded size, driven from outside (no speed checks, no lane changes of SUMO's own) and
# removed when the record holds them no more.
replay_known = set()
driven = set()


def _drop(v):
    try:
        ls.vehicle.unsubscribe(v)
    except Exception:
        pass
    try:
        ls.vehicle.remove(v)
    except Exception:
        pass
    results.pop(v, None)


def place_replayed(vids, xs, ys, angles, speeds, lengths, widths):
    """Places the recorded vehicles of one frame for the next step (see above)."""
    global inside_place
    mv = ls.vehicle.moveToXY
    ss = ls.vehicle.setSpeed
    thr = MATCH_THRESHOLD
    t0 = perf_counter()
    for v, x, y, a, s, ln, w in zip(vids, xs, ys, angles, speeds, lengths, widths):
        if v not in replay_known:
            ls.vehicle.add(v, _replay_route(), typeID="DEFAULT_VEHTYPE", depart="now", departSpeed=repr(max(s, 0.0)))
            ls.vehicle.setLength(v, ln)
            ls.vehicle.setWidth(v, w)
            ls.vehicle.setSpeedMode(v, 0)
            ls.vehicle.setLaneChangeMode(v, 0)
            replay_known.add(v)
        mv(v, "", -1, x, y, a, 2, thr)
        ss(v, max(s, 0.0))
    gone = replay_known - set(vids)
    for v in gone:
        _drop(v)
        replay_known.discard(v)
    inside_place += perf_counter() - t0


def add_driven(vid, vtype, edges, x, y, angle, speed, length, width):
    """Adds vehicle vid of vType vtype on a route through edges, placed at the pose (front
    bumper, navigational angle) on its route, with speed held for the next step; SUMO's model
    drives it after release()."""
    rid = "route." + vid
    ls.route.add(rid, list(edges))
    ls.vehicle.add(vid, rid, typeID=vtype, depart="now", departSpeed=repr(max(speed, 0.0)))
    ls.vehicle.setLength(vid, length)
    ls.vehicle.setWidth(vid, width)
    ls.vehicle.moveToXY(vid, "", -1, x, y, angle, 1, MATCH_THRESHOLD)
    ls.vehicle.setSpeed(vid, max(speed, 0.0))
    driven.add(vid)


def release(vid):
    ls.vehicle.setSpeed(vid, -1.0)


def read_vehicle(vid):
    """(present, x, y, angle, speed, on_road) of one vehicle."""
    try:
        p = ls.vehicle.getPosition(vid)
    except Exception:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if p[0] < -1e9:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return (1.0, p[0], p[1], ls.vehicle.getAngle(vid), ls.vehicle.getSpeed(vid), 1.0 if ls.vehicle.getLaneID(vid) else 0.0)


def clear_vehicles():
    """Removes every replayed and driven vehicle (the end of an episode)."""
    for v in list(replay_known) + list(driven):
        _drop(v)
    replay_known.clear()
    driven.clear()
