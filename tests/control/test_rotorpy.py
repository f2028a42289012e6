"""The RotorPy adapter: its frame changes (round trips and signs), quad_params against our
own model's forces, a RotorPy-style controller that does not import RotorPy, and
RotorPy's own SE3Control hovering the paper's quad (when RotorPy is installed); RotorPy's
Hummingbird with its aerodynamics, open loop and under SE3Control, against RotorPy's own
Multirotor and simulate()."""
import dataclasses
import math
import textwrap

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from xquad_hil.control import rotorpy as rp
from xquad_hil.flightspec import FlightSpec
from xquad_hil.fly import fly
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.dynamics import RigidBodyModel
from xquad_hil.sim.environment import WindConfig
from xquad_hil.sim.frames import dcm_frd_to_ned, quat_from_euler
from xquad_hil.sim.simulator import Simulator

C = np.diag([1.0, -1.0, -1.0])


def test_frames_round_trip_and_signs():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q = tuple(q / np.linalg.norm(q))
        assert np.allclose(rp.quat_from_rotorpy(rp.quat_to_rotorpy(q)), q)
        v = rng.normal(size=3)
        assert np.allclose(rp.zup_to_ned(rp.ned_to_zup(v)), v)
        # the same physical rotation: R_zup (C v) = C (R_ned v)
        r_zup = Rotation.from_quat(rp.quat_to_rotorpy(q)).as_matrix()
        assert np.allclose(r_zup @ (C @ v), C @ (np.array(dcm_frd_to_ned(q)) @ v))
    assert rp.ned_to_zup((0.0, 0.0, -2.0))[2] == 2.0                  # 2 m up is +z
    assert rp.ned_to_zup((1.0, 0.0, 0.0))[0] == 1.0                   # north stays x
    yaw = Rotation.from_quat(rp.quat_to_rotorpy(quat_from_euler(0.0, 0.0, math.radians(30)))).as_euler("ZYX")[0]
    assert yaw == pytest.approx(math.radians(-30))                      # nose right: negative about up
    roll = Rotation.from_quat(rp.quat_to_rotorpy(quat_from_euler(math.radians(10), 0, 0))).as_euler("ZYX")[2]
    assert roll == pytest.approx(math.radians(10))                      # roll about the same forward axis


def test_quad_params_give_our_models_forces():
    af = load_airframe("paper-x")
    qp = rp.quad_params(af)
    model = RigidBodyModel(af, 9.80665)
    assert qp["mass"] == af.mass_kg and qp["Ixx"] == af.inertia_kg_m2[0][0] and qp["num_rotors"] == 4
    for k in range(4):                  # one rotor alone: RotorPy's thrust and moments, back in FRD
        w = [0.0] * 4
        w[k] = 400.0
        T, tx, ty, tz, _ = model.wrench(w, [0.0] * 4)
        pos = qp["rotor_pos"][f"r{k + 1}"]
        f_up = qp["k_eta"] * 400.0 ** 2
        m_zup = np.cross(pos, [0.0, 0.0, f_up]) + [0.0, 0.0, qp["rotor_directions"][k] * qp["k_m"] * 400.0 ** 2]
        assert T == pytest.approx(f_up)
        assert np.allclose(C @ m_zup, [tx, ty, tz]), (k, C @ m_zup, (tx, ty, tz))


STUDENT = '''
import numpy as np

class Hover:
    """The course pattern, z up: thrust alone holds the reference height."""
    def __init__(self, quad_params):
        self.m, self.k = quad_params["mass"], quad_params["k_eta"]
        self.n = quad_params["num_rotors"]

    def update(self, t, state, flat_output):
        e = flat_output["x"][2] - state["x"][2]
        f = self.m * (9.81 + 4.0 * e + 4.0 * (flat_output["x_dot"][2] - state["v"][2]))
        return {"cmd_motor_speeds": np.full(self.n, np.sqrt(max(f, 0.0) / (self.n * self.k)))}
'''


