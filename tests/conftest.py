"""Suite-wide set-up: hypothesis profiles, and Ctrl-C reaching the processes tests start.

Hypothesis profiles: reproducible in CI, random while developing, long by hand.

* ``ci`` (chosen when the ``CI`` environment variable is set, as ``.ci/run``'s
  runner does): ``derandomize=True`` and no example database, so every run of
  the suite tries exactly the same examples; a failure in CI is a failure of
  the code under test, never of the draw. Each test keeps its own
  ``max_examples``.
* ``dev`` (the default): hypothesis's random search with its example
  database (``.hypothesis/``), which replays any failure it has found.
* ``fuzz``: ten times hypothesis's default examples for the tests that do not
  set their own ``max_examples``; for a longer random search by hand. The
  long fuzz target of the wire formats is ``scripts/fuzz_streams.py``
  (``docs/fuzzing.md``).

``HYPOTHESIS_PROFILE=<name>`` overrides the choice.

Ctrl-C: several tests stop an ``fcemu``/``fcgs`` process with SIGINT, as a user's
Ctrl-C, and expect its clean "interrupted" exit. A suite started as a background
job of a non-interactive shell (``cmd &`` in a script, some CI runners) inherits
SIGINT *ignored*, the children it starts inherit that, and Python then installs
no KeyboardInterrupt handler: those tests would fail (their processes ignore the
signal) for a reason outside the code. The suite therefore handles SIGINT itself,
so that every child starts with the default disposition.
"""

from __future__ import annotations

import os
import signal

from hypothesis import settings

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.register_profile("fuzz", max_examples=10 * settings.default.max_examples, deadline=None)


def _profile() -> str:
    chosen = os.environ.get("HYPOTHESIS_PROFILE")
    if chosen:
        return chosen
    return "ci" if os.environ.get("CI") else "dev"


settings.load_profile(_profile())
