"""Dryden turbulence (MIL-F-8785C, low altitude): the spectrum of a long seeded realisation
against the analytic one (and a wrong length or intensity failing the same check), its own
random stream, its table in a scenario."""
import math

import numpy as np
import pytest
from scipy.signal import welch

from xquad_hil.config import ConfigError, Table, data_path
from xquad_hil.sim.environment import (Wind, WindConfig, dryden_lengths_m, dryden_psd, dryden_sigmas_m_s,
                                       wind_from_table)
from xquad_hil.sim.sensors import Noise

DT_S, N, H_M, W20_M_S = 0.05, 2 ** 16, 5.0, 10.0     # 55 min of turbulence: ~900 of u's time constants
BANDS_HZ = np.geomspace(0.04, 2.0, 7)                # below Nyquist / 5: aliasing under 2 %
PSD_BAND = (0.8, 1.25)      # a band's Welch mean / the analytic mean; seeds 0-3 fall within 0.87..1.12
STD_TOL = 0.05              # sample sigma / sigma; seeds 0-3 within 0.97..1.03


def test_lengths_and_intensities_are_the_standards():
    lu, lw = dryden_lengths_m(100 * 0.3048)           # 100 ft
    assert lw == pytest.approx(30.48)
    assert lu == pytest.approx(100 / (0.177 + 0.0823) ** 1.2 * 0.3048)
    su, sw = dryden_sigmas_m_s(100 * 0.3048, 1.5)
    assert sw == 1.5 and su == pytest.approx(1.5 / (0.177 + 0.0823) ** 0.4)
    assert dryden_lengths_m(0.5) == dryden_lengths_m(10 * 0.3048)      # held to the model's 10..1000 ft
    assert dryden_lengths_m(900.0) == dryden_lengths_m(1000 * 0.3048)
    w = np.linspace(0.0, 2000.0, 400001)
    for ax in "uvw":                                   # one-sided spectra integrate to sigma^2
        assert np.trapezoid(dryden_psd(w, 20.0, 1.3, 7.0, ax), w) == pytest.approx(1.69, rel=2e-3)


def _realisation():
    """u, v, w (m/s) of a vehicle at rest 5 m up in a 10 m/s east wind (u east, v south, w down)."""
    wind = Wind(WindConfig(mean_ned_m_s=(0.0, W20_M_S, 0.0), turbulence="dryden"), Noise(1), Noise(0))
    out = np.array([wind.step(DT_S, H_M, (0.0, 0.0, 0.0)) for _ in range(N)])
    return {"u": out[:, 1] - W20_M_S, "v": -out[:, 0], "w": out[:, 2]}


def _band_ratios(y, length_m, sigma_m_s, axis):
    f, s = welch(y, fs=1.0 / DT_S, nperseg=2048)
    out = []
    for lo, hi in zip(BANDS_HZ, BANDS_HZ[1:]):
        k = (f >= lo) & (f < hi)
        model = 2.0 * math.pi * dryden_psd(2.0 * math.pi * f[k], length_m, sigma_m_s, W20_M_S, axis)  # per Hz
        out.append(s[k].mean() / model.mean())
    return np.array(out)


def _fits(r):
    return bool(np.all((r > PSD_BAND[0]) & (r < PSD_BAND[1])))


def test_psd_of_a_seeded_realisation_is_drydens():
    comps = _realisation()
    lu, lw = dryden_lengths_m(H_M)
    su, sw = dryden_sigmas_m_s(H_M, 0.1 * W20_M_S)       # intensities from the wind at 6 m
    for ax, y in comps.items():
        length, sigma = (lw, sw) if ax == "w" else (lu, su)
        r = _band_ratios(y, length, sigma, ax)
        assert _fits(r), (ax, r.round(3))
        assert abs(y.std() / sigma - 1.0) < STD_TOL, (ax, y.std(), sigma)
        # the same checks fail a spectrum of twice the length, or of 1.2x (std: 1.1x) the intensity
        assert not _fits(_band_ratios(y, 2.0 * length, sigma, ax)), ax
        assert not _fits(_band_ratios(y, length, 1.2 * sigma, ax)), ax
        assert abs(y.std() / (1.1 * sigma) - 1.0) > STD_TOL, ax
        if ax != "w":     # u and v swapped: the longitudinal and lateral shapes differ
            other = "v" if ax == "u" else "u"
            assert not _fits(_band_ratios(y, length, sigma, other)), ax


