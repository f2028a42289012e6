"""Controllers shipped as examples of the slot: pid (sensor-fed), lqr and se3 (truth-fed)."""
