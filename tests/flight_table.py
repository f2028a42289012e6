"""Median and range of each figure over a session of peer flights, as docs' tables give them.

    python tests/flight_table.py PREFIX SIM [SIM ...] [--figures=a,b,c]

reads PREFIX.SIM.N.json, what `px4_flight.py --out=PREFIX` and `ardupilot_flight.py
--out=PREFIX` write for each flight N of a `--runs` session, and prints one Markdown row per
figure: the median, the range in brackets, the flight count, for each simulator, and whether
the ranges overlap.
"""
from __future__ import annotations

import json
import statistics
import sys
from glob import glob

ARDUPILOT = ("ready_after_s", "hover_height_error_m", "hover_height_above_home_m", "hover_height_sd_m", "hover_max_tilt_deg",
             "hover_max_tilt_truth_deg", "hover_att_error_mean_deg", "hover_att_error_wander_deg",
             "waypoint_pass_error_max_m", "waypoint_pass_error_truth_max_m", "waypoint_plan_pass_max_m",
             "mission_track_error_max_m", "rtl_land_from_home_m", "rtl_land_from_home_truth_m")
PX4 = ("ready_after_s", "hover_height_mean_m", "hover_height_above_home_m", "hover_height_sd_m", "hover_max_tilt_deg",
       "hover_thrust_mean", "takeoff_climb_rate_max_m_s", "takeoff_settle_s", "takeoff_overshoot_m",
       "waypoint_pass_error_max_m", "rtl_land_from_home_m", "mission_s")


def load(prefix: str, sim: str) -> list[dict]:
    """The flights, each with its hover height above home (its HOME_POSITION z, NED, m), beside
    the figure's from the EKF origin."""
    runs = [json.load(open(p)) for p in sorted(glob(f"{prefix}.{sim}.*.json"))]
    for r in runs:
        if r.get("home") and "hover_height_mean_m" in r:
            r["hover_height_above_home_m"] = r["hover_height_mean_m"] + r["home"][5]
    return runs


def spread(runs: list[dict], k: str) -> tuple[float, float, float, int] | None:
    v = [r[k] for r in runs if isinstance(r.get(k), (int, float))]
    return (statistics.median(v), min(v), max(v), len(v)) if v else None


def row(k: str, cells: list) -> str:
    txt = [f"{m:.5g} ({lo:.5g} to {hi:.5g}, {n})" if c else "-" for c in cells
           for m, lo, hi, n in [c or (0, 0, 0, 0)]]
    have = [c for c in cells if c]
    overlap = len(have) > 1 and max(c[1] for c in have) <= min(c[2] for c in have)
    return f"| {k} | " + " | ".join(txt) + f" | {'overlap' if overlap else 'apart'} |"


def main(argv: list[str]) -> int:
    args = [a for a in argv if not a.startswith("--")]
    if len(args) < 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    prefix, sims = args[0], args[1:]
    runs = [load(prefix, s) for s in sims]
    given = next((a.split("=", 1)[1].split(",") for a in argv if a.startswith("--figures=")), None)
    figures = given or (ARDUPILOT if "builtin" in " ".join(sims) else PX4)
    print("| figure | " + " | ".join(sims) + " | ranges |")
    print("|---" * (len(sims) + 2) + "|")
    for k in figures:
        print(row(k, [spread(r, k) for r in runs]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
