"""The HIL node (split by concern), its scheduler, firmware profiles and the MAVLink codec."""
