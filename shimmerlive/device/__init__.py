"""The Shimmer3 device layer.

Pure (no I/O, no threads, no clock): :mod:`~shimmerlive.device.protocol` (channel table, commands,
framing decoder), :mod:`~shimmerlive.device.calibration`, :mod:`~shimmerlive.device.unit`
(unit configuration, sample encoder, stream decoder), :mod:`~shimmerlive.device.faults`.
I/O: :mod:`~shimmerlive.device.transport` (the one pyserial importer),
:mod:`~shimmerlive.device.session` (synchronous device session) and
:mod:`~shimmerlive.device.emulator` (firmware emulator on a pseudo-terminal).
See docs/protocol.md.
"""
