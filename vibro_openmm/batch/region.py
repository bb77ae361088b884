"""The box a section's particles stay in while the runner's escape guard holds.

Its walls' bounding box swept by the body motions, plus the margin within which the escape guard
lets media stray outside the walls (half the box diagonal plus two media radii,
:meth:`vibro_openmm.system.DEMSystem.escaped_media`).
:func:`vibro_openmm.batch.packing.pack_sections` sizes the cells from it and
:attr:`vibro_openmm.batch.layout.BatchLayout.max_coordinate` bounds the packed coordinates with it.

Units: mm.
"""

import numpy as np


def _walls_box(system):
    """Bounding box of a section's boundary pseudo-particles over the whole motion, mm."""
    n = system.n_media
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for b in np.unique(system.body[n:]):
        law = system.motions[b]
        X = system.body_frame[n:][system.body[n:] == b]
        if law.rotates:
            c = np.asarray(law.centre, dtype=float)
            rho = float(np.max(np.linalg.norm(X - c, axis=1)))
            blo, bhi = c - rho, c + rho
        else:
            blo, bhi = X.min(axis=0), X.max(axis=0)
        # d(t) - d(0) of a harmonic of amplitude a spans [-2a, 2a]
        sweep = 2.0 * sum((np.abs(np.asarray(h.amplitude, dtype=float)) for h in law.translation),
                          np.zeros(2))
        lo, hi = np.minimum(lo, blo - sweep), np.maximum(hi, bhi + sweep)
    return lo, hi


def cell_region(system):
    """Box a section's particles stay in while the escape guard holds, mm: (lo, hi)."""
    n = system.n_media
    lo, hi = _walls_box(system)
    r = system.radius[:n]
    margin = 0.5 * float(np.linalg.norm(hi - lo)) + 2.0 * float(r.max())
    media_lo = (system.positions[:n] - r[:, None]).min(axis=0)
    media_hi = (system.positions[:n] + r[:, None]).max(axis=0)
    return np.minimum(lo - margin, media_lo), np.maximum(hi + margin, media_hi)
