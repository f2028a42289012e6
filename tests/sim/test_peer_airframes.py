"""The peers' own vehicles as airframes: each loads, its hover is the peer's own figure, and it
holds that hover; the ArduPilot quad's drag terms are its SIM_Frame's."""
import math

import pytest

from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.environment import G0_M_S2
from xquad_hil.sim.simulator import Simulator

PEERS = ("rotorpy-hummingbird", "crazyflie", "ardupilot-quad", "gazebo-iris", "jmavsim-quad")


def _isa_rho(h_m):
    t = 288.15 - 0.0065 * h_m
    return 101325.0 * (t / 288.15) ** 5.25588 / (287.053 * t)


@pytest.mark.parametrize("name", PEERS)
def test_each_loads_and_holds_its_hover(name):
    af = load_airframe(name)
    w = af.hover_speed_rad_s()
    assert all(r.min_speed_rad_s <= w <= r.max_speed_rad_s for r in af.rotors)
    assert af.throttle_to_speed(af.speed_to_throttle(w)) == pytest.approx(w, rel=1e-9)
    sim = Simulator(af, noise=False, ground=False)
    sim.reset(pos_ned_m=(0.0, 0.0, -10.0), rotor_speed_rad_s=[w] * 4)
    for _ in range(250):
        s = sim.step(0.004, [w] * 4)
    assert max(abs(a - b) for a, b in zip(s.pos_ned_m, (0.0, 0.0, -10.0))) < 1e-9
    assert max(abs(v) for v in s.q_ned_frd[1:]) < 1e-12 and s.omega_frd_rad_s == (0.0, 0.0, 0.0)
    # rotor i's reaction yaws the body against its spin; the X's diagonals pair the spins
    for r in af.rotors:
        twin = [o for o in af.rotors if o.position_frd_m[0] == pytest.approx(-r.position_frd_m[0])
                and abs(o.position_frd_m[1] + r.position_frd_m[1]) < 0.03]
        assert [o.spin_dir for o in twin] == [r.spin_dir], (name, r.index)


def test_the_peers_own_hover_figures():
    # RotorPy's Multirotor starts the Crazyflie at its hover, 1788.53 rad/s (multirotor.py:95, g 9.81)
    assert load_airframe("crazyflie").hover_speed_rad_s(9.81) == pytest.approx(1788.53, abs=0.05)
    # jMAVSim: thrust 4 N per unit command, 0.8 kg at G 9.80665
    jm = load_airframe("jmavsim-quad")
    assert jm.speed_to_throttle(jm.hover_speed_rad_s()) == pytest.approx(0.8 * G0_M_S2 / 16.0, rel=1e-3)
    # Gazebo's iris: PX4 output u gives u x 1000 rad/s; motorConstant 5.84e-6, 1.535 kg
    gz = load_airframe("gazebo-iris")
    assert gz.hover_speed_rad_s() == pytest.approx(math.sqrt(1.535 * G0_M_S2 / (4 * 5.84e-6)))
    # ArduPilot: hover thrust 0.39 of full (hoverThrOut at its 593 m reference), at our 488 m
    # the air is denser by rho ratio; its command c then solves (1 - e) c + e c^2 = that
    ap = load_airframe("ardupilot-quad")
    w = ap.hover_speed_rad_s()
    assert (w / ap.rotors[0].max_speed_rad_s) ** 2 == pytest.approx(0.39 * _isa_rho(593) / _isa_rho(488), rel=2e-3)
    a = ap.speed_to_throttle(w)
    c = (a - 0.15) / 0.8
    assert 0.35 * c + 0.65 * c * c == pytest.approx(0.39 * _isa_rho(593) / _isa_rho(488), rel=2e-3)


def test_ardupilot_quad_drag_is_its_sim_frames():
    ap = load_airframe("ardupilot-quad")
    rho = _isa_rho(488)
    kt = ap.rotors[0].k_thrust
    # SIM_Motor's momentum drag mdrag_coef sqrt(rho A_prop) sqrt(T) v = k_d w v
    assert ap.aero.h_force_inplane_n_s2_rad_m == pytest.approx(0.2 * math.sqrt(rho * 0.385 / 4) * math.sqrt(kt),
                                                               rel=1e-3)
    assert ap.aero.h_force_axial_n_s2_rad_m == ap.aero.h_force_inplane_n_s2_rad_m
    # in hover, 4 k_d w / m: docs/ardupilot.md's "about 0.24 /s per unit mass"
    assert 4 * ap.aero.h_force_inplane_n_s2_rad_m * ap.hover_speed_rad_s() / ap.mass_kg == pytest.approx(0.2425,
                                                                                                       abs=5e-4)
    # its reference flight: 45 deg at 15.08 m/s holds with momentum + body drag (air at 593 m there)
    rho_ref = _isa_rho(593)
    t_ref = 3.0 * G0_M_S2 / math.cos(math.radians(45))
    v_b = 15.08 * math.cos(math.radians(45))
    mom = math.cos(math.radians(45)) * 0.2 * v_b * math.sqrt(t_ref * rho_ref * 0.385)
    body = ap.aero.parasitic_drag_frd_n_s2_m2[0] * rho_ref / rho * 15.08 ** 2
    assert mom + body == pytest.approx(3.0 * G0_M_S2, rel=2e-3)


@pytest.mark.parametrize("name, profile", [("ardupilot-quad", "ardupilot-sitl"), ("gazebo-iris", "px4-sitl"),
                                           ("jmavsim-quad", "px4-sitl"), ("crazyflie", "kk2"),
                                           ("rotorpy-hummingbird", "kk2")])
def test_the_peers_numbering_is_their_firmwares(name, profile):
    """ArduPilot's and PX4's motor 1..4 are the airframe's rotors 1..4 (their own numbering kept),
    every spin as the firmware's mixer expects; the X's fit the KK-2's layout too."""
    from xquad_hil.hil.profiles import load_profile, map_outputs
    af = load_airframe(name)
    pairs = map_outputs(load_profile(profile), af)
    if profile != "kk2":
        assert [af.rotors[slot].index for _, slot in sorted(pairs)] == [1, 2, 3, 4]
