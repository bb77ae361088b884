"""One pair table for packed sections that keep their own tables: :func:`merge_tables`.

Units: those of :class:`vibro_openmm.contact.PairTable` (N/mm^2, mm, ms).
"""

import dataclasses

import numpy as np

#: Pair-table arrays (per type pair).
TABLE_FIELDS = ("e_star", "damping", "k_n", "mu", "gamma_t", "mu_r", "contact_time")


def _same_table(a, b):
    """Whether two pair tables are equal: one contact model, type count and every array."""
    if a.model != b.model or a.n_types != b.n_types:
        return False
    for field in TABLE_FIELDS:
        x, y = getattr(a, field), getattr(b, field)
        if (x is None) != (y is None) or x is not None and not np.array_equal(x, y,
                                                                               equal_nan=True):
            return False
    return True


def merge_tables(tables):
    """One pair table for sections with their own tables: a block of types per distinct table.

    Sections with equal tables share a block. A pair of types of two blocks never meets (the
    sections do not interact); its entries repeat a pair of the lower block's own table (the row
    type with the column type clipped to the block), so that every entry is a valid parameter set
    and the table's ranges (shortest contact time, softest pair) are those of the sections.

    Parameters
    ----------
    tables : sequence of PairTable
        One per section, all of one contact model.

    Returns
    -------
    table : PairTable
    type_offsets : list of int
        Packed type = section type + type_offsets[k].
    """
    blocks, starts, type_offsets = [], [], []
    total = 0
    for t in tables:
        for block, start in zip(blocks, starts):
            if _same_table(t, block):
                type_offsets.append(start)
                break
        else:
            blocks.append(t)
            starts.append(total)
            type_offsets.append(total)
            total += t.n_types
    if len(blocks) == 1:
        return blocks[0], type_offsets
    merged = {}
    for field in TABLE_FIELDS:
        if any(getattr(b, field) is None for b in blocks):
            merged[field] = None
            continue
        out = np.empty((total, total))
        for i, (bi, si) in enumerate(zip(blocks, starts)):
            vi = np.asarray(getattr(bi, field), dtype=float)
            for j, (bj, sj) in enumerate(zip(blocks, starts)):
                if j < i:
                    continue
                cols = np.minimum(np.arange(bj.n_types), bi.n_types - 1)
                block = vi if i == j else vi[:, cols]
                out[si:si + bi.n_types, sj:sj + bj.n_types] = block
                out[sj:sj + bj.n_types, si:si + bi.n_types] = block.T
        merged[field] = out
    return dataclasses.replace(blocks[0], **merged), type_offsets
