"""The controller's estimate beside the truth, in the recording."""
import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from xquad_hil.hil.estimate import EstimateTap
from xquad_hil.hil.node import HilNode
from xquad_hil.hil.profiles import load_profile
from xquad_hil.record.recording import Recorder, read_series
from xquad_hil.session import output_map
from xquad_hil.sim.airframe import load_airframe
from xquad_hil.sim.simulator import Simulator


def test_px4_global_position_goes_into_our_ned_frame_with_its_error(tmp_path):
    af, prof = load_airframe(), load_profile("px4-sitl")
    sim = Simulator(af, seed=0)
    sim.reset(pos_ned_m=(3.0, -4.0, -10.0))
    node = HilNode(sim, prof, output_map(prof, af))
    rec = Recorder(tmp_path / "e.rrd", af, meta={})
    tap = EstimateTap(node, rec.series)
    truth = sim.truth
    for k in range(5):
        sim.step(0.004, [af.hover_speed_rad_s()] * 4)
        lat, lon, alt = sim.geo.ned_to_geodetic(truth.pos_ned_m[0] + 1.0, truth.pos_ned_m[1] - 2.0,
                                                truth.pos_ned_m[2] + 0.5)
        m = mavlink.MAVLink_global_position_int_message(k, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                        int(round(alt * 1000)), 0, 0, 0, 0, 0)
        tap.handle(m)
        tap.handle(mavlink.MAVLink_attitude_message(k, 0.1, -0.2, 0.3, 0, 0, 0))
    rec.close()
    _, err = read_series(tmp_path / "e.rrd", "plots/px4/error_ned_m")
    moved = np.array(sim.truth.pos_ned_m) - np.array(truth.pos_ned_m)      # truth moved a little
    # degE7 and mm on the wire: ~1 cm horizontally, 1 mm vertically
    assert np.abs(err[-1] - (np.array([1.0, -2.0, 0.5]) - moved)).max() < 0.02
    _, att = read_series(tmp_path / "e.rrd", "plots/px4/attitude_deg")
    assert np.allclose(att[-1], np.degrees([0.1, -0.2, 0.3]), atol=1e-4)
    assert tap.counts == {"GLOBAL_POSITION_INT": 5, "ATTITUDE": 5}
