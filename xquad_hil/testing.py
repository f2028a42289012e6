"""A pytest plugin: flights as tests in your own suite. Installing xquad-hil registers it
(the `pytest11` entry point `xquad_hil`); nothing to import or configure.

    def test_hover_stays_level(xquad_fly):
        flight = xquad_fly("hover", seed=1)               # any scenario name or TOML path
        assert flight.max_tilt_deg < 15
        assert flight.met, flight.misses                  # the scenario's [expect] table

Every flight is lockstep and seeded, so the same arguments fly the same flight, bit for bit.
Logs (.tlog, .rrd) go into the test's temporary folder, or with `pytest --xquad-logs DIR`
into DIR/<test name>/, kept (for a CI job's artifacts).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import pytest


@dataclass(frozen=True)
class FlightSummary:
    """`fly`'s summary, typed. Figures (record.metrics.FIGURES) are attributes; one without a
    value (settling_s of a step that never settled) is None. Figures added later are
    attributes too (looked up in `figures`)."""
    scenario: str
    controller: str
    link: str
    seed: int
    sim_duration_s: float
    crashed: bool
    landed: bool
    max_tilt_deg: float
    max_altitude_m: float
    rms_att_err_deg: float | None
    rms_alt_err_m: float | None
    settling_s: float | None
    overshoot_pct: float | None
    energy_j: float
    met: bool                                  # every expectation met
    expectations: tuple[Mapping[str, Any], ...]   # figure, limit, source, value, met, line
    events: tuple[str, ...]
    final_truth: Any                           # sim.simulator.Truth at the end
    tlog: Path | None
    rrd: Path | None
    figures: Mapping[str, Any] = field(repr=False)
    raw: Mapping[str, Any] = field(repr=False)     # the whole summary, as `fly --json` gives it

    @property
    def misses(self) -> list[str]:
        """One line per missed expectation: figure, limit, value."""
        return [v["line"] for v in self.expectations if not v["met"]]

    def __getattr__(self, name: str):
        figures = self.__dict__.get("figures", {})
        if name in figures:
            return figures[name]
        raise AttributeError(f"{type(self).__name__} has no figure or field {name!r}")

    @classmethod
    def from_summary(cls, s: dict) -> "FlightSummary":
        from .record.metrics import FIGURES
        names = {f for f in cls.__dataclass_fields__}
        plain = {k: s[k] for k in names & s.keys()}
        plain.update(expectations=tuple(s["expectations"]), events=tuple(s["events"]),
                     tlog=Path(s["tlog"]) if s["tlog"] else None, rrd=Path(s["rrd"]) if s["rrd"] else None,
                     figures={k: s[k] for k in FIGURES}, raw=s)
        return cls(**plain)


def pytest_addoption(parser) -> None:
    group = parser.getgroup("xquad-hil")
    group.addoption("--xquad-logs", metavar="DIR", default=None,
                    help="keep the logs of xquad_fly flights in DIR/<test name>/ (default: the test's tmp_path)")


@pytest.fixture
def xquad_fly(request, tmp_path):
    """A function that flies a scenario and returns its FlightSummary:

    xquad_fly(scenario="hover", *, controller=None (the scenario's; any `fly --controller`), link="mem"
              (direct; udp, tcp, serial: the controller in its own process), airframe="paper-x" (name, path or
              Airframe), seed=0, duration_s=None (the scenario's), expect=() ("max_tilt_deg<15", ...
              added to the scenario's), record=True (.rrd beside the .tlog), **more keys of
              FlightSpec.of (kk2_params, params, wind, sensors, rate_hz, timeout_s))

    or xquad_fly(spec), a FlightSpec (flightspec.py) flown as it is, its logs in the test's folder.
    """
    kept = request.config.getoption("xquad_logs")
    log_dir = Path(kept) / re.sub(r"[^\w.-]+", "_", request.node.name) if kept else tmp_path / "xquad-logs"

    def fly_scenario(scenario="hover", *, controller: str | None = None, link: str = "mem",
                     airframe="paper-x", seed: int = 0, duration_s: float | None = None, expect=(),
                     record: bool = True, **options) -> FlightSummary:
        from .flightspec import FlightSpec
        from .fly import fly
        if isinstance(scenario, FlightSpec):
            spec = scenario.with_keys({"logging.dir": log_dir})
        else:
            spec = FlightSpec.of(scenario, controller=controller, link=link, airframe=airframe, seed=seed,
                                 log_dir=log_dir, recorder=record, duration_s=duration_s, expect=expect,
                                 **options)
        s = fly(spec)
        if s["interrupted"] in ("KeyboardInterrupt", "Terminated"):
            raise KeyboardInterrupt
        if s["interrupted"]:
            pytest.fail(f"flight {spec.scenario.file}: {s['stop_reason']}", pytrace=False)
        return FlightSummary.from_summary(s)

    return fly_scenario
