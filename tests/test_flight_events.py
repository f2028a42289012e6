"""A flight's ground events: a lift-off is followed by a touch-down only when the vehicle
comes down. Each shipped controller lifts off on `hover` and `step` (each flight flown
direct, half a second past its lift-off), and the docs' example on `circle`."""
import pytest

from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.simulator import Simulator

from docs_blocks import python_blocks

GROUND = ("liftoff", "touchdown", "crash")


def _ground_events(scenario: str, controller: str, duration_s: float) -> list[str]:
    s = fly(FlightSpec.of(scenario, controller, link="direct", log_dir=None, recorder=False, duration_s=duration_s))
    kinds = [e.split(" ", 2)[1].rstrip(":") for e in s["events"]]
    return [k for k in kinds if k in GROUND]


# (scenario, controller, simulated s, ground events): the KK-2 flies sticks, and `step` gives
# it no throttle (it stays on the ground); the position controllers lift off at 0.7 s on
# `step` and at 1.7 s on `hover` (its reference starts with the altitude hold at 1.5 s).
@pytest.mark.parametrize("scenario, controller, duration_s, expected", [
    ("hover", "kk2", 2.1, ["liftoff"]),
    ("step", "kk2", 1.2, []),
    *[("hover", c, 2.2, ["liftoff"]) for c in ("pid", "lqr", "se3")],
    *[("step", c, 1.2, ["liftoff"]) for c in ("pid", "lqr", "se3")],
])
def test_a_shipped_controller_lifts_off_without_a_touchdown(scenario, controller, duration_s, expected):
    assert _ground_events(scenario, controller, duration_s) == expected


def test_the_docs_example_lifts_off_on_circle_without_a_touchdown(tmp_path):
    (tmp_path / "my_pd.py").write_text(python_blocks("controllers.md")[0])
    assert _ground_events("circle", f"{tmp_path / 'my_pd.py'}:Pd", 1.2) == ["liftoff"]


def test_a_lift_off_that_first_presses_the_gear_is_one_lift_off_and_a_landing_one_touch_down():
    """From rest, the rotors stepped from half to 1.2 x hover speed: their lag keeps the thrust
    below the weight through the first step above it (the gear is pressed), then it climbs for
    0.2 s; at 0.97 x it comes down (0.76 m/s) and rests again."""
    af = load_airframe("paper-x")
    sim = Simulator(af, noise=False)
    w = af.hover_speed_rad_s()
    for _ in range(25):
        sim.step(0.004, [0.5 * w] * 4)
    pressed = 0
    for _ in range(60):
        sim.step(0.004, [1.2 * w] * 4)
        pressed += sim.contact and not sim.state.landed
    assert pressed and [e.kind for e in sim.events] == ["liftoff"] and sim.state.pos_ned_m[2] < -0.03
    for _ in range(2500):
        sim.step(0.004, [0.97 * w] * 4)
    assert [e.kind for e in sim.events] == ["liftoff", "touchdown"] and sim.state.landed
