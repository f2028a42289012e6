"""PX4 SITL without lockstep: its clock is the host's CLOCK_MONOTONIC, and that
delays its estimator by a twentieth of the host's uptime.

Built without the lockstep scheduler (`px4_sitl_nolockstep`), PX4's
hrt_absolute_time() is CLOCK_MONOTONIC, the time since the host booted, and
simulator_mavlink stamps each HIL_SENSOR with it on arrival. The first IMU sample
is then integrated from time 0: VehicleIMU's first gyro and accel dt is the whole
uptime U (its integrator rejects a dt only from UINT32_MAX us, 4295 s, on). EKF2's
IMU down-sampler takes that dt into its running mean (0.9 old + 0.1 new, so
about U / 10) and, when it next resets, asks for about half of that, U / 20 of
samples, before it hands the filter its next sample: no estimate
("ekf2 missing data", "selected instance: None", EKF dt pinned at 0.0200 s)
for U / 20 after the simulator connects -- 2 minutes on a host up 40 minutes.
Any simulator (jMAVSim too) sees it; lockstep does not (its clock starts at 0);
a host up longer than 4295 s does not (the first dt is dropped).

The way round it: restart ekf2 once the first sensors are in (`ekf2 stop`,
`ekf2 start` in PX4's shell), which starts the down-sampler afresh.
"""
from __future__ import annotations

import time

INTEGRATOR_DT_MAX_S = 4294.967295     # PX4 sensors::Integrator DT_MAX, UINT32_MAX us
HINT_MIN_WAIT_S = 5.0                 # a shorter wait is not worth a word


def ekf_wait_s(host_monotonic_s: float) -> float:
    """How long PX4 SITL without lockstep keeps EKF2 from starting, when its first
    IMU sample arrives at this CLOCK_MONOTONIC time (s)."""
    if host_monotonic_s <= 0 or host_monotonic_s >= INTEGRATOR_DT_MAX_S:
        return 0.0
    return host_monotonic_s / 20.0


def host_monotonic_s() -> float:
    return time.clock_gettime(time.CLOCK_MONOTONIC)


def nolockstep_hint(now_s: float | None = None) -> str | None:
    """A warning for `hil --no-lockstep` with PX4 SITL on this host, or None."""
    now_s = host_monotonic_s() if now_s is None else now_s
    wait = ekf_wait_s(now_s)
    if wait < HINT_MIN_WAIT_S:
        return None
    return (f"xquad-hil: PX4 SITL without lockstep on this host (up {now_s / 60:.0f} min) starts "
            f"its estimator about {wait:.0f} s after the first sensors (PX4 takes the uptime as "
            f"the first IMU interval); to start it at once, when PX4 says \"Simulator connected\", "
            f"run in PX4's working dir: bin/px4-ekf2 stop; bin/px4-ekf2 start "
            f"(with --instance N for px4 -i N)")
