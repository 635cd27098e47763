import os

import pytest
from hypothesis import settings

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

# Property tests draw the same examples on every run, so a run's outcome depends only on the
# code; SHIMMERLIVE_HYPOTHESIS=random draws new ones (a deeper search, e.g. before a release).
settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("random", derandomize=False, database=None)
settings.load_profile(os.environ.get("SHIMMERLIVE_HYPOTHESIS", "repeatable"))


def pytest_addoption(parser):
    parser.addoption(
        "--shimmer-port",
        action="store",
        default=None,
        help="serial port of a real Shimmer3 (e.g. /dev/rfcomm0); enables hardware tests",
    )


@pytest.fixture
def shimmer_port(request):
    """The port given with ``--shimmer-port``; skips the test when none was given."""
    port = request.config.getoption("--shimmer-port")
    if not port:
        pytest.skip("needs a real Shimmer3: pass --shimmer-port PORT (e.g. /dev/rfcomm0)")
    return port
