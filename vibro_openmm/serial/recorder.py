"""Vectorised recorder of boundary contact events (docs/model.md section 7).

A contact is one medium touching one body surface: the pair key is ``i * B + b`` (i the medium,
b the body id, B one more than the largest body id), however many of the body's pseudo-particles
the medium touches. Open contacts are kept as arrays sorted by that key; each sample first merges
the touching (medium, pseudo-particle) pairs of the step into one row per key, then merges those
rows into the open contacts with :func:`numpy.searchsorted`, with no loop over contacts. Units:
ms, m/s, N, mm, mJ.
"""

import numpy as np

from ..events import EVENT_DTYPE, concatenate_events

_OPEN_FIELDS = ("t_start", "v_n", "v_t", "f_max", "delta_max", "w_n", "w_t")


class EventRecorder:
    """Opens, updates and closes media-surface contacts once per step.

    Parameters
    ----------
    system : DEMSystem
        Supplies the segment and body ids of the boundary rows.
    dt : float
        Time step, ms (duration = number of samples times dt; works are sums over dt).
    """

    def __init__(self, system, dt):
        self.n_media = system.n_media
        self.segment = system.segment
        self.body = system.body
        self.n_keys = int(max(0, system.body.max(initial=0))) + 1
        self.dt = float(dt)
        self.keys = np.empty(0, dtype=np.int64)
        self.first = np.empty(0, dtype=np.int64)
        self.n_steps = np.empty(0, dtype=np.int64)
        self.open = {name: np.empty(0) for name in _OPEN_FIELDS}
        self._done = []

    def _touches(self, evaluation):
        """This sample's contacts, one row per (medium, body), sorted by key.

        Returns the keys and a dict of arrays per row: ``j``, the row's leading pseudo-particle
        (the largest normal force of its pairs, the lowest index among equal ones; the pair of
        first touch of a contact that opens at this sample), with its ``u_n`` and ``u_t`` (m/s);
        ``fn``, the magnitude of the summed normal force |sum F_n n| (N); ``p_n`` and ``p_t``, the
        summed normal and slip power (W); ``delta``, the largest overlap (mm).
        """
        pf = evaluation.pair
        sel = np.flatnonzero((evaluation.j >= self.n_media) & (pf.delta > 0.0))
        i, j = evaluation.i[sel], evaluation.j[sel]
        keys = i * self.n_keys + self.body[j]
        fn = pf.fn[sel]
        order = np.lexsort((j, -fn, keys))
        keys, j, fn = keys[order], j[order], fn[order]
        u_n, u_t, ft = pf.u_n[sel][order], pf.u_t[sel][order], pf.ft[sel][order]
        nx, ny, delta = pf.nx[sel][order], pf.ny[sel][order], pf.delta[sel][order]
        head = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]]) if len(keys) else \
            np.empty(0, dtype=np.int64)
        rows = {"j": j[head], "u_n": u_n[head], "u_t": u_t[head]}
        if len(keys):
            rows["fn"] = np.hypot(np.add.reduceat(fn * nx, head), np.add.reduceat(fn * ny, head))
            rows["p_n"] = np.add.reduceat(fn * (-u_n), head)
            rows["p_t"] = np.add.reduceat(np.abs(ft * u_t), head)
            rows["delta"] = np.maximum.reduceat(delta, head)
        else:
            rows.update({name: np.empty(0) for name in ("fn", "p_n", "p_t", "delta")})
        return keys[head], rows

    def sample(self, t, evaluation):
        """Record one step's sample at time ``t`` (ms) from an :class:`~.forces.Evaluation`."""
        keys, c = self._touches(evaluation)

        pos = np.searchsorted(self.keys, keys)
        pos_c = np.minimum(pos, max(len(self.keys) - 1, 0))
        known = (pos < len(self.keys)) & (self.keys[pos_c] == keys) if len(self.keys) else \
            np.zeros(len(keys), dtype=bool)
        still = np.zeros(len(self.keys), dtype=bool)
        still[pos[known]] = True

        # contacts that go on
        at, k = pos[known], known
        o = self.open
        o["f_max"][at] = np.maximum(o["f_max"][at], c["fn"][k])
        o["delta_max"][at] = np.maximum(o["delta_max"][at], c["delta"][k])
        o["w_n"][at] += c["p_n"][k] * self.dt
        o["w_t"][at] += c["p_t"][k] * self.dt
        self.n_steps[at] += 1

        # contacts that ended
        if not still.all():
            self._close(np.flatnonzero(~still))

        # contacts that begin
        new = ~known
        n_new = np.count_nonzero(new)
        fresh = {"t_start": np.full(n_new, float(t)), "v_n": -c["u_n"][new], "v_t": c["u_t"][new],
                 "f_max": c["fn"][new], "delta_max": c["delta"][new], "w_n": np.zeros(n_new),
                 "w_t": np.zeros(n_new)}
        keys_all = np.concatenate([self.keys[still], keys[new]])
        order = np.argsort(keys_all, kind="stable")
        self.keys = keys_all[order]
        self.first = np.concatenate([self.first[still], c["j"][new]])[order]
        self.n_steps = np.concatenate([self.n_steps[still], np.ones(n_new, dtype=np.int64)])[order]
        self.open = {name: np.concatenate([o[name][still], fresh[name]])[order]
                     for name in _OPEN_FIELDS}

    def _close(self, rows):
        ev = np.zeros(len(rows), dtype=EVENT_DTYPE)
        j = self.first[rows]
        ev["segment"] = self.segment[j]
        ev["body"] = self.body[j]
        ev["particle"] = self.keys[rows] // self.n_keys
        ev["duration"] = self.n_steps[rows] * self.dt
        for name in _OPEN_FIELDS:
            ev[name] = self.open[name][rows]
        self._done.append(ev)

    def drain(self):
        """Finished events since the last call, in order of their end (array of EVENT_DTYPE)."""
        out = concatenate_events(self._done)
        self._done = []
        return out

    @property
    def n_open(self):
        """Number of contacts open now."""
        return len(self.keys)

    def get_state(self):
        """Copy of the open contacts and the undrained events."""
        return {"keys": self.keys.copy(), "first": self.first.copy(),
                "n_steps": self.n_steps.copy(),
                "open": {k: v.copy() for k, v in self.open.items()},
                "done": [d.copy() for d in self._done]}

    def set_state(self, state):
        """Restore a state from :meth:`get_state`."""
        self.keys, self.n_steps = state["keys"].copy(), state["n_steps"].copy()
        self.first = state["first"].copy()
        self.open = {k: v.copy() for k, v in state["open"].items()}
        self._done = [d.copy() for d in state["done"]]
