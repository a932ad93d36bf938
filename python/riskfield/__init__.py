"""Human-like risk-field drivers for SUMO, from Python.

A driver (:class:`Driver`) is the stochastic controller of *Mathematical Models of Human
Drivers Using Artificial Risk Fields*: from the state ``(x, y, v, psi)`` of a unicycle (car
centre, math heading in rad) every control ``(u1, u2)`` of a grid (acceleration, turn rate)
is scored by the risk of the state it would reach after a preview time plus its cost, and one
is drawn with probability proportional to ``exp(-(risk + cost))`` from the driver's own
seeded random stream. The numbers are the ``riskfield`` command line's, bit for bit.

- :class:`Course`: a lane's centre line and its obstacles (the course JSON).
- :class:`Driver`: ``decide``, ``step``, ``policy``, each also on an (N, 4) array of states;
  ``help(Driver)`` says what the weights A..F mean and their units.
- :class:`State` ``(x, y, v, psi)``, :class:`Control` ``(u1, u2)``, :class:`RoadUser`
  ``(x, y, psi, v, length, width)``: named tuples of the layouts; :func:`from_sumo`,
  :func:`to_sumo`, :func:`road_user_from_sumo` convert SUMO's front bumper and compass angle.
- :mod:`riskfield.traci`: ``attach`` a driver to a vehicle of your own TraCI (or libsumo)
  loop (import it as ``riskfield.traci``; ``from riskfield import *`` leaves SUMO's
  ``traci`` alone).
- :func:`fit`: weights fitted to a driving log or SUMO FCD (``riskfield fit``'s fit.json).
- :func:`sample`: weight rows from a driver population; :func:`mix_seed`: the seeds the
  command line gives its drivers.

Errors are Python's standard exceptions: ``FileNotFoundError`` for a missing file,
``TypeError`` for an argument of the wrong kind, ``ValueError`` with the command line's
message for a bad value.
"""

from ._riskfield import (Control, Course, Driver, RoadUser, State, __version__, fit, from_sumo, mix_seed,
                         road_user_from_sumo, sample, to_sumo)

__all__ = ["Course", "Driver", "State", "Control", "RoadUser", "fit", "mix_seed", "sample", "from_sumo", "to_sumo",
           "road_user_from_sumo", "PAPER_MEDIAN", "__version__"]

#: The paper's median driver (Table 1), weights A..E of the ``paper`` risk model.
PAPER_MEDIAN = (0.544, 16.349, 0.0, 1.416, 40.782)

from . import traci  # noqa: E402,F401  (riskfield.traci; not in __all__, so as not to shadow SUMO's traci)
