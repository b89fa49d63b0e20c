"""Closed-loop flights: scenarios, the scripted pilot, the vision stand-in, recording, summary, plots.

``emulator.testbed.flight.scenarios.SCENARIOS`` is the registry ``fcemu scenarios``
lists and ``fcemu fly --scenario NAME`` flies (``emulator.testbed.flight.runner``).
See ``docs/flight.md``.
"""
