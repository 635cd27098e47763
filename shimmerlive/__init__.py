"""shimmerlive: live gait analysis and pedestrian dead reckoning for the Shimmer3 IMU."""

__version__ = "0.1.0"