def test_a_rotorpy_style_controller_flies_without_rotorpy(tmp_path):
    f = tmp_path / "student.py"
    f.write_text(textwrap.dedent(STUDENT))
    s = fly(FlightSpec.of("hover", f"rotorpy:{f}:Hover", link="direct", log_dir=None, duration_s=10.0))
    assert s["observes"] == "truth" and not s["crashed"]
    assert 1.9 < s["max_altitude_m"] < 2.2                              # z up read as up (else it falls or flies off)


def test_rotorpy_se3control_hovers_the_paper_quad():
    pytest.importorskip("rotorpy")
    s = fly(FlightSpec.of("hover", "rotorpy:rotorpy.controllers.quadrotor_control:SE3Control", link="direct", log_dir=None))
    assert not s["crashed"] and s["landed"]
    assert s["max_altitude_m"] == pytest.approx(2.0, abs=0.05)
    assert s["tracking"]["rms_pos_err_m"] < 0.05, s["tracking"]


# -- like with like: RotorPy's Hummingbird, its aerodynamics on ------------------------------

def _hummingbird_params():
    pytest.importorskip("rotorpy")
    from rotorpy.vehicles.hummingbird_params import quad_params
    return quad_params


def test_quad_params_of_rotorpy_hummingbird_are_rotorpys_own():
    theirs = _hummingbird_params()
    ours = rp.quad_params(load_airframe("rotorpy-hummingbird"))
    gains = ("k_w", "k_v", "kp_att", "kd_att")         # its controllers' gains, not the vehicle's
    assert set(theirs) - set(gains) <= set(ours)
    for k, v in theirs.items():
        if k == "rotor_pos":
            for n, r in v.items():
                assert np.allclose(ours[k][n], r, rtol=0.0, atol=1e-15), n
        elif k not in gains:
            assert np.array_equal(np.asarray(ours[k]), np.asarray(v)), (k, ours[k], v)


def _open_loop(airframes, wind_ned=(2.0, 1.0, 0.0), dt=0.004, steps=750):
    """RotorPy's Multirotor (aero on, its own params and integrator) and our Simulator, one per
    airframe, from the same tumbling state in a steady wind, the same rotor commands each step:
    the largest position (m) and attitude (deg) differences of each, and how far RotorPy's turned (rad)."""
    params = _hummingbird_params()                     # skips without rotorpy
    from rotorpy.vehicles.multirotor import Multirotor
    pos, vel, om = (0.0, 0.0, -10.0), (3.0, -2.0, 1.0), (0.5, -0.3, 0.8)
    q = quat_from_euler(math.radians(10), math.radians(-5), math.radians(30))
    w0 = [469.0] * 4
    sims = [Simulator(af, noise=False, ground=False, g_m_s2=9.81, wind=WindConfig(mean_ned_m_s=wind_ned))
            for af in airframes]
    for sim in sims:
        sim.reset(pos_ned_m=pos, vel_ned_m_s=vel, q_ned_frd=q, omega_frd_rad_s=om, rotor_speed_rad_s=w0)
    vehicle = Multirotor(params, aero=True)
    st = {"x": rp.ned_to_zup(pos), "v": rp.ned_to_zup(vel), "q": rp.quat_to_rotorpy(q), "w": rp.ned_to_zup(om),
          "wind": rp.ned_to_zup(wind_ned), "rotor_speeds": np.array(w0)}
    diffs = [[0.0, 0.0] for _ in sims]
    for k in range(steps):
        cmd = [469.0 + 60.0 * math.sin(2 * math.pi * (0.7 + 0.3 * i) * k * dt + i) for i in range(4)]
        st = vehicle.step(st, {"cmd_motor_speeds": np.array(cmd)}, dt)
        st["wind"] = rp.ned_to_zup(wind_ned)
        for sim, d in zip(sims, diffs):
            s = sim.step(dt, cmd)
            d[0] = max(d[0], float(np.linalg.norm(rp.ned_to_zup(s.pos_ned_m) - st["x"])))
            dot = min(1.0, abs(float(np.dot(rp.quat_to_rotorpy(s.q_ned_frd), st["q"]))))
            d[1] = max(d[1], 2.0 * math.degrees(math.acos(dot)))
    return diffs, Rotation.from_quat(st["q"]).magnitude()


