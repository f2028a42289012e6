"""The controller slot: any controller in the loop (docs/controllers.md).

    from xquad_hil.control import Command, Controller, Inputs, param

api (the typed face), params (a controller's frozen parameter dataclass), slot (checks
and faults), load (`--controller`), direct (the simulator calling it in process), node
(its MAVLink face), reference and tracking (a scenario's position reference and the
figures against it), mixing (allocation and rotations for controller writers), rotorpy
(RotorPy's controllers, unmodified), examples (pid, lqr, se3).
"""
from .api import Command, Controller, GpsFix, ImuReading, Inputs, NoParams, Reference, StickFrame, VehicleState
from .params import param

__all__ = ["Command", "Controller", "GpsFix", "ImuReading", "Inputs", "NoParams", "Reference", "StickFrame",
           "VehicleState", "param"]
