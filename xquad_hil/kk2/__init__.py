"""The emulated KK-2 flight controller: control law (`control`) apart from its
MAVLink face (`node`). Behaviour: docs/kk2.md."""
