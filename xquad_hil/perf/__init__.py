"""`xquad-hil perf`: can this machine and this link hold the rate?

Every figure is measured here, now; nothing is a constant. Each target (issues
7, 11 and 12) gets a verdict, met or missed and by how much, in the table and
in `--json`; `--strict` exits 1 when any target is missed.

Peers that stand for PX4 run in their own process (`python -m xquad_hil.perf
peer URL` answers one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, as PX4 SITL does),
so the CPU figures are the bridge process's own.

One module per part: targets (targets and verdicts), meters (CPU time from /proc,
period errors), peers (the processes at the other end of a link), costs (a step's
parts, round trips, serial capacity), floors (this machine's bounds), bridge (the
bridge against a peer: paced, real time, lockstep, closed loop), recorder (the
recording's cost), commands (start-up, idle CPU and memory of the commands as a user
runs them), direct (a direct flight against its floor), report (the table), cli (`xquad-hil perf`: measure everything, print).
"""
