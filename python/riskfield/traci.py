"""Risk-field drivers for vehicles of your own TraCI (or libsumo) loop.

::

    import traci, riskfield
    traci.start(["sumo", "-c", "my.sumocfg", "--step-method.ballistic", "true"])
    traci.vehicle.add("ego", "route0", typeID="ego")
    driver = riskfield.Driver(riskfield.Course.from_net("my.net.xml", ["e1", "e2"]),
                              [0.544, 50, 0.05, 1.416, 40.782, 5], risk="path", seed=1)
    egos = riskfield.traci.attach(traci, "ego", driver)
    traci.addStepListener(egos)          # or call egos.step() after every simulationStep()
    while traci.simulation.getMinExpectedNumber() > 0:
        traci.simulationStep()
    egos.detach_all()                    # the vehicles go back to SUMO's own model
    traci.close()

``conn`` is the ``traci`` module, a ``traci.Connection`` or the ``libsumo`` module. Each step
runs, for all vehicles attached to that connection, what ``riskfield sumo run`` does every
step: read every attached vehicle and what its driver perceives, decide, and place each with
``moveToXY(keepRoute=2)`` and ``setSpeed``.

What attaching changes, and only for the attached vehicles (:meth:`Attached.detach` and
:meth:`Attached.detach_all` undo it): speed mode 0 and lane-change mode 0 (SUMO's checks and
lane changing off), a colour of their own in sumo-gui (magenta), a ``setSpeed`` every step, and,
when the simulation runs SUMO's ballistic update (``--step-method.ballistic true``, as
``riskfield sumo run`` sets), an action step of 1 s for the vehicle alone
(``vehicle.setActionStepLength``, which gives it a vType copy ``TYPE@ID`` of its own): SUMO then
skips its car-following plan on the other steps, most of SUMO's cost of an ego. Nothing else
of the simulation changes: no other vehicle or vType, no option (the euler update is never
switched to ballistic: an explicit ``action_step`` under euler is a ``ValueError``).

Subscriptions: none on any vehicle, so that your own ``vehicle.remove`` of any vehicle, an
attached one included, works as without riskfield (SUMO 1.15 fails the next step for a removed
vehicle that still has a subscription). Each attached vehicle has an invisible POI of its own
(``riskfield:ID``, transparent, moved to the car's centre every step, removed when the drive
ends) with a context subscription: of the vehicles within the driver's perception radius plus
30 m for a ``path`` driver (SUMO finds them in its lane index; the exact radius is applied
after), of the car alone for a ``paper`` driver. So the cost grows with the neighbours, not
with the vehicles of the network; a vehicle off the road (on no lane, in no context) is read
with getters.

A vehicle's state is read from SUMO once, when it departs; from then on the driver keeps its
exact model state (SUMO puts the car exactly there). A ``path`` driver with ``lanes`` chooses
its lane as ``riskfield sumo run`` does (``moveToXY`` then puts the car on the lane it drives
in, so SUMO's lane follows its lane changes), and brakes in an emergency. One step before its
front bumper reaches the end of its course, its drive is finished and the vehicle is given back
to SUMO (as :meth:`Attached.detach` does), which drives it its last metres to arrive, as the
command line hands its egos back; a vehicle that leaves the network otherwise (arrived,
teleported, removed by you) is finished.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Dict, List, Optional, Tuple

from ._riskfield import Driver, State, _Fleet

try:  # Debian's libsumo and traci share traci.step.StepListener
    from traci import StepListener as _StepListener
except ImportError:  # pragma: no cover - traci ships with every SUMO
    class _StepListener:  # type: ignore[no-redef]
        """Stand-in when SUMO's traci package is absent."""

__all__ = ["attach", "detach_all", "Attached"]

# traci.constants: VAR_POSITION, VAR_ANGLE, VAR_SPEED, VAR_LANE_ID, VAR_STOPSTATE and the
# vehicle domain of a context subscription.
_P, _A, _S, _ST = 0x42, 0x43, 0x40, 0xB5
_CMD_GET_VEHICLE_VARIABLE = 0xA4
_CONTEXT_VARS = [_P, _A, _S, _ST]
#: A POI context finds vehicles by their front bumper; the perception radius is centre to
#: centre, so the context reaches this much further (half of a 60 m vehicle).
CONTEXT_MARGIN = 30.0
#: Egos' colour in sumo-gui (RGBA).
EGO_COLOR = (255, 0, 255, 255)
#: SUMO's colour of a vehicle that has none of its own.
_SUMO_DEFAULT_COLOR = (255, 255, 0, 255)
#: moveToXY's map-matching radius (m), as the command line's helper (bridge/src/helper.py).
MATCH_THRESHOLD = 10.0
#: The action step an attached vehicle gets when the simulation is ballistic (s).
EGO_ACTION_STEP = 1.0

