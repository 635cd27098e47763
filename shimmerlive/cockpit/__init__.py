"""The experimenter's cockpit: protocols, the per-walk verdict, the metronome, the session
record and the stored calibrations.

Pure modules (no Qt, no threads, no clock) except :mod:`~shimmerlive.cockpit.metronome`'s
:class:`~shimmerlive.cockpit.metronome.Metronome`, which runs the beat on its own thread and plays
the click through the audio library when there is an output device. The panel
(:mod:`shimmerlive.ui`) and the live pipeline both build on these:

- :mod:`~shimmerlive.cockpit.protocol`: protocol files, the built-in ``thesis`` and ``free``
  protocols and :class:`~shimmerlive.cockpit.protocol.ProtocolRunner`, the step state machine
  whose labels (:class:`~shimmerlive.records.Label`) follow from the steps;
- :mod:`~shimmerlive.cockpit.verdict`: :func:`~shimmerlive.cockpit.verdict.summarise_walk` (a
  walk's row and verdict), the session table and the per-walk CSV;
- :mod:`~shimmerlive.cockpit.session_record`: subject, session, operator, notes, placement;
- :mod:`~shimmerlive.cockpit.calstore`: a unit's calibration saved and loaded per device ID.
"""
