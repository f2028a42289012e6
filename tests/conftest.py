import os
import tempfile
import warnings

import pytest

from procs import children, end_leftovers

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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    """A test that starts a process ends it, pass or fail: one still running when the test's
    body is done is killed (with a warning when the test passed: its own cleanup is missing).
    Processes of fixtures (set up before the body) are theirs to end."""
    before = set(children(os.getpid()))
    outcome = yield
    ended = end_leftovers(before)
    if ended and outcome.excinfo is None:
        warnings.warn(f"{item.nodeid} left running, killed: {'; '.join(ended)}")
