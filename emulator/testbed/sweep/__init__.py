"""Monte Carlo sweeps: many closed-loop flights as Dask tasks, results as a Parquet dataset.

Information: ``fcemu sweep SPEC --out DIR`` (``emulator.testbed.commands.sweep``)
reads a TOML sweep file (:mod:`.spec`), expands it into runs, flies every run as
one Dask task (:mod:`.driver`, :mod:`.execute`) and appends one row per run to a
Parquet dataset under ``DIR`` (:mod:`.store`). ``fcemu sweep-report DIR``
(:mod:`.report`) reads it back. The plant's parameters are drawn per run
(:mod:`.variation`) while the firmware keeps its nominal design; a changed
integer law (gain scale, replaced constants) comes from :mod:`.law_variant`,
which ``fcemu replay-law`` (:mod:`.replay`) shares. See ``docs/sweeps.md``.
"""
