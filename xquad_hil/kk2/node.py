"""The emulated KK-2's MAVLink face: the generic controller node (control/node.py)
serving the board's law (kk2/controller.py), and the board built from the kk2
profile's [controller] table. `xquad-hil kk2 --link URL` serves `board_node(...)`
(control/node.py's `serve`).
"""
from __future__ import annotations

from ..config import ConfigError
from ..control.node import ControllerNode
from .control import Kk2
from .controller import Kk2Controller, make_board, settings_from_profile

__all__ = ["Kk2Node", "board_node", "make_board", "settings_from_profile"]


class Kk2Node(ControllerNode):
    """The board's MAVLink face: the generic controller node serving a KK-2 (kk2 profile
    numbering, the board's parameter names, its DEBUG_FLOAT_ARRAY "KK2")."""

    def __init__(self, board: Kk2, system_id: int = 1, airframe=None):
        from ..hil.profiles import load_profile
        from ..sim.airframe import load_airframe
        af = airframe or load_airframe("paper-x")
        prof = load_profile("kk2")
        super().__init__(Kk2Controller(af, prof.sensor_rate_hz, board=board), af, prof, system_id=system_id)

    @property
    def board(self) -> Kk2:
        return self.controller.board


def board_node(profile: str = "kk2", feedback: bool | None = None, self_level: bool | None = None,
               params: dict | None = None) -> Kk2Node:
    """The KK-2 that `xquad-hil kk2` serves: the profile's board, its switches (None: the
    profile's) and parameters (name -> value) set."""
    node = Kk2Node(make_board(profile, feedback, self_level))
    for k, v in (params or {}).items():
        if not node.set_param(k, v):
            raise ConfigError(f"--param {k}: no such KK-2 parameter")
    return node
