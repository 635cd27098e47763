import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


def pytest_addoption(parser):
    parser.addoption(
        "--shimmer-port",
        action="store",
        default=None,
        help="serial port of a real Shimmer3 (e.g. /dev/rfcomm0); enables hardware tests",
    )
