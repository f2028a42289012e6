"""The emulated KK-2 flight controller: control law (`control`) apart from its
MAVLink face (`node`). Behaviour from ../shared/KK2_BEHAVIOUR.md."""