_by_conn: Dict[int, "Attached"] = {}
#: libsumo's compiled functions behind simulation.getTime, poi.getAllContextSubscriptionResults,
#: vehicle.moveToXY, vehicle.setSpeed and poi.setPosition.
_RAW = ("simulation_getTime", "poi_getAllContextSubscriptionResults", "vehicle_moveToXY", "vehicle_setSpeed",
        "poi_setPosition")


def _resolve(conn: Any) -> Any:
    """The object that holds a simulation: the current traci.Connection for the traci
    module (every traci.start makes a new one), else conn itself."""
    if conn is sys.modules.get("traci"):
        return conn.getConnection(conn.getLabel())
    return conn


def _front_to_centre(x: float, y: float, angle: float, length: float) -> Tuple[float, float, float]:
    psi = math.radians(90.0 - angle)
    return x - 0.5 * length * math.cos(psi), y - 0.5 * length * math.sin(psi), psi


class _Ego:
    __slots__ = ("vid", "slot", "path", "chooses", "poi", "departed", "live", "saved", "range")

    def __init__(self, vid: str, slot: int, path: bool, chooses: bool, range_: float) -> None:
        self.vid, self.slot, self.path, self.chooses, self.range = vid, slot, path, chooses, range_
        self.poi: Optional[str] = None
        self.departed = False
        self.live = True
        self.saved: Dict[str, Any] = {}


