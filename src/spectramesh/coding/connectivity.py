"""Lossless coding of a face array: in the caller's face order, or in the coder's own.

By default (method 1, this module) the decoder gets back exactly ``F`` (same faces, same
order, same first corner of each face, same vertex indices), on any mesh: open, closed,
several components, non-manifold edges and vertices, unreferenced vertices, repeated or
degenerate faces. With ``any_order=True`` (method 2, :mod:`.conquest`) it gets back the
same oriented faces and vertex indices in an order the coder chooses, for a fraction of
the size (3.9 to 9.5 bits per vertex instead of 14.9 to 27.3 on the shared meshes); see
:func:`encode_connectivity_any_order`.

How it codes (``docs/format.md``, "Connectivity"). The faces are visited in their input
order; encoder and decoder keep the same state (:class:`_State`): the *open* half-edges
(coded once, twin not coded yet), the vertices used so far, which of them are *active*
(on an open half-edge) and when each was last used. Per face, first a *gate* symbol:

- ``g = 0, 1, 2``: the face contains the twin ``(w, u)`` of the open half-edge
  ``(u, w)`` in slot ``g`` of the previous face (strips, fans, the two halves of a quad).
  Then its rotation (the corner holding ``w``) and its third vertex ``x`` follow.
- ``g = 3``: no such edge; its three corners follow, in order.

Each vertex (a corner, or ``x``) is one symbol, predicted from the state:

======  ===========================================================================
symbol  the vertex is ...
======  ===========================================================================
NEXT    new, and ``last_new + 1`` (vertices numbered in order of first use)
E0..E2  the i-th *edge candidate*: it closes an open half-edge with the corners before it
D0, D1  an earlier corner of the same face (degenerate faces)
P0..P2  corner j of the previous face
FAR     an active vertex: a value follows, ranked among the active vertices
WALK    an active vertex a few steps along the open boundary from a recent vertex: the
        start (an earlier corner, a corner of the previous face, the last far vertex)
        and the signed step count follow
FARX    any other vertex used before: its rank by last use follows
NEW     new, not ``last_new + 1``: its rank among the unused labels follows
======  ===========================================================================

Every symbol has a context (previous gate and class of the previous face's last symbol;
the gate; the class of the previous corner's symbol), one entropy band per context. The
FAR values of each role (corner 0, 1, 2, or ``x``) are coded the way the encoder found
cheapest for that role: by recency (move-to-front rank among the active vertices) or by
label (rank difference, among the active vertices, to a reference such as the same corner
of the previous face); the NEW values likewise (rank difference among the unused labels
to a reference). Since the state does not depend on these choices, the encoder makes them
after its pass, on measured costs, as well as which FAR vertices become WALKs.

Stream (method 1)::

    u8 method = 1, varint n_vertices, varint n_faces
    u8 FAR mode x 4, u8 NEW mode x 4           (per role; see _State.far_refs, new_refs)
    varint band size x N_BANDS                 (layout: _G ... _WSTEP below)
    entropy bands (entropy.write_bands), the non-empty ones, in layout order;
    vertex symbols stored as 0, -1, 1, -2, ... (see _SIGNED)

The decoder reads every band, then replays the faces, taking each symbol or value from
its band; a band that runs out, or one with values left at the end, is corrupt. Method 0
(format 1.0 streams) is still decoded (:func:`_read_in_order`), never written.

Encoding and decoding are one sequential pass over the faces in Python (the state is
sequential by nature, as in any connectivity coder) with sorted lists for the ranks
(C-speed bisection): ~0.6 s / 0.25 s of CPU per 10k vertices. Every count read from the
bytes is checked against the data or against fixed limits before it sizes anything;
memory follows the faces, not the vertex count.
"""

from __future__ import annotations

from bisect import bisect_left, insort
from collections.abc import Callable

import numpy as np

from ..bitstream.primitives import ByteReader, ByteWriter
from ..errors import FaceIndexError, InputError
from . import conquest, entropy

__all__ = ["N_EDGE_CANDIDATES", "connectivity_vertex_count", "decode_connectivity",
           "encode_connectivity", "encode_connectivity_any_order", "read_connectivity",
           "write_connectivity"]

METHOD_GATED = 1  #: the method written by default; values are fixed forever (0: format 1.0)
METHOD_ANY_ORDER = conquest.METHOD_ANY_ORDER  #: 2, the faces in the coder's order (opt-in)
N_EDGE_CANDIDATES = 3  #: edge candidates that get a symbol of their own
MAX_VERTICES = 1 << 28
MAX_FACES = 1 << 23  #: bounds the decoder's memory and time on garbage

