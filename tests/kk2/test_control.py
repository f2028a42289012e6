"""The KK-2 control law on its own: arming, limits, mixer signs, auto-disarm, receiver loss."""
import pytest

from xquad_hil.kk2.control import ARM_HOLD_S, AUTO_DISARM_S, RX_LOSS_S, Kk2, Settings

DT = 1 / 400
LEVEL = (0.0, 0.0, -9.80665)          # specific force at rest, FRD


def fly(b, t0, t1, pulses, gyro=(0.0, 0.0, 0.0)):
    """Run loops from t0 to t1 with receiver frames every 20 ms; returns the last outputs and time."""
    t = t0
    out = None
    k = 0
    while t < t1 - 1e-9:
        if k % 8 == 0:
            b.receive(t, pulses)
        out = list(b.loop(t, gyro, LEVEL))
        t += DT
        k += 1
    return out, t


def armed_board(settings=None):
    b = Kk2(settings or Settings())
    _, t = fly(b, 0.0, 1.0, [1500, 1500, 1000, 2000])       # rudder right, throttle idle
    assert b.armed
    return b, t


def test_rudder_held_0_64_s_arms_and_disarms():
    b = Kk2()
    _, t = fly(b, 0.0, ARM_HOLD_S - 0.01, [1500, 1500, 1000, 2000])
    assert not b.armed                                        # not yet
    _, t = fly(b, t, ARM_HOLD_S + 0.02, [1500, 1500, 1000, 2000])
    assert b.armed and "armed" in b.messages
    _, t = fly(b, t, t + 0.2, [1500, 1500, 1000, 1500])       # centre: stays armed
    _, t = fly(b, t, t + ARM_HOLD_S - 0.02, [1500, 1500, 1000, 1000])
    assert b.armed
    _, t = fly(b, t, t + 0.05, [1500, 1500, 1000, 1000])
    assert not b.armed and "disarmed" in b.messages


def test_arming_refused_off_idle():
    b = Kk2()
    fly(b, 0.0, 1.0, [1500, 1500, 1300, 2000])
    assert not b.armed and any("throttle not at idle" in m for m in b.messages)


@pytest.mark.parametrize("axis, pulses, limit", [
    (0, [1750, 1500, 1500, 1500], "ROLL_I_LIM"),
    (1, [1500, 1750, 1500, 1500], "PITCH_I_LIM"),
    (2, [1500, 1500, 1500, 1510], "YAW_I_LIM")])
def test_i_term_stops_at_its_limit(axis, pulses, limit):
    s = Settings(SL_ON=0)                                     # rate mode: a constant rate error
    b, t = armed_board(s)
    fly(b, t, t + 0.3, pulses)
    early = b.i_term[axis]
    fly(b, t + 0.3, t + 8.0, pulses)
    cap = getattr(s, limit) * 0.01
    assert 0 < early < cap and b.i_term[axis] == pytest.approx(cap, abs=1e-12)


@pytest.mark.parametrize("pulses, faster, slower", [
    ([1600, 1500, 1500, 1500], (0, 3), (1, 2)),    # roll right: left motors (FL 0, RL 3) up
    ([1500, 1600, 1500, 1500], (0, 1), (2, 3)),    # nose up: front motors up
    ([1500, 1500, 1500, 1600], (1, 3), (0, 2)),    # nose right: counter-clockwise motors up
])
def test_mixer_signs_per_output(pulses, faster, slower):
    b, t = armed_board(Settings(SL_ON=0))
    out, _ = fly(b, t, t + 0.05, pulses)
    assert min(out[k] for k in faster) > max(out[k] for k in slower)
    centre, _ = fly(armed_board(Settings(SL_ON=0))[0], t, t + 0.05, [1500, 1500, 1500, 1500])
    assert max(centre) - min(centre) < 1e-12                 # no command: all equal


def test_auto_disarm_after_20_s_at_idle():
    b, t = armed_board()                    # armed at ARM_HOLD_S, idle since then
    _, t = fly(b, t, ARM_HOLD_S + AUTO_DISARM_S - 0.1, [1500, 1500, 1000, 1500])
    assert b.armed
    _, t = fly(b, t, ARM_HOLD_S + AUTO_DISARM_S + 0.1, [1500, 1500, 1000, 1500])
    assert not b.armed and any("auto-disarmed" in m for m in b.messages)


def test_receiver_loss_stops_the_motors():
    b, t = armed_board()
    out, t = fly(b, t, t + 0.2, [1500, 1500, 1500, 1500])
    assert min(out) > 0.3                                     # flying at half throttle
    last_frame = t - DT
    out = None
    while t < last_frame + RX_LOSS_S - 0.05:                  # frames stop
        out = b.loop(t, (0, 0, 0), LEVEL)
        t += DT
    assert min(out) > 0.3                                     # not yet
    for _ in range(40):
        out = b.loop(t, (0, 0, 0), LEVEL)
        t += DT
    assert max(out) == 0.0 and any("receiver signal lost" in m for m in b.messages)