class Attached(_StepListener):
    """The risk-field drivers attached to vehicles of one simulation (one connection).

    Either register it, ``conn.addStepListener(egos)`` (``traci`` and Debian's ``libsumo``
    call it after every ``simulationStep()``), or call :meth:`step` yourself after every
    ``simulationStep()``; not both.
    """

    def __init__(self, conn: Any) -> None:
        self._conn = conn
        self._dt = float(conn.simulation.getDeltaT())
        self._fleet = _Fleet(self._dt)
        self._egos: List[_Ego] = []
        self._live: Dict[str, _Ego] = {}
        self._pending = 0
        self._paths = 0  # attached path drivers (not done): whether the traffic is read
        self._choosers = 0  # attached drivers with lane choice (not done): they need the time
        self._ballistic = str(conn.simulation.getOption("step-method.ballistic")).lower() == "true"
        # The simulation's clock as last seen: the libsumo module may be started again, which
        # is told by its clock going back (a traci.Connection is one simulation).
        self._time = float(conn.simulation.getTime())
        # Perception: a stable handle per vehicle id, its size (read once), ids not yet sent.
        self._handles: Dict[str, int] = {}
        self._sizes: Dict[str, Tuple[float, float]] = {}
        self._fresh: List[str] = []
        self._errors = _exceptions(conn)
        # The calls of every step, bound once: libsumo's own compiled functions (without the
        # Python wrappers that only pass their arguments on) when conn is libsumo.
        raw = getattr(conn, "_libsumo", None) if conn is sys.modules.get("libsumo") else None
        if raw is not None and all(hasattr(raw, f) for f in _RAW):
            self._get_time, self._context, *self._place = (getattr(raw, f) for f in _RAW)
        else:
            self._get_time, self._context = conn.simulation.getTime, conn.poi.getAllContextSubscriptionResults
            self._place = [conn.vehicle.moveToXY, conn.vehicle.setSpeed, conn.poi.setPosition]

    # -- attaching ---------------------------------------------------------------------------

    def add(self, vehicle_id: str, driver: Driver, action_step: Any = "auto") -> "Attached":
        """Attaches ``driver`` to ``vehicle_id`` (added to the simulation, departed or not).

        ``action_step``: ``"auto"`` gives the vehicle an action step of 1 s when the
        simulation runs the ballistic update and leaves SUMO's otherwise; a number sets it
        (the simulation must be ballistic: under euler SUMO would switch the whole simulation
        to ballistic, so that is a ``ValueError``); ``None`` leaves it."""
        ls = self._conn
        if not isinstance(driver, Driver):
            raise TypeError(f"driver: give a riskfield.Driver, not {type(driver).__name__}")
        if not isinstance(vehicle_id, str):
            raise TypeError(f"vehicle_id: give a str, not {type(vehicle_id).__name__}")
        if vehicle_id in self._live:
            raise ValueError(f"vehicle {vehicle_id!r} is attached already (detach it first)")
        if action_step == "auto":
            step = EGO_ACTION_STEP if self._ballistic else None
        elif action_step is None:
            step = None
        else:
            step = float(action_step)
            if not (math.isfinite(step) and step > 0):
                raise ValueError(f"action_step = {action_step!r} must be a duration > 0 s, None or 'auto'")
            if not self._ballistic and abs(step - self._dt) > 1e-9:
                raise ValueError(f"action_step = {step} s needs SUMO's ballistic update: start SUMO with "
                                 "--step-method.ballistic true (under the euler update SUMO would switch the "
                                 "whole simulation to ballistic mid-run), or pass action_step=None")
        try:
            length = float(ls.vehicle.getLength(vehicle_id))
        except self._errors as e:  # unknown vehicle
            raise ValueError(f"vehicle {vehicle_id!r}: {e}") from None
        if abs(length - driver.length) > 1e-3:
            raise ValueError(f"vehicle {vehicle_id!r} is {length} m long but the driver's car is "
                             f"{driver.length} m (Driver(..., length=...) must match the vType)")
        slot = self._fleet.add(vehicle_id, driver)
        path = driver.risk == "path"
        # A path driver's POI finds its neighbours; a paper driver's only the car itself.
        e = _Ego(vehicle_id, slot, path, driver.lane_choice,
                 driver.perception_radius + CONTEXT_MARGIN if path else 0.5 * length + 5.0)
        v = ls.vehicle
        colour = tuple(v.getColor(vehicle_id))
        if colour == _SUMO_DEFAULT_COLOR:
            # No colour of its own: sumo-gui draws its vType's; give that back on detach.
            colour = tuple(ls.vehicletype.getColor(v.getTypeID(vehicle_id)))
        e.saved = {"speed_mode": v.getSpeedMode(vehicle_id), "lane_change_mode": v.getLaneChangeMode(vehicle_id),
                   "color": colour}
        if step is not None:
            e.saved["action_step"] = v.getActionStepLength(vehicle_id)
            v.setActionStepLength(vehicle_id, step, True)
        # No speed checks (max speed, accel/decel, safe gap), no lane changing of SUMO's own;
        # these persist, so they are issued once here, not per step.
        v.setSpeedMode(vehicle_id, 0)
        v.setLaneChangeMode(vehicle_id, 0)
        # SUMO 1.15's sublane model still plans strategic manoeuvres with lane changing off,
        # and for a slow car angled across a lane line behind a stopped vehicle (a pull-out)
        # that plan aborts SUMO (a NaN assertion in MSCFModel::maximumSafeFollowSpeed); the
        # plan is never carried out, so it is off while attached, and given back on detach.
        try:
            e.saved["lc_strategic"] = v.getParameter(vehicle_id, "laneChangeModel.lcStrategic")
            v.setParameter(vehicle_id, "laneChangeModel.lcStrategic", "-1")
        except self._errors:
            e.saved["lc_strategic"] = ""  # a lane-change model without the parameter
        v.setColor(vehicle_id, EGO_COLOR)
        self._egos.append(e)
        self._live[vehicle_id] = e
        self._paths += path
        self._choosers += e.chooses
        self._pending += 1
        if vehicle_id in v.getIDList():
            self._depart(e)
        return self

    def detach(self, vehicle_id: str) -> None:
        """Gives ``vehicle_id`` back to SUMO's own model: its speed mode, lane-change mode,
        colour and action step as they were before :meth:`add`, and ``setSpeed(id, -1)``
        (SUMO's car following decides its speed again). Its driver can be attached again."""
        e = self._live.get(vehicle_id)
        if e is None:
            raise KeyError(f"vehicle {vehicle_id!r} is not attached")
        self._forget(e)
        self._give_back(e)

    def _give_back(self, e: _Ego) -> None:
        """SUMO's own model drives e's vehicle again (see :meth:`detach`)."""
        v, vehicle_id = self._conn.vehicle, e.vid
        try:
            v.setSpeed(vehicle_id, -1)
            v.setSpeedMode(vehicle_id, e.saved["speed_mode"])
            v.setLaneChangeMode(vehicle_id, e.saved["lane_change_mode"])
            if e.saved["lc_strategic"] != "":
                v.setParameter(vehicle_id, "laneChangeModel.lcStrategic", e.saved["lc_strategic"])
            v.setColor(vehicle_id, e.saved["color"])
            if "action_step" in e.saved:
                v.setActionStepLength(vehicle_id, e.saved["action_step"], True)
        except self._errors:
            pass  # it left the simulation meanwhile: nothing to give back

    def detach_all(self) -> None:
        """:meth:`detach` of every attached vehicle."""
        for vid in list(self._live):
            self.detach(vid)

    def _forget(self, e: _Ego) -> None:
        """Ends ego e's drive here: the fleet lets go of it, its POI goes."""
        if not e.live:
            return
        e.live = False
        self._live.pop(e.vid, None)
        self._paths -= e.path
        self._choosers -= e.chooses
        if not e.departed:
            self._pending -= 1
        self._fleet.detach(e.vid)
        self._drop_poi(e)

    def _drop_poi(self, e: _Ego) -> None:
        if e.poi is None:
            return
        try:
            self._conn.poi.unsubscribeContext(e.poi, _CMD_GET_VEHICLE_VARIABLE, e.range)
            self._conn.poi.remove(e.poi)
        except self._errors:
            pass
        e.poi = None

    # -- stepping ----------------------------------------------------------------------------

    def _depart(self, e: _Ego) -> None:
        e.departed = True
        self._pending -= 1
        ls = self._conn
        x, y = ls.vehicle.getPosition(e.vid)
        cx, cy, _ = _front_to_centre(x, y, ls.vehicle.getAngle(e.vid), ls.vehicle.getLength(e.vid))
        e.poi = "riskfield:" + e.vid
        if e.poi in ls.poi.getIDList():
            ls.poi.remove(e.poi)
        ls.poi.add(e.poi, cx, cy, (0, 0, 0, 0), "riskfield", 0, "", 0.0, 0.0)
        ls.poi.subscribeContext(e.poi, _CMD_GET_VEHICLE_VARIABLE, e.range, _CONTEXT_VARS)

    def _handle(self, vid: str) -> int:
        h = self._handles.get(vid)
        if h is None:
            v = self._conn.vehicle
            self._sizes[vid] = (v.getLength(vid), v.getWidth(vid))
            h = self._handles[vid] = len(self._handles)
            self._fresh.append(vid)
        return h

    def step(self, t: Any = 0) -> bool:
        """One step of every attached vehicle: read, decide, place. Call it after each
        ``simulationStep()`` (or let ``addStepListener`` call it). Returns True (a step
        listener that stays)."""
        if not self._live:
            return True
        ls = self._conn
        if self._choosers:
            # Lane decisions are due by SUMO's clock.
            self._time = self._get_time()
        else:
            # The clock as far as this listener has seen it (a step after every simulation
            # step): enough to tell a restarted libsumo by its clock going back.
            self._time += self._dt
        veh = ls.vehicle
        errors = self._errors
        if self._pending:
            departed = set(ls.simulation.getDepartedIDList())
            for e in self._egos:
                if e.live and not e.departed and e.vid in departed:
                    self._depart(e)
        n = len(self._egos)
        states = [0.0] * (5 * n)
        # What the POIs see (their context results of this step): each ego itself, and a path
        # driver's neighbours.
        ctx = self._context()
        near: Dict[str, Any] = {}
        present = None
        for e in self._egos:
            if not (e.live and e.departed):
                continue
            found = ctx.get(e.poi) or {}
            if e.path:
                near.update(found)
            r = found.get(e.vid)
            k = 5 * e.slot
            if r is not None:
                p = r[_P]
                states[k:k + 5] = (1.0, p[0], p[1], r[_A], r[_S])
                continue
            # Not found by its own POI: off the road (on no lane, so in no context), or gone
            # (arrived, teleported, removed by the user). A getter on a vehicle that is gone
            # makes SUMO print an error line over TraCI, so ask the id list (only now).
            if present is None:
                present = set(veh.getIDList())
            if e.vid not in present:
                continue  # left the network: the fleet finishes it
            try:
                p = veh.getPosition(e.vid)
                a, s = veh.getAngle(e.vid), veh.getSpeed(e.vid)
            except errors:
                continue
            states[k:k + 5] = (1.0, p[0], p[1], a, s)
            near[e.vid] = {_P: p, _A: a, _S: s, _ST: 0}
        if not self._paths:
            near = {}
        traffic: List[float] = []
        if near:
            ext = traffic.extend
            sizes = self._sizes
            for vid in sorted(near):
                r = near[vid]
                h = self._handle(vid)
                p = r[_P]
                ln, w = sizes[vid]
                ext((h, p[0], p[1], r[_A], r[_S], ln, w, r[_ST] & 1))
        fresh, self._fresh = self._fresh, []
        # Decide and place (the fleet calls moveToXY, setSpeed and the POI's setPosition).
        mv, ss, sp = self._place
        ended, gone = self._fleet.step(states, fresh, traffic, self._time, mv, ss, sp, MATCH_THRESHOLD)
        for slot in ended:
            # The course's end: SUMO drives the vehicle its last metres, where it arrives (as
            # `riskfield sumo run` hands its egos back).
            e = self._egos[slot]
            self._forget(e)
            self._give_back(e)
        for slot in gone:
            self._forget(self._egos[slot])
        return True

    # -- reading -----------------------------------------------------------------------------

    def state(self, vehicle_id: str) -> Optional[State]:
        """The driver's model state of the vehicle, a :class:`riskfield.State` ``(x, y, v,
        psi)`` (car centre in m, speed in m/s, math heading in rad), or None before it
        departs."""
        return self._fleet.state(vehicle_id)

    def finished(self, vehicle_id: str) -> bool:
        """Whether the vehicle's drive is over (course end reached, or left the network)."""
        return self._fleet.finished(vehicle_id)

    @property
    def vehicle_ids(self) -> List[str]:
        """The attached vehicles (not detached), in the order they were attached."""
        return [e.vid for e in self._egos if e.vid in self._live and self._live[e.vid] is e]

    def __repr__(self) -> str:
        return f"<riskfield.traci.Attached {len(self._live)} vehicle(s): {self.vehicle_ids!r}>"


