"""How finely a packed engine stores positions far from the origin: :func:`position_resolution`,
and :func:`check_precision`, which refuses single precision where the rounding is a sizeable part
of an impact's overlap.

Units: mm.
"""

import math

from ..errors import UserError

#: Single precision: refuse a batch whose position resolution exceeds this fraction of the overlap
#: of a head-on impact at the design speed.
SINGLE_RESOLUTION_LIMIT = 0.01

#: Significant bits of a stored position as the contact geometry sees it: float32 in single,
#: float32 plus OpenMM's float32 position correction in mixed (the plugin reads both, docs/gpu.md),
#: float64 in double (and on the Reference and CPU platforms).
POSITION_BITS = {"single": 24, "mixed": 48, "double": 53}


def position_resolution(coordinate, precision):
    """Rounding of a stored position of magnitude ``coordinate`` (mm): half its last place in
    ``precision`` (:data:`POSITION_BITS`), mm."""
    bits = POSITION_BITS.get(precision, 53)
    return 0.5 * 2.0 ** (math.floor(math.log2(max(coordinate, 1e-300))) + 1 - bits)


def check_precision(packed, layout, precision):
    """Refuse single precision where the batch's coordinates round positions by more than
    ``SINGLE_RESOLUTION_LIMIT`` of a head-on impact's overlap at the design speed.

    Returns
    -------
    (float, float)
        The largest coordinate and its resolution, mm.
    """
    from ..engine.builder import OVERLAP_SAFETY, design_overlap
    coordinate = layout.max_coordinate
    resolution = position_resolution(coordinate, precision)
    overlap = design_overlap(packed) / OVERLAP_SAFETY
    if precision == "single" and resolution > SINGLE_RESOLUTION_LIMIT * overlap:
        raise UserError(f"--precision single: the batch's coordinates reach {coordinate:.4g} mm, "
                        f"where a float rounds positions by {resolution:.3g} mm, "
                        f"{resolution / overlap:.2%} of a typical impact overlap "
                        f"({overlap:.3g} mm; limit {SINGLE_RESOLUTION_LIMIT:.0%}); use "
                        "--precision mixed, or batch fewer or smaller sections")
    return coordinate, resolution