def test_turbulence_is_seeded_and_draws_from_its_own_stream():
    def run(turb, seed):
        cfg = WindConfig(mean_ned_m_s=(4.0, 0.0, 0.0), gust_sigma_m_s=0.7, turbulence=turb,
                         turbulence_sigma_m_s=1.0 if turb == "dryden" else None)
        w = Wind(cfg, Noise(seed), Noise(seed + 1) if turb == "dryden" else None)
        out = []
        for k in range(500):
            out.append((w.step(0.004, 2.0 + k * 0.01, (1.0, 0.5, -0.2)), tuple(w.gust)))
        return out
    a, b, c, off = run("dryden", 3), run("dryden", 3), run("dryden", 4), run("none", 3)
    assert a == b                                                   # reproducible
    assert [x for x, _ in a] != [x for x, _ in c]                   # another seed, other air
    assert [g for _, g in a] == [g for _, g in off]                 # the gusts are unchanged by it
    assert [x for x, _ in a] != [x for x, _ in off]


def test_scenario_wind_table(tmp_path):
    f = tmp_path / "s.toml"
    t = Table({"mean_ned_m_s": [3, 0, 0], "turbulence": "dryden", "turbulence_sigma_m_s": 1.5}, f, "wind.")
    assert wind_from_table(t) == WindConfig(mean_ned_m_s=(3.0, 0.0, 0.0), turbulence="dryden",
                                            turbulence_sigma_m_s=1.5)
    assert wind_from_table(Table({}, f, "wind.")) == WindConfig()
    for bad, why in (({"turbulence": "karman"}, "wind.turbulence: must be one of none, dryden"),
                     ({"turbulence_sigma_m_s": 1.0}, 'wind.turbulence_sigma_m_s: needs turbulence = "dryden"'),
                     ({"turbulence": "dryden", "turbulence_sigma_m_s": -1}, "must be >= 0"),
                     ({"gusts": 1.0}, "wind.gusts: unknown key"),
                     ({"turbulence": "dryden"}, "wind.turbulence: its intensity is 0.1 x the wind at 6 m")):
        with pytest.raises(ConfigError, match=why):
            wind_from_table(Table(bad, f, "wind."))


WIND = """
[wind]
mean_ned_m_s = [5.0, 0.0, 0.0]
turbulence = "dryden"
"""


def test_a_scenario_and_a_sweep_grid_fly_it(tmp_path):
    from xquad_hil.flightspec import FlightSpec
    from xquad_hil.fly import fly
    from xquad_hil.pilot import load_scenario
    from xquad_hil.sweep.spec import load_spec, plan
    from xquad_hil.sweep.worker import flight_spec, task
    sc = tmp_path / "gusty-hover.toml"
    sc.write_text(data_path("scenarios", "hover").read_text() + WIND)     # the shipped hover, in a wind
    assert load_scenario(sc).wind == WindConfig(mean_ned_m_s=(5.0, 0.0, 0.0), turbulence="dryden")
    s = fly(FlightSpec.of(str(sc), link="direct", log_dir=None, seed=2, duration_s=2.5))
    wind = s["final_truth"].wind_ned_m_s
    assert wind != (5.0, 0.0, 0.0) and abs(wind[0] - 5.0) < 3.0 and not s["crashed"]   # it blows, round 5 m/s
    spec = tmp_path / "spec.toml"
    for scenario, base in (("gusty-hover.toml", (5.0, 0.0, 0.0)), ("hover", (0.0, 0.0, 0.0))):
        spec.write_text(f'scenario = "{scenario}"\n[grid]\n"wind.turbulence_sigma_m_s" = [0, 1.5]\n')
        sp = load_spec(spec)
        winds = [flight_spec(task(sp, f)).wind for f in plan(sp)]
        assert winds == [WindConfig(mean_ned_m_s=base, turbulence="dryden", turbulence_sigma_m_s=v)
                         for v in (0.0, 1.5)]
