"""xquad-hil: MAVLink HIL bridge and simulator for X-configuration quadrotors.

Public API: `Simulator`, `load_airframe` (imported on first use, so the
command line starts fast).
"""
__version__ = "0.1.0"
__all__ = ["Airframe", "Rotor", "Simulator", "State", "load_airframe"]

_WHERE = {"Airframe": "sim.airframe", "Rotor": "sim.airframe", "load_airframe": "sim.airframe",
          "Simulator": "sim.simulator", "State": "sim.simulator"}


def __getattr__(name):
    if name in _WHERE:
        import importlib
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module 'xquad_hil' has no attribute {name!r}")
