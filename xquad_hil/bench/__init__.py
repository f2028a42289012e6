"""Bench-test procedure: from measurements to an airframe file.

inertia (components -> mass and inertia tensor), thrust (thrust stand -> K_T,
K_D, throttle curve), pendulum (bifilar/trifilar periods -> inertia),
motor_step (step response -> time constant), airframe (merge -> TOML).
numpy and scipy live here, never in the simulation loop.
"""