def _exceptions(conn: Any) -> Tuple[type, ...]:
    """The TraCIException classes that conn raises for an unknown vehicle."""
    out: List[type] = []
    for name in ("libsumo", "traci"):
        m = sys.modules.get(name)
        exc = getattr(m, "TraCIException", None) if m is not None else None
        if isinstance(exc, type):
            out.append(exc)
    exc = getattr(conn, "TraCIException", None)
    if isinstance(exc, type):
        out.append(exc)
    return tuple(out) or (Exception,)


def _attached_of(conn: Any) -> "Attached":
    sim = _resolve(conn)
    a = _by_conn.get(id(sim))
    if a is not None and a._conn is sim:
        # The same object, but a new simulation (libsumo.start again): time went back.
        if float(sim.simulation.getTime()) < a._time - 0.5 * a._dt:
            a = None
    else:
        a = None
    if a is None:
        a = _by_conn[id(sim)] = Attached(sim)
    return a


def attach(conn: Any, vehicle_id: str, driver: Driver, action_step: Any = "auto") -> Attached:
    """Attaches ``driver`` to vehicle ``vehicle_id`` of connection ``conn`` (the ``traci``
    module, a ``traci.Connection`` or ``libsumo``) and returns that simulation's
    :class:`Attached`, which drives all its vehicles (a ``traci.StepListener``; or call its
    ``step()`` after every simulation step). Every vehicle needs a Driver of its own. Each
    simulation has its own: a new ``traci.start`` (or ``libsumo.start``) begins with none.
    ``action_step``: see :meth:`Attached.add`."""
    a = _attached_of(conn)
    a._time = float(a._conn.simulation.getTime())
    return a.add(vehicle_id, driver, action_step)


def detach_all(conn: Any) -> None:
    """Gives every vehicle attached in ``conn``'s simulation back to SUMO (see
    :meth:`Attached.detach`), if it is still running, and forgets them."""
    try:
        sim = _resolve(conn)
    except Exception:  # traci: not connected any more
        return
    a = _by_conn.pop(id(sim), None)
    if a is not None and a._conn is sim:
        try:
            a.detach_all()
        except Exception:  # the simulation was closed: nothing to give back
            pass