# vertex symbols
NEXT, E0, D0, D1, P0, FAR, FARX, NEW, WALK = 0, 1, 4, 5, 6, 9, 10, 11, 12
N_SYMBOLS = 13
# vertex symbols are stored as 0, -1, 1, -2, ... so that the entropy coder's central range
# (-R..R, R searched from 0 up) holds the whole alphabet at R = 6
_SIGNED = [(s + 1) // 2 * (-1 if s % 2 else 1) for s in range(N_SYMBOLS)]
_UNSIGNED = {v: s for s, v in enumerate(_SIGNED)}
NO_GATE = 3
# symbol -> context class of the following corner: NEXT, edge, same/previous face, far, new
_CLASS = (0, 1, 1, 1, 2, 2, 2, 2, 2, 3, 3, 4, 3)
N_CLASSES = 5

# value bands: corner 0, 1, 2 of an ungated face, and x of a gated face
_ROLES = 4
# FAR modes: 0 = recency rank; 1.. = label rank difference to a reference (far_refs)
N_FAR_MODES = 8
N_NEW_MODES = 5
WALK_SEARCH = 16  #: the encoder looks this many boundary steps away
MAX_WALK = 64  #: longer walks are corrupt (bounds the decoder's work)

# band layout, in stream order
_G = 0  # gate symbol | previous gate, class of the previous face's last symbol (4 x 5)
_R = _G + 4 * N_CLASSES  # rotation | gate (3)
_X = _R + 3  # x symbol | gate, class of the previous face's last symbol (3 x 5)
_C0 = _X + 3 * N_CLASSES  # corner 0 symbol | previous gate, previous face's class (4 x 5)
_C1 = _C0 + 4 * N_CLASSES  # corner 1 symbol | class of corner 0's symbol (5)
_C2 = _C1 + N_CLASSES  # corner 2 symbol | class of corner 1's symbol (5)
_FAR = _C2 + N_CLASSES  # FAR values per role (4)
_FARX = _FAR + _ROLES  # FARX values (1)
_NEW = _FARX + 1  # NEW values per role (4)
_WREF = _NEW + _ROLES  # WALK start vertex per role (4)
_WSTEP = _WREF + _ROLES  # WALK signed step count per role (4)
N_BANDS = _WSTEP + _ROLES


class _State:
    """What encoder and decoder both know after some faces: one class, so they cannot drift.

    ``out[u]`` lists the ``w`` with the half-edge ``(u, w)`` open, ``inn[w]`` the ``u``,
    oldest first; ``n_open[v]`` counts the open half-edges at ``v`` (active when > 0).
    ``act_lab`` (labels) and ``act_clk`` / ``all_clk`` (last-use clocks) are sorted lists
    of the active / all used vertices; ``seen`` is the sorted list of used labels.
    """

    def __init__(self, n: int):
        self.n = n
        self.out: dict[int, list[int]] = {}
        self.inn: dict[int, list[int]] = {}
        self.n_open: dict[int, int] = {}
        self.clock: dict[int, int] = {}  # vertex -> its last-use clock
        self.at_clock: list[int] = []  # clock -> vertex
        self.act_lab: list[int] = []
        self.act_clk: list[int] = []
        self.all_clk: list[int] = []
        self.seen: list[int] = []
        self.last_new = -1
        self.last_far = 0
        self.prev = [0, 0, 0]
        self.prev_gate = NO_GATE
        self.prev_class = 0  # class of the last vertex symbol of the previous face
        self._fresh: set[int] = set()  # vertices new in the current face (no clock yet)

    # -- candidates ----------------------------------------------------------------------

    def gate_edge(self, g: int) -> tuple[int, int] | None:
        """The open half-edge ``(u, w)`` in slot ``g`` of the previous face, or None."""
        u, w = self.prev[g], self.prev[(g + 1) % 3]
        o = self.out.get(u)
        return (u, w) if o and w in o else None

    def corner_candidates(self, k: int, face: list[int]) -> list[int]:
        """Vertices that close an open half-edge with corners ``0..k-1``, best first."""
        if k == 0:
            return []
        cand = self.inn.get(face[k - 1], [])[::-1]  # (c, c_{k-1}) open: twin of (c_{k-1}, c)
        if k == 2:
            o = self.out.get(face[0], [])[::-1]  # (c_0, c) open: twin of (c, c_0)
            both = [u for u in cand if u in o]
            cand = both + [u for u in cand if u not in both] + [w for w in o if w not in cand]
        return _unique(cand)

    def x_candidates(self, u: int, w: int) -> list[int]:
        """Third-vertex candidates of a face ``(w, u, x)`` gated on the open ``(u, w)``."""
        ci = self.inn.get(u, [])[::-1]  # (x, u) open: twin of (u, x)
        co = self.out.get(w, [])[::-1]  # (w, x) open: twin of (x, w)
        both = [y for y in ci if y in co]
        cand = both + [y for y in ci if y not in both] + [y for y in co if y not in ci]
        return _unique([y for y in cand if y != u and y != w])

    # -- references ----------------------------------------------------------------------

    def far_refs(self, k: int, before: tuple[int, int] | None) -> tuple[int, ...]:
        """Reference labels of the label modes 1..7 for a vertex at corner ``k``.

        ``before``: the face's corners ``k-1`` and ``k-2`` when they are known.
        """
        p = self.prev
        c1, c2 = before if before is not None else (p[k], p[k])
        return (p[k], p[0], p[1], p[2], self.last_far, c1, c2)

    def new_refs(self, k: int, before: tuple[int, int] | None, par: int) -> tuple[int, ...]:
        """Reference labels of the NEW modes 0..4 (``par``: parallelogram or fallback)."""
        p = self.prev
        c1 = before[0] if before is not None else p[2]
        return (self.last_new + 1, c1, p[k], self.last_far, par)

    def walk_refs(self, earlier: list[int]) -> list[int]:
        """Start vertices of a WALK: the earlier corners, the previous face, the last far."""
        return earlier + self.prev + [self.last_far]

    def walk(self, a: int, d: int) -> int | None:
        """The vertex ``|d|`` steps from ``a`` along the open boundary (forward when
        ``d > 0``), each step on the most recent open half-edge; None when it ends."""
        nxt = self.out if d > 0 else self.inn
        for _ in range(abs(d)):
            lst = nxt.get(a)
            if not lst:
                return None
            a = lst[-1]
        return a

    def find_walk(self, v: int, refs: list[int]) -> tuple[int, int] | None:
        """The shortest WALK ``(ref index, steps)`` to ``v`` within WALK_SEARCH, or None."""
        reach: dict[int, int] = {}
        for sign, back in ((1, self.inn), (-1, self.out)):  # walk away from v, then verify
            x = v
            for i in range(1, WALK_SEARCH + 1):
                lst = back.get(x)
                if not lst:
                    break
                x = lst[-1]
                if x not in reach or i < abs(reach[x]):
                    reach[x] = sign * i
        best = None
        for i, a in enumerate(refs):
            d = reach.get(a)
            if d is not None and (best is None or abs(d) < abs(best[1])) \
                    and self.walk(a, d) == v:
                best = (i, d)
        return best

    # -- ranks ---------------------------------------------------------------------------

    def recency_rank(self, v: int, active: bool) -> int:
        clk = self.act_clk if active else self.all_clk
        return len(clk) - 1 - bisect_left(clk, self.clock[v])

    def by_recency(self, r: int, active: bool) -> int | None:
        clk = self.act_clk if active else self.all_clk
        if not 0 <= r < len(clk):
            return None
        return self.at_clock[clk[len(clk) - 1 - r]]

    def by_label(self, ref: int, d: int) -> int | None:
        i = bisect_left(self.act_lab, ref) + d
        return self.act_lab[i] if 0 <= i < len(self.act_lab) else None

    def unused_rank(self, x: int) -> int:
        """Number of unused labels below ``x``."""
        return x - bisect_left(self.seen, x)

    def unused_label(self, q: int) -> int | None:
        """The unused label of rank ``q``, or None."""
        s = self.seen
        if not 0 <= q < self.n - len(s):
            return None
        lo, hi = 0, len(s)
        while lo < hi:  # j = number of i with s[i] - i <= q (non-decreasing in i)
            mid = (lo + hi) // 2
            if s[mid] - mid <= q:
                lo = mid + 1
            else:
                hi = mid
        return q + lo

    # -- updates -------------------------------------------------------------------------

    def use(self, v: int) -> None:
        """Mark ``v`` used (called per corner, so later corners see it)."""
        if v not in self.clock and v not in self._fresh:
            insort(self.seen, v)
            self.last_new = v
            self._fresh.add(v)

    def begin_face(self) -> None:
        self._fresh = set()

    def is_seen(self, v: int) -> bool:
        return v in self.clock or v in self._fresh

    def gate_context(self) -> int:
        return _G + self.prev_gate * N_CLASSES + self.prev_class

    def x_context(self, g: int) -> int:
        return _X + g * N_CLASSES + self.prev_class

    def corner_context(self, k: int, sym: int) -> int:
        """Band of corner ``k``'s symbol of an ungated face (``sym``: corner k-1's)."""
        if k == 0:
            return _C0 + self.prev_gate * N_CLASSES + self.prev_class
        return (_C1 if k == 1 else _C2) + _CLASS[sym]

    def close_face(self, face: list[int], gate: int, last_symbol: int) -> None:
        """Record a coded face: open/close its half-edges, update the ranks."""
        out, inn, n_open = self.out, self.inn, self.n_open
        a, b, c = face
        distinct = face if a != b and b != c and a != c else list(dict.fromkeys(face))
        was = [n_open.get(v, 0) > 0 for v in distinct]
        for x, y in ((a, b), (b, c), (c, a)):
            if x == y:
                continue  # a zero-length edge never pairs
            oy = out.get(y)
            if oy and x in oy:  # the twin (y, x) is open: the edge is now interior
                oy.remove(x)
                inn[x].remove(y)
                n_open[x] -= 1
                n_open[y] -= 1
            else:
                if x in out:
                    out[x].append(y)
                else:
                    out[x] = [y]
                if y in inn:
                    inn[y].append(x)
                else:
                    inn[y] = [x]
                n_open[x] = n_open.get(x, 0) + 1
                n_open[y] = n_open.get(y, 0) + 1
        clock, at_clock, all_clk, act_clk = self.clock, self.at_clock, self.all_clk, self.act_clk
        for v, active_before in zip(distinct, was, strict=True):  # in corner order
            old = clock.get(v)
            now = n_open.get(v, 0) > 0
            if old is not None:
                del all_clk[bisect_left(all_clk, old)]
                if active_before:
                    del act_clk[bisect_left(act_clk, old)]
            if active_before != now:
                if now:
                    insort(self.act_lab, v)
                else:
                    del self.act_lab[bisect_left(self.act_lab, v)]
            t = len(at_clock)
            at_clock.append(v)
            clock[v] = t
            all_clk.append(t)  # the largest clock: the lists stay sorted
            if now:
                act_clk.append(t)
        self.prev = face
        self.prev_gate = gate
        self.prev_class = _CLASS[last_symbol]


def _cost_model(values) -> Callable[[int], float]:
    """Estimated bits of a value: its magnitude class's share among ``values``, plus the
    class's raw bits (the shape of :mod:`.entropy`'s escape coding)."""
    classes: dict[tuple[int, bool], int] = {}
    n = 0
    for v in values:
        c = (abs(v).bit_length(), v < 0)
        classes[c] = classes.get(c, 0) + 1
        n += 1

    def bits(v: int) -> float:
        b = abs(v).bit_length()
        return float(np.log2(max(n, 1) / classes.get((b, v < 0), 0.5))) + max(b - 1, 0)

    return bits


def _unique(seq: list[int]) -> list[int]:
    return list(dict.fromkeys(seq))[:N_EDGE_CANDIDATES]


def _check_faces(F, n_vertices: int) -> np.ndarray:
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or F.dtype.kind not in "iu":
        raise InputError(f"faces must be an (m,3) integer array, got {F.dtype} {F.shape}")
    if not 0 < n_vertices < MAX_VERTICES:
        raise InputError(f"n_vertices must be in [1, 2**28), got {n_vertices}")
    if len(F) > MAX_FACES:
        raise InputError(f"at most {MAX_FACES} faces, got {len(F)}")
    F = F.astype(np.int64)
    if F.size and (F.min() < 0 or F.max() >= n_vertices):
        raise FaceIndexError(f"face indices must be in [0, {n_vertices})")
    return F


# --------------------------------------------------------------------------- encoder


class _Encoder:
    """Turns faces into band values; FAR/NEW values are kept for every mode until the end."""

    def __init__(self, n: int):
        self.st = _State(n)
        self.bands: list[list[int]] = [[] for _ in range(N_BANDS)]
        # per role: FAR events (band, position, values per mode, walk or None)
        self.far: list[list[tuple]] = [[] for _ in range(_ROLES)]
        self.new = [[[] for _ in range(N_NEW_MODES)] for _ in range(_ROLES)]
        self.farx: list[int] = []

    def vertex(self, ctx: int, v: int, k: int, role: int, earlier: list[int],
               cand: list[int], before: tuple[int, int] | None, par: int) -> int:
        """Append the symbol of vertex ``v`` to band ``ctx`` (values to theirs); mark ``v``
        used; return the symbol. FAR symbols are placeholders until :meth:`finish`."""
        st = self.st
        if not st.is_seen(v):
            if v == st.last_new + 1:
                s = NEXT
            else:
                s = NEW
                q = st.unused_rank(v)
                for mode, ref in enumerate(st.new_refs(k, before, par)):
                    self.new[role][mode].append(q - st.unused_rank(ref))
        elif v in cand:
            s = E0 + cand.index(v)
        elif v in earlier:
            s = D0 + earlier.index(v)
        elif v in st.prev:
            s = P0 + st.prev.index(v)
        else:
            active = st.n_open.get(v, 0) > 0
            if active:
                s = FAR
                r = bisect_left(st.act_lab, v)
                vals = [st.recency_rank(v, True)]
                vals += [r - bisect_left(st.act_lab, ref) for ref in st.far_refs(k, before)]
                self.far[role].append((ctx, len(self.bands[ctx]), vals,
                                       st.find_walk(v, st.walk_refs(earlier))))
            else:
                s = FARX
                self.farx.append(st.recency_rank(v, False))
            st.last_far = v
        st.use(v)
        self.bands[ctx].append(s)
        return s

    def face(self, face: list[int]) -> None:
        st, bands = self.st, self.bands
        st.begin_face()
        g, rot = NO_GATE, 0
        for s in range(3):
            e = st.gate_edge(s)
            if e is None or e[0] == e[1]:
                continue
            u, w = e
            for r in range(3):
                if face[r] == w and face[(r + 1) % 3] == u:
                    g, rot = s, r
                    break
            if g != NO_GATE:
                break
        bands[st.gate_context()].append(g)
        if g != NO_GATE:
            u, w = st.prev[g], st.prev[(g + 1) % 3]
            bands[_R + g].append(rot)
            k = (rot + 2) % 3
            par = u + w - st.prev[(g + 2) % 3]
            par = min(max(par, 0), st.n - 1)
            st.use(w)
            st.use(u)
            sym = self.vertex(st.x_context(g), face[k], k, 3, [w, u], st.x_candidates(u, w),
                              (u, w), par)
        else:
            sym = NO_GATE
            for k in range(3):
                before = (face[k - 1], face[k - 2 if k == 2 else 0]) if k else None
                cand = st.corner_candidates(k, face)
                par = face[k - 1] if k else st.prev[2]
                sym = self.vertex(st.corner_context(k, sym), face[k], k, k, face[:k], cand,
                                  before, par)
        st.close_face(face, g, sym)

    @staticmethod
    def _split_far(events: list[tuple], cheapest) -> tuple[int, list[bool]]:
        """Choose a role's FAR mode and which of its events are coded as WALKs.

        The state does not depend on the choice, so it is made here, on estimated costs:
        an event is a WALK where its walk is estimated cheaper than its FAR value under
        the band statistics (two rounds), kept only if the total is cheaper than none.
        """
        if not events:
            return 0, []
        modes = [list(c) for c in zip(*[e[2] for e in events], strict=True)]
        off, mode = cheapest(modes)
        walked = [False] * len(events)
        if not any(e[3] is not None for e in events):
            return mode, walked
        far_vals = modes[mode]
        far_bits = _cost_model(far_vals)
        walks = [e[3] for e in events if e[3] is not None]
        ref_bits, step_bits = _cost_model(r for r, _ in walks), _cost_model(d for _, d in walks)
        p = 0.5
        for _ in range(2):  # the second round knows the share of walks (the flag's cost)
            fw, ff = -np.log2(p), -np.log2(1 - p)
            walked = [e[3] is not None and ref_bits(e[3][0]) + step_bits(e[3][1]) + fw
                      < far_bits(v) + ff for e, v in zip(events, far_vals, strict=True)]
            p = min(max(sum(walked) / len(events), 0.05), 0.95)
        if not any(walked):
            return mode, walked
        on, mode_on = cheapest([[v for v, w in zip(c, walked, strict=True) if not w]
                                for c in modes])
        walks = [e[3] for e, w in zip(events, walked, strict=True) if w]
        on += sum(entropy.code_length_bits(c) for c in zip(*walks, strict=True))
        p = len(walks) / len(events)
        on -= len(events) * (p * np.log2(p) + (1 - p) * np.log2(1 - p)) if p < 1 else 0
        if on < off:
            return mode_on, walked
        return mode, [False] * len(events)

    def finish(self, force: tuple[list[int], list[int], bool] | None = None
               ) -> tuple[list[int], list[int], list[list[int]]]:
        """Choose each value band's mode; return the modes and the bands.

        ``force = (FAR modes, NEW modes, walk wherever possible)`` replaces the choice
        (for tests: every mode must decode).
        """
        def cheapest(cands: list[list[int]]) -> tuple[float, int]:
            costs = [entropy.code_length_bits(c) if c else 0.0 for c in cands]
            best = int(np.argmin(costs))
            return costs[best], best

        far_modes, new_modes = [], []
        for role in range(_ROLES):
            cands = self.new[role]
            best = force[1][role] if force is not None else cheapest(cands)[1]
            new_modes.append(best)
            self.bands[_NEW + role] = cands[best]
            # FAR: with WALK (where a walk exists) or without; the state does not depend
            # on the choice, so it is made here, on the measured costs
            mode, walked = self._split_far(self.far[role], cheapest)
            if force is not None:
                mode = force[0][role]
                walked = [force[2] and e[3] is not None for e in self.far[role]]
            far_modes.append(mode)
            for (ctx, i, vals, walk), w in zip(self.far[role], walked, strict=True):
                if w:
                    self.bands[ctx][i] = WALK
                    self.bands[_WREF + role].append(walk[0])
                    self.bands[_WSTEP + role].append(walk[1])
                else:
                    self.bands[_FAR + role].append(vals[mode])
        self.bands[_FARX] = self.farx
        return far_modes, new_modes, self.bands


def write_connectivity(writer: ByteWriter, F, n_vertices: int, *,
                       any_order: bool = False) -> np.ndarray:
    """Append the coded face array to ``writer`` (see :func:`encode_connectivity`).

    Returns
    -------
    (m,3) int64 array
        The faces exactly as :func:`read_connectivity` will return them: ``F`` itself, or
        with ``any_order`` the same set of oriented faces in the coder's order.
    """
    if any_order:
        return conquest.write_any_order(writer, _check_faces(F, n_vertices), int(n_vertices))
    return _write(writer, F, n_vertices)


def _write(writer: ByteWriter, F, n_vertices: int, force=None) -> np.ndarray:
    """:func:`write_connectivity`; ``force``: see :meth:`_Encoder.finish` (tests)."""
    F = _check_faces(F, n_vertices)
    enc = _Encoder(int(n_vertices))
    for face in F.tolist():
        enc.face(face)
    far_modes, new_modes, bands = enc.finish(force)
    writer.u8(METHOD_GATED).varint(n_vertices).varint(len(F))
    for mode in far_modes + new_modes:
        writer.u8(mode)
    for b in bands:
        writer.varint(len(b))
    bands = [[_SIGNED[x] for x in b] if _X <= i < _FAR else b for i, b in enumerate(bands)]
    entropy.write_bands(writer, [b for b in bands if b])  # the sizes say which are empty
    return F


def encode_connectivity(F, n_vertices: int, *, any_order: bool = False) -> bytes:
    """Return the face array coded losslessly.

    Parameters
    ----------
    F : (m,3) integer array
        Faces, indices into ``0..n_vertices-1``; any order, any mesh.
    n_vertices : int
        Number of vertices (may exceed the largest index: unreferenced vertices).
    any_order : bool
        False (default): method 1, the decoder returns exactly ``F`` (same face order,
        same first corners). True: method 2, the decoder returns the same set of faces,
        each with its orientation and vertex indices, in an order the coder chooses (and
        each face possibly rotated): much smaller (see ``docs/format.md``). Use
        :func:`encode_connectivity_any_order` to get that face array without decoding.

    Returns
    -------
    bytes
        Deterministic: the same input gives the same bytes.
    """
    w = ByteWriter()
    write_connectivity(w, F, n_vertices, any_order=any_order)
    return w.getvalue()


def encode_connectivity_any_order(F, n_vertices: int) -> tuple[bytes, np.ndarray]:
    """Code the faces in the coder's own order (method 2); return the bytes and the faces
    the decoder will return.

    Parameters
    ----------
    F : (m,3) integer array
        Faces, indices into ``0..n_vertices-1``; any mesh (boundaries, several
        components, non-manifold edges and vertices, degenerate or repeated faces).
    n_vertices : int
        Number of vertices; their numbering is kept.

    Returns
    -------
    data : bytes
        Deterministic: the same input gives the same bytes.
    faces : (m,3) int64 array
        Exactly :func:`decode_connectivity` ``(data)``: the faces of ``F`` (as a multiset
        of oriented triangles, each possibly cyclically rotated, never flipped) in the
        decoder's order. Code everything that depends on the face order (key-frames,
        attributes) with this array.
    """
    w = ByteWriter()
    faces = write_connectivity(w, F, n_vertices, any_order=True)
    return w.getvalue(), faces


# --------------------------------------------------------------------------- decoder


def read_connectivity(reader: ByteReader, n_vertices: int | None = None,
                      n_faces: int | None = None) -> np.ndarray:
    """Read a face array written by :func:`write_connectivity`.

    Parameters
    ----------
    reader : ByteReader
    n_vertices, n_faces : int, optional
        The counts the caller expects (from its stream header); a different stored count
        is corrupt.

    Returns
    -------
    (m,3) int64 array

    Raises
    ------
    FormatError
        Only subclasses of it, on any defect of the bytes.
    """
    at = reader.pos
    method = reader.u8("connectivity method")
    if method not in (METHOD_GATED, METHOD_IN_ORDER, METHOD_ANY_ORDER):
        raise reader.corrupt(f"unknown connectivity method {method}", at=at)
    n = reader.varint("vertex count", max_value=MAX_VERTICES - 1)
    if n == 0 or (n_vertices is not None and n != n_vertices):
        raise reader.corrupt(f"vertex count {n}, expected {n_vertices}")
    # faces can cost ~0 bits (a soup numbered in order), so m is bounded by a limit only
    at = reader.pos
    m = reader.varint("face count", max_value=MAX_FACES)
    if n_faces is not None and m != n_faces:
        raise reader.corrupt(f"face count {m}, expected {n_faces}", at=at)
    if method == METHOD_IN_ORDER:
        return _read_in_order(reader, n, m)
    if method == METHOD_ANY_ORDER:
        return conquest.read_any_order(reader, n, m)
    at = reader.pos
    far_modes = [reader.u8("FAR mode") for _ in range(_ROLES)]
    new_modes = [reader.u8("NEW mode") for _ in range(_ROLES)]
    if max(far_modes) >= N_FAR_MODES or max(new_modes) >= N_NEW_MODES:
        raise reader.corrupt("unknown value mode", at=at)
    at = reader.pos
    counts = [reader.varint("band size", max_value=3 * MAX_FACES) for _ in range(N_BANDS)]

    def total(lo: int, hi: int) -> int:
        return sum(counts[lo:hi])

    gated = total(_R, _X)
    if (total(_G, _R) != m or total(_X, _C0) != gated or total(_C0, _C1) != m - gated
            or total(_C1, _C2) != m - gated or total(_C2, _FAR) != m - gated
            or total(_FAR, _WREF) + 2 * total(_WREF, _WSTEP) > 3 * m
            or total(_WREF, _WSTEP) != total(_WSTEP, N_BANDS)):
        raise reader.corrupt("inconsistent connectivity band sizes", at=at)
    coded = iter(entropy.read_bands(reader, [c for c in counts if c]))
    bands = [next(coded).tolist() if c else [] for c in counts]
    for i in range(_X, _FAR):  # unknown values become N_SYMBOLS: corrupt when used
        bands[i] = [_UNSIGNED.get(x, N_SYMBOLS) for x in bands[i]]
    return _decode_faces(reader, n, m, far_modes, new_modes, bands)


def _decode_faces(reader: ByteReader, n: int, m: int, far_modes: list[int],
                  new_modes: list[int], bands: list[list[int]]) -> np.ndarray:
    st = _State(n)
    pos = [0] * N_BANDS

    def bad(msg: str):
        return reader.corrupt(f"connectivity: {msg}")

    def take(b: int) -> int:
        i = pos[b]
        if i >= len(bands[b]):
            raise bad(f"band {b} exhausted")
        pos[b] = i + 1
        return bands[b][i]

    def vertex(t: int, s: int, k: int, role: int, earlier: list[int], cand: list[int],
               before: tuple[int, int] | None, par: int) -> int:
        v = None
        if s == NEXT:
            v = st.last_new + 1
            if v >= n or st.is_seen(v):
                raise bad(f"face {t}: no new vertex {v}")
        elif s < D0:
            if s - E0 < len(cand):
                v = cand[s - E0]
        elif s < P0:
            if s - D0 < len(earlier):
                v = earlier[s - D0]
        elif s < FAR:
            if t > 0:
                v = st.prev[s - P0]
        elif s == FAR:
            mode, d = far_modes[role], take(_FAR + role)
            if mode == 0:
                v = st.by_recency(d, True)
            else:
                v = st.by_label(st.far_refs(k, before)[mode - 1], d)
            st.last_far = v if v is not None else 0
        elif s == FARX:
            v = st.by_recency(take(_FARX), False)
            st.last_far = v if v is not None else 0
        elif s == WALK:
            refs, i, d = st.walk_refs(earlier), take(_WREF + role), take(_WSTEP + role)
            if 0 <= i < len(refs) and 0 < abs(d) <= MAX_WALK:
                v = st.walk(refs[i], d)
            st.last_far = v if v is not None else 0
        elif s == NEW:
            ref = st.new_refs(k, before, par)[new_modes[role]]
            v = st.unused_label(st.unused_rank(ref) + take(_NEW + role))
        else:
            raise bad(f"face {t}: unknown vertex symbol {s}")
        if v is None:
            raise bad(f"face {t}: symbol {s} names no vertex")
        st.use(v)
        return v

    F = np.empty((m, 3), dtype=np.int64)
    for t in range(m):
        st.begin_face()
        g = take(st.gate_context())
        if g != NO_GATE:
            e = st.gate_edge(g) if 0 <= g < 3 and t > 0 else None
            if e is None or e[0] == e[1]:
                raise bad(f"face {t}: gate {g} is not an open edge")
            u, w = e
            rot = take(_R + g)
            if not 0 <= rot < 3:
                raise bad(f"face {t}: rotation {rot}")
            k = (rot + 2) % 3
            par = min(max(u + w - st.prev[(g + 2) % 3], 0), n - 1)
            st.use(w)
            st.use(u)
            sym = take(st.x_context(g))
            x = vertex(t, sym, k, 3, [w, u], st.x_candidates(u, w), (u, w), par)
            face = [0, 0, 0]
            face[rot], face[(rot + 1) % 3], face[k] = w, u, x
        else:
            face = []
            sym = NO_GATE
            for k in range(3):
                before = (face[k - 1], face[k - 2 if k == 2 else 0]) if k else None
                cand = st.corner_candidates(k, face)
                par = face[k - 1] if k else st.prev[2]
                ctx = st.corner_context(k, sym)
                sym = take(ctx)
                if not 0 <= sym < N_SYMBOLS:
                    raise bad(f"face {t}: vertex symbol {sym}")
                face.append(vertex(t, sym, k, k, face[:k], cand, before, par))
        F[t] = face
        st.close_face(face, g, sym)
    if pos != [len(b) for b in bands]:
        raise bad("values left over after the last face")
    return F


def decode_connectivity(data: bytes | memoryview, n_vertices: int | None = None,
                        n_faces: int | None = None) -> np.ndarray:
    """Decode the output of :func:`encode_connectivity`; every byte must be used.

    ``n_vertices`` / ``n_faces``, when given, must equal the stored counts.

    Returns
    -------
    (m,3) int64 array
        Method 0 and 1: exactly the encoder's ``F``. Method 2 (``any_order``): the faces
        in the coder's order, as :func:`encode_connectivity_any_order` returns them.
    """
    r = ByteReader(data, section="connectivity")
    F = read_connectivity(r, n_vertices, n_faces)
    r.expect_end("connectivity")
    return F


def connectivity_vertex_count(data: bytes | memoryview) -> int:
    """Return the vertex count stored at the start of a connectivity payload."""
    r = ByteReader(data, section="connectivity")
    r.u8("connectivity method")
    return r.varint("vertex count", max_value=MAX_VERTICES - 1)


# --------------------------------------------------------------------------- format 1.0


METHOD_IN_ORDER = 0  #: the coder of format 1.0 streams: decoded, no longer written
_L_CACHE = 32
_L_CACHE_SYM, _L_EXPL_NEW, _L_EXPL_SEEN, _L_N_SYMBOLS = 4, 5, 6, 7


class _LegacyState:
    """Decoder state of method 0: open half-edges, a cache of the last 32 vertices."""

    def __init__(self):
        self.inn: dict[int, list[int]] = {}
        self.out: dict[int, list[int]] = {}
        self.seen: set[int] = set()
        self.cache: list[int] = []
        self.last_new = -1
        self.prev = [0, 0, 0]

    def candidates(self, k: int, corners: list[int]) -> list[int]:
        if k == 0:
            return []
        cand = self.inn.get(corners[k - 1], [])[::-1]
        if k == 2:
            o = self.out.get(corners[0], [])[::-1]
            both = [u for u in cand if u in o]
            cand = both + [u for u in cand if u not in both] + [w for w in o if w not in cand]
        return cand[:N_EDGE_CANDIDATES]

    def close_face(self, face: list[int]) -> None:
        inn, out = self.inn, self.out
        for s in range(3):
            u, w = face[s], face[(s + 1) % 3]
            ow = out.get(w)
            if ow and u in ow:
                ow.remove(u)
                inn[u].remove(w)
            else:
                out.setdefault(u, []).append(w)
                inn.setdefault(w, []).append(u)
        cache = self.cache
        for v in face:
            if v in cache:
                cache.remove(v)
            cache.append(v)
        del cache[:-_L_CACHE]
        self.prev = face

    def mark(self, v: int) -> None:
        if v not in self.seen:
            self.seen.add(v)
            self.last_new = v


def _read_in_order(reader: ByteReader, n: int, m: int) -> np.ndarray:
    """Faces of a method-0 payload (after its counts): corners in input order, each a
    symbol (next new / edge candidate 1-3 / cache rank / new by delta / seen by delta).
    """
    sym = np.zeros((3, m), dtype=np.int64)
    for k in range(3):
        if k == 0:
            sym[0] = entropy.read_bands(reader, [m])[0]
        else:
            ctx = [sym[k - 1] == c for c in range(_L_N_SYMBOLS)]
            for c, band in zip(ctx, entropy.read_bands(reader, [int(c.sum()) for c in ctx]),
                               strict=True):
                sym[k][c] = band
        if m and (sym[k].min() < 0 or sym[k].max() >= _L_N_SYMBOLS):
            raise reader.corrupt(f"connectivity symbol of corner {k} out of range")
    counts = [int((sym == s).sum()) for s in (_L_CACHE_SYM, _L_EXPL_NEW, _L_EXPL_SEEN)]
    ranks, new_d, seen_d = (b.tolist() for b in entropy.read_bands(reader, counts))
    st = _LegacyState()
    F = np.empty((m, 3), dtype=np.int64)
    ir = inew = iseen = 0

    def bad(msg: str):
        return reader.corrupt(f"connectivity: {msg}")

    for t, srow in enumerate(sym.T.tolist()):
        face = [0, 0, 0]
        for k in range(3):
            s = srow[k]
            if s == 0:
                v = st.last_new + 1
                if v >= n or v in st.seen:
                    raise bad(f"face {t}: no new vertex {v}")
            elif s <= N_EDGE_CANDIDATES:
                cand = st.candidates(k, face)
                if s > len(cand):
                    raise bad(f"face {t}: edge candidate {s} of {len(cand)}")
                v = cand[s - 1]
            elif s == _L_CACHE_SYM:
                r = ranks[ir]
                ir += 1
                if not 0 <= r < len(st.cache):
                    raise bad(f"face {t}: cache rank {r} of {len(st.cache)}")
                v = st.cache[len(st.cache) - 1 - r]
            elif s == _L_EXPL_NEW:
                v = st.last_new + 1 + new_d[inew]
                inew += 1
                if not 0 <= v < n or v in st.seen:
                    raise bad(f"face {t}: vertex {v} is not new")
            else:
                v = st.prev[k] + seen_d[iseen]
                iseen += 1
                if not 0 <= v < n or v not in st.seen:
                    raise bad(f"face {t}: vertex {v} was not used before")
            face[k] = v
            st.mark(v)
        F[t] = face
        st.close_face(face)
    return F
