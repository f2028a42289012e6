"""The pack into the recording: an observer that logs the simulator's battery (terminal and rest
voltage V, current A, charge used mAh, charge left %) as plots/battery/... series, ten times a
simulated second. Only an airframe with a [battery] has one."""
from __future__ import annotations

EVERY_S = 0.1
EPS_S = 1e-9


class BatteryPlot:
    """Observer (step(sample)) of a Simulator with a battery; `series(entity, t_s, values)` is the
    recorder's."""

    def __init__(self, sim, series, every_s: float = EVERY_S):
        self.sim, self.series, self.every_s = sim, series, every_s
        self.next_t = 0.0

    def step(self, sample) -> None:
        t = sample.truth.t_s
        if t + EPS_S < self.next_t:
            return
        self.next_t += self.every_s
        b, series = self.sim.battery, self.series
        series("plots/battery/voltage_v", t, [b.voltage_v, b.rest_voltage_v])
        series("plots/battery/current_a", t, [b.current_a])
        series("plots/battery/consumed_mah", t, [b.consumed_mah])
        series("plots/battery/remaining_pct", t, [b.remaining_pct])
