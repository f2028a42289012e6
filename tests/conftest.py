import os
import tempfile

import pytest

# Rerun keeps config and analytics under the XDG folders: keep them in a temp folder.
_XDG = tempfile.mkdtemp(prefix="xquad-test-xdg-")
for _k in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME"):
    os.environ[_k] = os.path.join(_XDG, _k.lower())
os.environ["RERUN_TELEMETRY_ENABLED"] = "false"  # noqa


@pytest.fixture
def logdir(tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    return d
