"""xquad-hil: MAVLink HIL bridge and simulator for X-configuration quadrotors.

Public API: `Simulator`, `load_airframe`.
"""
from .airframe import Airframe, Rotor, load_airframe
from .simulator import Simulator, State

__all__ = ["Airframe", "Rotor", "Simulator", "State", "load_airframe"]
__version__ = "0.1.0"
