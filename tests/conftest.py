"""Hypothesis profiles: reproducible in CI, random while developing, long by hand.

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
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.register_profile("fuzz", max_examples=10 * settings.default.max_examples, deadline=None)


def _profile() -> str:
    chosen = os.environ.get("HYPOTHESIS_PROFILE")
    if chosen:
        return chosen
    return "ci" if os.environ.get("CI") else "dev"


settings.load_profile(_profile())
