import os

import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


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
