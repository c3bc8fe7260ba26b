"""Perception thresholds of the occupant, per DoF: the one place they are written.

Base layer (imports only :mod:`math`): the signals (a trace's start, its summary and plot),
the indicators, the false cues and the verdict all read them from here."""

from __future__ import annotations

import math

_DEG = math.pi / 180.0

PERCEPTION_THRESHOLDS: dict[str, float] = {
    "f_x": 0.17,
    "f_y": 0.17,
    "f_z": 0.28,
    "w_x": 3.0 * _DEG,
    "w_y": 3.0 * _DEG,
    "w_z": 3.0 * _DEG,
}
"""Default perception thresholds per DoF: specific force (m/s^2), angular rate (rad/s).

- Rotation, 3 deg/s (0.0524 rad/s) about every axis: Groen & Bles (2004), "How to use body
  tilt for the simulation of linear self motion", J. Vestib. Res. 14(5): tilt stays
  unnoticed while its rate is under a detection threshold of about 3 deg/s, in agreement
  with the tilt-rate limit used in flight simulation. This is the simulator setting (with
  visual motion) the fitness is about. Lab detection in darkness is lower: Benson, Hutt &
  Brown (1989), Aviat. Space Environ. Med. 60: 205-213, found 1.5 deg/s for yaw and
  2.04 / 2.07 deg/s for roll / pitch (3.3 s cosine-bell stimuli, 75 % correct). The same
  3 deg/s is kept for yaw (no simulator-context yaw value was found); override it with
  ``thresholds = { w_z = 0.026 }`` for the lab value.
- Specific force, 0.17 m/s^2 horizontal (f_x, f_y) and 0.28 m/s^2 vertical (f_z): the
  otolith thresholds commonly used in motion cueing (as in Telban & Cardullo 2005, NASA
  CR-2005-213747; quoted from the project's design notes, NOT verified: the report could
  not be read here). Verified lab values are lower: Benson, Spencer & Stott (1986), Aviat.
  Space Environ. Med. 57: 1088-1096, 0.063 (fore-aft), 0.057 (lateral) and 0.154 m/s^2
  (vertical), 3 s cosine-bell motions in darkness, 67 % correct. The higher, simulator
  values are kept for consistency with the rotational choice (thresholds rise with a
  task and visuals: Valente Pais et al., "Pitch motion perception thresholds during
  passive and active tasks", AIAA 2010, found the active-task threshold above the passive).
"""

__all__ = ["PERCEPTION_THRESHOLDS"]
