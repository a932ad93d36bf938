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


ls, raw_step = _import_libsumo()
# traci.constants: VAR_POSITION, VAR_ANGLE, VAR_SPEED, VAR_LANE_ID.
P, A, S, L = 0x42, 0x43, 0x40, 0x51
VARS = [P, A, S, L]
ids = []
index = {}
# Seconds spent inside libsumo calls made by read() and place() (SUMO's own work, such as
# moveToXY's map matching), so the bridge's own overhead can be told apart.
inside = 0.0


def take_inside():
    global inside
    t = inside
    inside = 0.0
    return t


def origin():
    return ls.__file__


def start(args):
    ls.simulation.start(list(args))


def time():
    return ls.simulation.getTime()


def step():
    raw_step(0.0)
    # Subscribe watched vehicles as they depart (here, so no departure is ever missed).
    for v in ls.simulation.getDepartedIDList():
        if v in index:
            ls.vehicle.subscribe(v, VARS)


def add(vid, route, vtype, depart, pos, speed, lane, external):
    ls.vehicle.add(vid, route, typeID=vtype, depart=repr(depart), departPos=repr(pos),
                   departSpeed=repr(speed), departLane=str(lane))
    if external:
        # No speed checks (max speed, accel/decel, safe gap), no lane changing of SUMO's own.
        ls.vehicle.setSpeedMode(vid, 0)
        ls.vehicle.setLaneChangeMode(vid, 0)


def watch(new_ids):
    global ids, index
    ids = list(new_ids)
    index = {v: i for i, v in enumerate(ids)}
    for v in ls.vehicle.getIDList():
        if v in index:
            ls.vehicle.subscribe(v, VARS)


def read():
    global inside
    t0 = perf_counter()
    res = ls.vehicle.getAllSubscriptionResults()
    inside += perf_counter() - t0
    out = []
    ext = out.extend
    for v in ids:
        r = res.get(v)
        if r is None:
            ext((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        else:
            p = r[P]
            ext((1.0, p[0], p[1], r[A], r[S], 1.0 if r[L] else 0.0))
    return out


# moveToXY's map-matching radius (m; SUMO's default is 100). Matching cost grows with the
# lanes inside it: 10 m cuts moveToXY from ~20 to ~6 us on the night course, and is far more
# than a car moves in a step. Lane ids reported off the road are the same as with 100 m.
# RISKFIELD_MATCH_THRESHOLD overrides it.
MATCH_THRESHOLD = float(os.environ.get("RISKFIELD_MATCH_THRESHOLD", "10"))


def place(slots, xs, ys, angles, speeds):
    global inside
    mv = ls.vehicle.moveToXY
    ss = ls.vehicle.setSpeed
    pc = perf_counter
    t = 0.0
    for k in range(len(slots)):
        v = ids[slots[k]]
        t0 = pc()
        mv(v, "", -1, xs[k], ys[k], angles[k], 2, MATCH_THRESHOLD)
        ss(v, speeds[k])
        t += pc() - t0
    inside += t


def remove(slot):
    v = ids[slot]
    if v in ls.vehicle.getIDList():
        # SUMO 1.15: removing a vehicle that still has a subscription makes every later
        # simulationStep fail with "Vehicle ... is not known"; unsubscribe first.
        ls.vehicle.unsubscribe(v)
        ls.vehicle.remove(v)


def collisions():
    return [(c.collider, c.victim, c.type, c.lane) for c in ls.simulation.getCollisions()]


def close():
    ls.simulation.close()
