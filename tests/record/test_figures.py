"""`figures`: a PNG per paper figure (read back: size, not blank) and CSVs equal to the recording."""
import csv
import math

import numpy as np
import pytest

from xquad_hil import load_airframe
from xquad_hil.cli import main
from xquad_hil.record import figures as F
from xquad_hil.record.recording import read_series, write_series

mi = pytest.importorskip("matplotlib.image")


def _recording(path):
    t = np.arange(0.0, 4.0, 0.01)
    pos = np.column_stack([0.5 * t, np.sin(t), -(1 + 0.25 * t)])
    att = np.column_stack([10 * np.sin(2 * t), 5 * np.cos(t), 30 * t])
    write_series(path, load_airframe("paper-x"), {
        "plots/pos_ned_m": (list(t), pos.tolist()), "plots/altitude_m": (list(t), (-pos[:, 2:]).tolist()),
        "plots/attitude_deg": (list(t), att.tolist())}, meta={"test": "figures"})
    return path


def test_pngs_and_csvs_from_a_recording(tmp_path, capsys):
    rrd = _recording(tmp_path / "run.rrd")
    out = tmp_path / "figs"
    assert main(["figures", str(rrd), "--out", str(out)]) == 0
    stems = [f.stem for f in F.FIGURES] + [F.PATH_FIGURE.stem]
    assert len(stems) == 9
    for stem in stems:
        img = mi.imread(out / f"{stem}.png")
        assert img.shape[0] >= 400 and img.shape[1] >= 600
        rgb = img[..., :3]
        assert rgb.std() > 0.05 and (rgb < 0.5).mean() > 0.001      # not blank: lines and text drawn
    assert not list(out.glob(".*"))                                  # no temporary files left
    for fig in F.FIGURES + (F.PATH_FIGURE,):
        t, v = read_series(rrd, fig.entity)
        with open(out / f"{fig.stem}.csv") as f:
            rows = list(csv.reader(f))
        assert rows[0] == ["sim_time_s", *fig.names]
        got = np.array(rows[1:], dtype=float)
        assert got.shape == (len(t), 1 + len(fig.columns))
        assert np.array_equal(got[:, 0], t)
        assert np.array_equal(got[:, 1:], v.reshape(len(t), -1)[:, list(fig.columns)])
    assert "fig16_path_3d.png" in capsys.readouterr().out


def test_figures_from_a_tlog(tmp_path):
    from pymavlink.dialects.v20 import common as mav
    m = mav.MAVLink(None, srcSystem=1)
    data = b""
    for k in range(50):
        ts = 1_700_000_000 + 0.02 * k
        msg = m.attitude_encode(int(20 * k), 0.01 * k, -0.02 * k, 0.5, 0, 0, 0)
        data += int(ts * 1e6).to_bytes(8, "big") + msg.pack(m)
        msg = m.local_position_ned_encode(int(20 * k), 0.1 * k, 0.0, -0.05 * k, 0, 0, 0)
        data += int(ts * 1e6).to_bytes(8, "big") + msg.pack(m)
    p = tmp_path / "f.tlog"
    p.write_bytes(data)
    written = F.figures(p, tmp_path / "out")
    assert (tmp_path / "out" / "fig11_roll.png") in written
    rows = list(csv.reader(open(tmp_path / "out" / "fig11_roll.csv")))
    assert len(rows) == 51 and float(rows[-1][1]) == pytest.approx(math.degrees(0.49), abs=1e-4)
    alt = np.array(list(csv.reader(open(tmp_path / "out" / "fig08_altitude.csv")))[1:], dtype=float)
    assert alt[-1, 1] == pytest.approx(0.05 * 49, abs=1e-5)


def test_bad_inputs_one_line(tmp_path, capsys, monkeypatch):
    assert main(["figures", str(tmp_path / "none.rrd"), "--out", str(tmp_path)]) == 2
    assert "none.rrd: file not found" in capsys.readouterr().err
    (tmp_path / "x.csv").write_text("a\n")
    assert main(["figures", str(tmp_path / "x.csv"), "--out", str(tmp_path)]) == 2
    assert "expected a recording (.rrd) or a MAVLink log (.tlog)" in capsys.readouterr().err
    rrd = _recording(tmp_path / "r.rrd")
    import builtins
    real = builtins.__import__
    monkeypatch.setattr(builtins, "__import__", lambda n, *a, **k: (_ for _ in ()).throw(ImportError(n))
                        if n == "matplotlib" else real(n, *a, **k))
    assert main(["figures", str(rrd), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "pip install 'xquad-hil[figures]'" in err and len(err.strip().splitlines()) == 1
