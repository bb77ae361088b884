"""Stage 6 of the pipeline: per-segment impact statistics, media fields and technology models.

Modules: :mod:`.segments` (segment geometry), :mod:`.stats` (streamed event statistics),
:mod:`.fields` (coarse-grained media fields), :mod:`.window` (the steady-state observation
window and the container's frame), :mod:`.models` (dent, coverage, roughness, residual
stress, metal removal), :mod:`.sections` (interpolation across section planes). See
docs/technology.md.
"""
