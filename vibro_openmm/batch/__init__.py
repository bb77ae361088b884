"""Batched sections: several sections of one regime packed into one DEMSystem, one OpenMM Context.

A GPU runs one section of 10,000 balls far below its capacity: the step costs about the same for
many more particles. :func:`pack_sections` places several sections side by side on a 2-D grid, far
enough apart that no pair of particles of two sections can ever come within the contact search's
cutoff, and renumbers their particles, bodies, segments and material types (each section keeps
its own pair table, :func:`merge_tables`) into one :class:`PackedSystem`;
:class:`BatchLayout` maps back (:func:`split_events`, :func:`split_systems`,
:meth:`BatchLayout.section_positions`). :func:`run_batched` settles each section as
:func:`vibro_openmm.job.run_job` does (or all together, :func:`settle_packed`), vibrates them
together in one engine and writes each section's output directory exactly as ``run_job`` would
(``scene.toml``, ``results.h5``, plots, ``summary.md``, a trajectory when asked), plus the
provenance of the batch (docs/batch.md).

Modules, one job each:

* :mod:`.layout`: where each section lies (:class:`SectionSlot`, :class:`BatchLayout`) and the
  packed system (:class:`PackedSystem`);
* :mod:`.region`: the box a section's particles stay in while the escape guard holds;
* :mod:`.compatibility`: which sections can share an engine (:func:`check_batchable`);
* :mod:`.tables`: one pair table for sections with their own (:func:`merge_tables`);
* :mod:`.packing`: placement on the grid (:func:`pack_sections`);
* :mod:`.split`: back to each section's numbering and frame (:func:`split_events`,
  :func:`split_systems`);
* :mod:`.precision`: the rounding of large coordinates and its refusal (:func:`check_precision`);
* :mod:`.settling`: packed settling (:func:`settle_packed`);
* :mod:`.runner`: the batched job and its outputs (:func:`run_batched`).

Units: mm, ms, g; m/s; rad/ms.
"""

from .compatibility import TOLERANCE, check_batchable
from .layout import BatchLayout, PackedSystem, SectionSlot
from .packing import QUANTUM_DIVISIONS, pack_sections
from .precision import POSITION_BITS, SINGLE_RESOLUTION_LIMIT, check_precision, position_resolution
from .runner import BATCH_CHECKPOINT, BATCH_MEMBER, SETTLE_MODES, run_batched
from .settling import settle_packed
from .split import split_events, split_systems
from .tables import TABLE_FIELDS, merge_tables

__all__ = ["TOLERANCE", "check_batchable", "BatchLayout", "PackedSystem", "SectionSlot",
           "QUANTUM_DIVISIONS", "pack_sections", "POSITION_BITS", "SINGLE_RESOLUTION_LIMIT",
           "check_precision", "position_resolution", "BATCH_CHECKPOINT", "BATCH_MEMBER",
           "SETTLE_MODES", "run_batched", "settle_packed", "split_events", "split_systems",
           "TABLE_FIELDS", "merge_tables"]