def test_open_loop_tumbling_flight_is_rotorpys_with_its_aerodynamics():
    af = load_airframe("rotorpy-hummingbird")
    ((dp, da), (dp0, _)), turned = _open_loop([af, dataclasses.replace(af, aero=None)])
    assert dp < 1e-3 and da < 0.05, (dp, da)          # measured: 0.066 mm, 0.0005 deg over 3 s
    assert math.degrees(turned) > 90.0                 # it tumbled
    assert dp0 > 1.0, dp0                              # without the terms the same check fails (metres)


def test_se3control_through_the_adapter_flies_rotorpys_own_circle():
    """The adapter's SE3Control on our Simulator and RotorPy's simulate() on its Multirotor, the
    same reference (a 2 m circle at 2 m/s) and the same gains (quad_params carry no kp_att: RotorPy's
    defaults on both sides), 4 s at 100 Hz, aero on: the same path."""
    qp_rotorpy = _hummingbird_params()
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.estimators.nullestimator import NullEstimator
    from rotorpy.sensors.external_mocap import MotionCapture
    from rotorpy.sensors.imu import Imu
    from rotorpy.simulate import simulate
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.wind.default_winds import NoWind
    from rotorpy.world import World
    from xquad_hil.control.api import Inputs, VehicleState
    from xquad_hil.control.reference import Piece, Trajectory
    af = load_airframe("rotorpy-hummingbird")
    start, dt, steps = (0.0, 0.0, -2.0), 0.01, 400
    pieces = (Piece(0.0, "circle", radius_m=2.0, speed_m_s=2.0, ramp_s=2.0),)
    w_h = af.hover_speed_rad_s(9.81)

    cls = rp.adapter_for(SE3Control, "rotorpy.controllers.quadrotor_control:SE3Control")
    ctrl, traj = cls(af, 1.0 / dt, cls.Params()), Trajectory(pieces, start)
    sim = Simulator(af, noise=False, ground=False, g_m_s2=9.81)
    sim.reset(pos_ned_m=start, rotor_speed_rad_s=[w_h] * 4)
    ours, s = [], sim.truth
    for k in range(steps):
        vs = VehicleState(s.pos_ned_m, s.vel_ned_m_s, s.q_ned_frd, s.omega_frd_rad_s)
        cmd = ctrl.update(Inputs(k * dt, None, None, None, None, traj.at(k * dt), vs))
        s = sim.step(dt, [af.throttle_to_speed(u) for u in cmd.rotors])
        ours.append(rp.ned_to_zup(s.pos_ned_m))

    class Flat:                         # the same reference, as RotorPy's trajectory
        traj = Trajectory(pieces, start)

        def update(self, t):
            return rp.flat_output(self.traj.at(t))

    def theirs(ctrl_params):
        x0 = {"x": rp.ned_to_zup(start), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
              "wind": np.zeros(3), "rotor_speeds": np.full(4, w_h)}
        out = simulate(World.empty([-10, 10, -10, 10, -10, 10]), x0, Multirotor(qp_rotorpy, aero=True),
                       SE3Control(ctrl_params), Flat(), NoWind(), Imu(), MotionCapture(sampling_rate=100),
                       NullEstimator(), steps * dt, dt, 0.25, use_mocap=False, terminate=False)
        return out[1]["x"][1:steps + 1]
    ours = np.array(ours)
    d = np.linalg.norm(ours - theirs(rp.quad_params(af)), axis=1).max()
    assert d < 0.01, d                                   # measured: 1.4e-6 m
    ref = np.array([rp.ned_to_zup(traj.at((k + 1) * dt).pos_ned_m) for k in range(steps)])
    assert 0.03 < np.linalg.norm(ours - ref, axis=1).max() < 0.3   # it flew the circle, lagging it as SE3 does
    # RotorPy's own attitude gains (its quad_params' kp_att 544) fly another path: the check sees it
    assert np.linalg.norm(ours - theirs(qp_rotorpy), axis=1).max() > 0.01
