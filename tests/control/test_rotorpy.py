"""The RotorPy adapter: its frame changes (round trips and signs), quad_params against our
own model's forces, a RotorPy-style controller that does not import RotorPy, and
RotorPy's own SE3Control hovering the paper's quad (when RotorPy is installed)."""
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
from xquad_hil.sim.frames import dcm_frd_to_ned, quat_from_euler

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
