"""Data files are found from the installed package, not only from the source tree."""
import subprocess
import sys


def test_data_files_found_outside_the_source_tree(tmp_path):
    code = ("import xquad_hil, xquad_hil.config as c, sys;"
            "from xquad_hil import load_airframe;"
            "from xquad_hil.hil.profiles import load_profile;"
            "from xquad_hil.pilot import load_scenario;"
            "assert load_airframe('paper-x').mass_kg == 1.1;"
            "assert load_airframe('paper-table2').name == 'paper-table2';"
            "[load_profile(p) for p in ('px4', 'px4-sitl', 'kk2', 'paper', 'controller')];"
            "[load_scenario(s) for s in c.shipped_names('scenarios')];"
            "assert c.data_path('examples', 'paper-table1').is_file();"
            "print(xquad_hil.__file__)")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert len(__import__("xquad_hil.config", fromlist=["x"]).shipped_names("scenarios")) == 10


def test_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "xquad_hil", "--help"], capture_output=True, text=True)
    for cmd in ("fly", "hil", "kk2", "controller", "view", "replay", "ports", "perf", "bench"):
        assert cmd in out.stdout
