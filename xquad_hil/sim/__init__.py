"""The physics: airframe, rigid-body dynamics, environment, sensors, simulator.

The only package that knows the state layout; everything else reads frozen samples.
"""
