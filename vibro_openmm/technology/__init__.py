"""Stage 6 of the pipeline: per-segment impact statistics, media fields and technology models.

Modules: :mod:`.segments` (segment geometry), :mod:`.stats` (streamed event statistics),
:mod:`.arcbins` (segments grouped into arc-length bins), :mod:`.batchmeans` (per-period batch
tallies of the bins and their 95% intervals), :mod:`.fields` (coarse-grained media fields),
:mod:`.window` (the steady-state observation window and the container's frame),
:mod:`.convergence` (the stop rule of a run until converged), :mod:`.models` (dent, coverage,
roughness, residual stress, metal removal), :mod:`.sections` (interpolation across section
planes), :mod:`.surface_mesh` (those maps as the part's triangulated surface, .vtu and .ply). See
docs/technology.md.
"""
