"""Connectivity method 2: the set of oriented triangles, in an order the coder chooses.

The decoder gets back every face of ``F`` with its orientation (a face may come back
cyclically rotated, never flipped) and its vertex labels, but in the coder's face order.
It works on any mesh (open, closed, several components, non-manifold edges and vertices,
unreferenced vertices, repeated or degenerate faces). The caller's vertex numbering is
never changed: the stream carries, beside the connectivity, the label of every vertex.

**Why a fan conquest.** The coder grows a conquered region face by face around a focus
vertex, as valence-driven coders do (Touma & Gotsman 1998, Alliez & Desbrun 2001; the
operations are those of Gumhold & Strasser's cut-border machine). The fan of the focus is
completed before the focus moves on, so the decision "does this face close the fan" is
coded in the context of the focus's degree so far: that is the valence distribution,
learned without sending valences, at Touma-Gotsman rates (1.5 to 2.3 bits per vertex
on the shared closed meshes), and the decoder needs no valence bookkeeping that garbage
could make inconsistent. The focus may be chosen freely, so it can follow the caller's
vertex numbering (rule ``LABEL_ORDER``), which makes the labels cheap where that
numbering came from a traversal; Edgebreaker's order is fixed by the topology and has
no such context. Mesh boundaries are closed by one *dummy* vertex per boundary loop
(Touma & Gotsman), so the machine only ever sees closed surfaces.

**Any input.** The encoder first builds a *virtual mesh* (:func:`virtual_mesh`): two
half-edges ``(a, b)`` and ``(b, a)`` are glued only when they are the only two on the edge
``{a, b}`` and lie in different faces; every other edge (non-manifold, inconsistently
oriented, degenerate) is cut. The corners around a label that are connected through glued
edges form one *virtual vertex*, so a non-manifold vertex becomes several virtual vertices
with the same label, and each degenerate or repeated face an isolated triangle. Every
virtual vertex has a disk or half-disk neighbourhood; boundary loops are then closed with
dummy vertices. Vertex labels may therefore repeat (the ``REUSE`` label symbol).

**The machine** (:class:`_State`, shared by encoder and decoder). The conquered region's
boundary is a set of *loops*: cyclic lists of *nodes*, each node an occurrence of a vertex
whose out-edge (to the next node) is a half-edge of a conquered face whose twin is not
conquered yet. A vertex occurs several times when the region touches itself there. The
current loop has a *focus* node ``o`` (vertex ``v``) with neighbours ``l`` (before) and
``r`` (after); the face across the *gate* ``(v, r)`` is ``(r, v, x)``, coded as:

=========  ==============================================================================
operation  the third vertex ``x`` is ...
=========  ==============================================================================
``NEW``    a new vertex (then its label is coded); ``NEWD``: a new dummy vertex
``CL``     ``l``, and the face is glued to ``(l, v)``: the fan of ``v`` is complete
``CR``     the node after ``r``, glued to ``(r, x)``: the fan of ``r`` is complete
``CLOSE``  both: the loop was a triangle and disappears
``SPLIT``  another node of the current loop, at offset ``d`` after ``o``; the loop splits
           in two, the part after ``r`` is pushed on a stack
``MERGE``  a node of another loop of the stack (given by vertex and occurrence): the two
           loops become one (one per handle of the surface)
=========  ==============================================================================

The focus stays on ``o`` until its fan is complete (``CL``, ``CLOSE``); then the focus
rule, chosen by the encoder per stream (it tries both), moves it: ``SPIRAL`` to ``l`` (or,
after ``CLOSE``, to the most recent live loop of the stack), ``LABEL_ORDER`` to the live
node of smallest label in any loop. When no node is left the next component starts from a
seed face of three new vertices. The operation is sent as up to three binary symbols:
*glued left?* (context: the degree of ``v``), *closes the loop?*, *glued right?*
(context: the degree of ``r``), then the kind (``NEW NEWD SPLIT MERGE``).

**Labels.** Each new vertex's label is a symbol: one of up to :data:`N_CANDIDATES`
candidates computed from the state (unused labels next to the labels already around the
face: ``last + 1``, ``label(r) +- 1``, ``label(v) +- 1``, the parallelogram ...), or
``ESC`` (a fresh label, coded as a rank difference among the unused labels to a reference
chosen by the encoder per stream), or ``REUSE`` (a used label: a rank difference among
the used labels). Label symbols have the previous label symbol as context.

Encoding and decoding are one sequential pass in Python (sorted lists with C-speed
bisection for the label ranks). Every count read from the bytes is checked before it
sizes anything; the decoder's work is linear in the symbols, except the walks of splits
and the relabelling of merged loops, which always take the shorter way (``O(m log m)``).
"""

from __future__ import annotations

from bisect import bisect_left, insort
from heapq import heappop, heappush

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..bitstream.primitives import ByteReader, ByteWriter
from . import entropy

__all__ = ["N_CANDIDATES", "read_any_order", "virtual_mesh", "write_any_order"]

METHOD_ANY_ORDER = 2  #: connectivity method byte; fixed forever

# values of the kind symbol (CL, CR and CLOSE come from the glue flags)
NEW, NEWD, SPLIT, MERGE = 0, 1, 2, 3

N_DEG = 8  #: degree classes 1, 2, ..., 8+ of the glue contexts
N_CANDIDATES = 8  #: label candidates with a symbol of their own
ESC, REUSE = N_CANDIDATES, N_CANDIDATES + 1
N_LABEL_SYMBOLS = N_CANDIDATES + 2
N_ESC_MODES = 5  #: references of ESC values: last + 1, label(r), label(v), parallelogram, 0
# label symbols are stored as 0, -1, 1, -2, ... (a small central range)
_SIGNED = [(s + 1) // 2 * (-1 if s % 2 else 1) for s in range(N_LABEL_SYMBOLS)]
_UNSIGNED = {v: s for s, v in enumerate(_SIGNED)}
# context of a label symbol: class of the previous label symbol (0, 1, 2, 3+, ESC, REUSE)
_LCLASS = tuple(min(s, 3) for s in range(N_CANDIDATES)) + (4, 5)
N_LCLASSES = 6

# band layout, in stream order
_LEFT = 0  # glued left? | degree class of v (N_DEG), v dummy, loop of three (v of degree
#           one: a seed; other)
_CLOSE = _LEFT + N_DEG + 3  # closes the triangle? (1)
_RIGHT = _CLOSE + 1  # glued right? | degree class of r (N_DEG), r dummy
_KIND = _RIGHT + N_DEG + 1  # NEW NEWD SPLIT MERGE | v and r real, v dummy, r dummy (3)
_OFFSET = _KIND + 3  # SPLIT offsets (1)
_MVERT = _OFFSET + 1  # MERGE target: vertices created since it (1)
_MOCC = _MVERT + 1  # MERGE target: its occurrence among the vertex's nodes (1)
_LAB = _MOCC + 1  # label symbol | class of the previous label symbol (N_LCLASSES)
_ESC = _LAB + N_LCLASSES  # ESC values (1)
_REUSE = _ESC + 1  # REUSE values (1)
N_BANDS = _REUSE + 1

MAX_COMPONENTS = 1 << 23
#: focus rules: where the focus goes when its fan is complete; fixed forever
SPIRAL = 0  #: to the node before it (``l``): the region grows in a spiral
LABEL_ORDER = 1  #: to the live node of smallest label (dummies last), in any loop
N_RULES = 2


# --------------------------------------------------------------------------- virtual mesh


def _next(h: np.ndarray) -> np.ndarray:
    """The half-edge after ``h`` in its face (half-edge ``3f + s`` leaves corner ``s``)."""
    return h - h % 3 + (h % 3 + 1) % 3


def virtual_mesh(F, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Return the closed oriented surface the machine codes, built from any face array.

    Half-edge ``3f + s`` goes from corner ``s`` of face ``f`` to corner ``s + 1``. Two
    half-edges are glued when they are the only two on their edge, opposite, and in two
    different faces; every other edge is cut. Corners connected through glued edges
    around one label are one virtual vertex. Each boundary loop of the result gets a
    dummy vertex and one face ``(b, a, dummy)`` per boundary half-edge ``(a, b)``.

    Parameters
    ----------
    F : (m,3) int64 array
        Faces, indices in ``0..n_vertices-1``.
    n_vertices : int

    Returns
    -------
    VF : (k,3) int64 array
        Faces of virtual vertices: the ``m`` input faces (same order and corners), then
        the dummy faces.
    twin : (3k,) int64 array
        The glued half-edge of every half-edge (an involution without fixed points).
    label : (nv,) int64 array
        Label (input vertex index) of each virtual vertex; -1 for the dummies.
    m : int
        Number of input faces.
    """
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    m = len(F)
    if not m:
        return F.copy(), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), 0
    a = F.ravel()
    b = F[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * np.int64(n_vertices) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    size = np.diff(np.r_[first, len(ks)])
    two = first[size == 2]
    h1, h2 = order[two], order[two + 1]
    ok = (a[h1] == b[h2]) & (a[h1] != b[h1]) & (h1 // 3 != h2 // 3)
    h1, h2 = h1[ok], h2[ok]
    twin = np.full(3 * m, -1, dtype=np.int64)
    twin[h1] = h2
    twin[h2] = h1
    glued = np.flatnonzero(twin >= 0)
    # corner c (where half-edge c starts) is the corner after twin[c] around its label
    adj = coo_matrix((np.ones(len(glued), dtype=np.int8), (glued, _next(twin[glued]))),
                     shape=(3 * m, 3 * m))
    nv, vid = connected_components(adj, directed=False)
    label = np.empty(nv, dtype=np.int64)
    label[vid] = a
    VF = vid.reshape(m, 3)
    bnd = np.flatnonzero(twin < 0)
    k = len(bnd)
    if not k:
        return VF, twin, label, m
    # each boundary virtual vertex has one boundary out-edge and one boundary in-edge
    orig, dest = vid[bnd], vid[_next(bnd)]
    out_of = np.full(nv, -1, dtype=np.int64)
    out_of[orig] = np.arange(k)
    succ = out_of[dest]  # the boundary half-edge after each one
    n_loops, loop = connected_components(
        coo_matrix((np.ones(k, dtype=np.int8), (np.arange(k), succ)), shape=(k, k)),
        directed=False)
    dummy = nv + loop
    # dummy face j: (dest, orig, dummy); its half-edges 3(m+j) + 0: dest->orig (glued to
    # the boundary half-edge), + 1: orig->dummy, + 2: dummy->dest (glued to + 1 of succ)
    VF = np.vstack([VF, np.stack([dest, orig, dummy], axis=1)])
    tw = np.empty(3 * (m + k), dtype=np.int64)
    tw[:3 * m] = twin
    hb = 3 * (m + np.arange(k))
    tw[bnd] = hb
    tw[hb] = bnd
    tw[hb + 2] = 3 * (m + succ) + 1
    tw[3 * (m + succ) + 1] = hb + 2
    return VF, tw, np.r_[label, np.full(n_loops, -1, dtype=np.int64)], m


# --------------------------------------------------------------------------- the machine


class _State:
    """The conquest state that encoder and decoder share: one class, so they cannot drift.

    Vertices are numbered in creation order: ``deg[u]`` counts the faces made at ``u``,
    ``lab[u]`` is its label (-1: dummy), ``occ[u]`` lists its live nodes. Node ``i`` is an
    occurrence of vertex ``vtx[i]`` in loop ``lid[i]``, between ``prv[i]`` and ``nxt[i]``;
    ``opp[i]`` is the vertex opposite its out-edge in the face that made it. ``size`` and
    ``resume`` (the node to continue at) are per loop id; ``stack`` holds the loops left
    for later (dead ids are skipped). ``used`` is the sorted list of labels used so far.
    """

    def __init__(self, n_labels: int, rule: int = 0):
        self.n = n_labels
        self.rule = rule
        self.heap: list[tuple[int, int]] = []
        self.nalive: list[bool] = []
        self.deg: list[int] = []
        self.lab: list[int] = []
        self.occ: list[list[int]] = []
        self.vtx: list[int] = []
        self.nxt: list[int] = []
        self.prv: list[int] = []
        self.opp: list[int] = []
        self.lid: list[int] = []
        self.size: list[int] = []
        self.resume: list[int] = []
        self.alive: list[bool] = []
        self.stack: list[int] = []
        self.cur = -1
        self.focus = -1
        self.used: list[int] = []
        self.used_set: set[int] = set()
        self.last = -1  # the last new label
        self.last2 = -1  # the one before
        self.prev_lsym = ESC  # the previous label symbol
        self.faces: list[int] = []  # labels of the real faces made, three per face
        self.n_real = 0

    # -- vertices and nodes --------------------------------------------------------------

    def vertex(self, label: int) -> int:
        """Create a vertex (``label`` -1: a dummy); a real label is marked used."""
        if label >= 0:
            if label not in self.used_set:
                insort(self.used, label)
                self.used_set.add(label)
                self.last2, self.last = self.last, label
        self.deg.append(0)
        self.lab.append(label)
        self.occ.append([])
        return len(self.lab) - 1

    def _node(self, u: int, loop: int, opp: int) -> int:
        i = len(self.vtx)
        self.vtx.append(u)
        self.nxt.append(i)
        self.prv.append(i)
        self.opp.append(opp)
        self.lid.append(loop)
        self.occ[u].append(i)
        self.nalive.append(True)
        if self.rule:
            lab = self.lab[u]
            heappush(self.heap, (lab if lab >= 0 else self.n, i))
        return i

    def _kill(self, i: int) -> None:
        self.occ[self.vtx[i]].remove(i)
        self.nalive[i] = False

    def _next_focus(self) -> None:
        """After the focus's fan is complete: the live node of smallest label (rule 1)."""
        heap, nalive = self.heap, self.nalive
        while heap:
            i = heappop(heap)[1]
            if nalive[i]:
                self.cur, self.focus = self.lid[i], i
                return
        self.cur = self.focus = -1

    def _link(self, i: int, j: int) -> None:
        self.nxt[i] = j
        self.prv[j] = i

    def _face(self, a: int, b: int, c: int) -> None:
        deg, lab = self.deg, self.lab
        deg[a] += 1
        deg[b] += 1
        deg[c] += 1
        la, lb, lc = lab[a], lab[b], lab[c]
        if la >= 0 and lb >= 0 and lc >= 0:
            self.faces += (la, lb, lc)
            self.n_real += 1

    def _new_loop(self, resume: int) -> int:
        self.size.append(0)
        self.resume.append(resume)
        self.alive.append(True)
        return len(self.size) - 1

    def _pop(self) -> None:
        """Continue with the most recent live loop of the stack, or end the component."""
        while self.stack:
            k = self.stack.pop()
            if self.alive[k]:
                self.cur, self.focus = k, self.resume[k]
                return
        self.cur = self.focus = -1

    # -- contexts ------------------------------------------------------------------------

    def _deg_class(self, u: int) -> int:
        return N_DEG if self.lab[u] < 0 else min(self.deg[u], N_DEG) - 1

    def left_context(self) -> int:
        if self.size[self.cur] == 3:
            return _LEFT + N_DEG + (1 if self.deg[self.vtx[self.focus]] == 1 else 2)
        return _LEFT + self._deg_class(self.vtx[self.focus])

    def right_context(self) -> int:
        return _RIGHT + self._deg_class(self.vtx[self.nxt[self.focus]])

    def kind_context(self) -> int:
        o = self.focus
        if self.lab[self.vtx[o]] < 0:
            return _KIND + 1
        return _KIND + (2 if self.lab[self.vtx[self.nxt[o]]] < 0 else 0)

    # -- operations (each makes one face) ------------------------------------------------

    def seed(self, a: int, b: int, c: int) -> tuple[int, int, int]:
        """Start a component with the face ``(a, b, c)`` of three new vertices."""
        k = self._new_loop(-1)
        na, nb, nc = self._node(a, k, c), self._node(b, k, a), self._node(c, k, b)
        self._link(na, nb)
        self._link(nb, nc)
        self._link(nc, na)
        self.size[k] = 3
        self.resume[k] = na
        self.cur, self.focus = k, na
        if self.rule:
            self._next_focus()
        self._face(a, b, c)
        return na, nb, nc

    def op_new(self, x: int) -> int:
        """Face ``(r, v, x)``, ``x`` a new vertex; return its node."""
        o = self.focus
        r = self.nxt[o]
        v, vr = self.vtx[o], self.vtx[r]
        ox = self._node(x, self.cur, v)
        self._link(ox, r)
        self._link(o, ox)
        self.opp[o] = vr
        self.size[self.cur] += 1
        self._face(vr, v, x)
        return ox

    def op_cl(self) -> int:
        """Face ``(r, v, l)`` glued to ``(l, v)``: the fan of ``v`` is complete. Return ``l``."""
        o = self.focus
        l, r = self.prv[o], self.nxt[o]
        v = self.vtx[o]
        self._face(self.vtx[r], v, self.vtx[l])
        self._link(l, r)
        self.opp[l] = v
        self._kill(o)
        self.size[self.cur] -= 1
        if self.rule:
            self._next_focus()
        else:
            self.focus = l
        return l

    def op_cr(self) -> int:
        """Face ``(r, v, rr)`` glued to ``(r, rr)``: the fan of ``r`` is complete. Return the
        removed node ``r``."""
        o = self.focus
        r = self.nxt[o]
        rr = self.nxt[r]
        self._face(self.vtx[r], self.vtx[o], self.vtx[rr])
        self._link(o, rr)
        self.opp[o] = self.vtx[r]
        self._kill(r)
        self.size[self.cur] -= 1
        return r

    def op_close(self) -> None:
        """Face ``(r, v, l)`` glued on all three sides: the loop of three disappears."""
        o = self.focus
        l, r = self.prv[o], self.nxt[o]
        self._face(self.vtx[r], self.vtx[o], self.vtx[l])
        for i in (o, l, r):
            self._kill(i)
        self.alive[self.cur] = False
        if self.rule:
            self._next_focus()
        else:
            self._pop()

    def node_at(self, d: int) -> int:
        """The node ``d`` steps after the focus (``0 <= d < size``), the shorter way."""
        L = self.size[self.cur]
        i = self.focus
        if d <= L - d:
            nxt = self.nxt
            for _ in range(d):
                i = nxt[i]
        else:
            prv = self.prv
            for _ in range(L - d):
                i = prv[i]
        return i

    def op_split(self, d: int) -> tuple[int, int]:
        """Face ``(r, v, y)``, ``y`` the node ``d`` steps after the focus (``2 <= d < L``).

        The loop becomes ``o, y', (after y) ... l`` (current) and ``r ... y`` (pushed).
        Returns ``(y, y')``: ``y`` keeps its in-edge and gets the out-edge ``(y, r)``, the
        new node ``y'`` takes over the old out-edge of ``y``.
        """
        o = self.focus
        L, k = self.size[self.cur], self.cur
        r = self.nxt[o]
        y = self.node_at(d)
        v, vy, vr = self.vtx[o], self.vtx[y], self.vtx[r]
        new = self._new_loop(r)
        lid = self.lid
        if d <= L - d:  # relabel the part walked over: r ... y becomes the new loop
            i = r
            for _ in range(d):
                lid[i] = new
                i = self.nxt[i]
            front, back = k, new
        else:  # relabel o, (after y) ... l: the current loop gets the new id
            i = self.nxt[y]
            while i != o:
                lid[i] = new
                i = self.nxt[i]
            lid[o] = new
            front, back = new, k
            self.resume[k] = r
        y2 = self._node(vy, front, self.opp[y])
        self._link(y2, self.nxt[y])
        self._link(o, y2)
        self._link(y, r)
        self.opp[o] = vr
        self.opp[y] = v
        self.size[front] = L - d + 1
        self.size[back] = d
        if not self.rule:  # LABEL_ORDER finds its loops through the nodes
            self.stack.append(back)
        self.cur = front
        self._face(vr, v, vy)
        return y, y2

    def op_merge(self, z: int) -> tuple[int, int]:
        """Face ``(r, v, z)``, ``z`` a node of another live loop: the loops become one,
        ``o, z', (after z) ... z, r ... l``. Returns ``(z, z')`` as :meth:`op_split`."""
        o = self.focus
        k, k2 = self.cur, self.lid[z]
        r = self.nxt[o]
        v, vz, vr = self.vtx[o], self.vtx[z], self.vtx[r]
        keep, drop, start = (k, k2, z) if self.size[k] >= self.size[k2] else (k2, k, o)
        i = start
        lid = self.lid
        while True:  # relabel the smaller loop
            lid[i] = keep
            i = self.nxt[i]
            if i == start:
                break
        z2 = self._node(vz, keep, self.opp[z])
        self._link(z2, self.nxt[z])
        self._link(o, z2)
        self._link(z, r)
        self.opp[o] = vr
        self.opp[z] = v
        self.size[keep] = self.size[k] + self.size[k2] + 1
        self.alive[drop] = False
        self.cur = keep
        self._face(vr, v, vz)
        return z, z2

    # -- labels --------------------------------------------------------------------------

    def label_refs(self) -> tuple[int, int, int, int, int]:
        """Labels around the gate for predicting a new vertex: ``(v, r, l, rr, par)``
        (a dummy's is replaced by the last new label; ``par`` is the parallelogram
        ``v + r - opp``, clipped to the labels)."""
        o = self.focus
        lab, vtx, last = self.lab, self.vtx, self.last
        r = self.nxt[o]

        def of(u: int, default: int) -> int:
            x = lab[u]
            return x if x >= 0 else default

        lv = of(vtx[o], last)
        lr = of(vtx[r], last)
        par = min(max(lv + lr - of(self.opp[o], lv), 0), self.n - 1)
        return lv, lr, of(vtx[self.prv[o]], lv), of(vtx[self.nxt[r]], lr), par

    def candidates(self, refs: tuple[int, int, int, int, int] | None) -> list[int]:
        """Up to N_CANDIDATES unused labels, most likely first."""
        last, last2 = self.last, self.last2
        if refs is None:  # a seed vertex
            seq = (last + 1, last - 1, last + 2, last2 + 1)
        else:
            lv, lr, ll, lrr, par = refs
            seq = (last + 1, lr + 1, lr - 1, lv + 1, lv - 1, last - 1, par, ll + 1, ll - 1,
                   lrr + 1, lrr - 1, last2 + 1, last2 - 1)
        out: list[int] = []
        used, n = self.used_set, self.n
        for c in seq:
            if 0 <= c < n and c not in used and c not in out:
                out.append(c)
                if len(out) == N_CANDIDATES:
                    break
        return out

    def esc_refs(self, refs: tuple[int, int, int, int, int] | None) -> tuple[int, ...]:
        """References of the ESC modes: last + 1, label(r), label(v), parallelogram, and 0
        (the rank itself: for labels with no local order)."""
        if refs is None:
            return (self.last + 1,) * (N_ESC_MODES - 1) + (0,)
        lv, lr, _, _, par = refs
        return self.last + 1, lr, lv, par, 0

    def unused_rank(self, x: int) -> int:
        """Number of unused labels below ``x`` (``x`` clipped to ``0..n``)."""
        x = min(max(x, 0), self.n)
        return x - bisect_left(self.used, x)

    def unused_label(self, q: int) -> int | None:
        """The unused label of rank ``q``, or None."""
        s = self.used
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

    def reuse_ref(self, refs: tuple[int, int, int, int, int] | None) -> int:
        """Index in ``used`` that REUSE values are relative to (``label(v)``'s place)."""
        return bisect_left(self.used, self.last if refs is None else refs[0])

    def label_context(self) -> int:
        return _LAB + _LCLASS[self.prev_lsym]


# --------------------------------------------------------------------------- encoder


class _Encoder:
    """Drives the machine over the virtual mesh and collects the band values."""

    def __init__(self, mesh: tuple, n: int, rule: int):
        self.VF, self.twin, self.vlabel, self.m = mesh
        self.rule = rule
        self.st = _State(n, rule)
        self.bands: list[list[int]] = [[] for _ in range(N_BANDS)]
        self.esc: list[list[int]] = [[] for _ in range(N_ESC_MODES)]
        self.tid = [-1] * len(self.vlabel)  # virtual vertex -> machine vertex
        self.he: list[int] = []  # machine node -> half-edge of its out-edge
        self.n_components = 0

    def _create(self, x: int, refs) -> int:
        """Create the machine vertex of virtual vertex ``x``, coding its label."""
        st, lab = self.st, int(self.vlabel[x])
        if lab >= 0:
            cand = st.candidates(refs)
            if lab in st.used_set:
                sym = REUSE
                self.bands[_REUSE].append(bisect_left(st.used, lab) - st.reuse_ref(refs))
            elif lab in cand:
                sym = cand.index(lab)
            else:
                sym = ESC
                q = st.unused_rank(lab)
                for mode, ref in enumerate(st.esc_refs(refs)):
                    self.esc[mode].append(q - st.unused_rank(ref))
            self.bands[st.label_context()].append(sym)
            st.prev_lsym = sym
        u = st.vertex(lab)
        self.tid[x] = u
        return u

    def _node_he(self, node: int, h: int) -> None:
        he = self.he
        if node >= len(he):
            he.extend([-1] * (node + 1 - len(he)))
        he[node] = h

    def _occurrence(self, x: int, g: int) -> int:
        """The node of machine vertex ``x`` whose gap (unconquered faces between its in-
        and out-edge) holds face ``g``."""
        st, twin, he = self.st, self.twin, self.he
        nodes = st.occ[x]
        if len(nodes) == 1:
            return nodes[0]
        for i in nodes:
            end = he[st.prv[i]]
            h = twin[he[i]]
            while True:  # around the vertex, from the face after the out-edge
                if h // 3 == g:
                    return i
                h2 = h - h % 3 + (h % 3 + 1) % 3
                if twin[h2] == end:
                    break
                h = twin[h2]
        raise RuntimeError("internal error: a face in no gap")  # a closed surface has none

    def _offset(self, i: int) -> int:
        """Steps from the focus to node ``i`` along the current loop."""
        st = self.st
        a = b = st.focus
        d = 0
        L = st.size[st.cur]
        while True:
            d += 1
            a, b = st.nxt[a], st.prv[b]
            if a == i:
                return d
            if b == i:
                return L - d

    def run(self) -> None:
        VF, twin, st, bands = self.VF, self.twin.tolist(), self.st, self.bands
        self.twin = twin
        VFl = VF.tolist()
        m, tid = self.m, self.tid
        done = bytearray(len(VF))
        # seeds: the real face with the smallest label left, from its smallest corner
        lab0 = self.vlabel[VF[:m]]
        seeds = np.lexsort((np.arange(m), lab0.min(axis=1))).tolist()
        corner0 = lab0.argmin(axis=1).tolist()
        for f in seeds:
            if done[f]:
                continue
            self.n_components += 1
            s0 = corner0[f]
            hs = [3 * f + (s0 + j) % 3 for j in range(3)]
            us = [self._create(VFl[f][(s0 + j) % 3], None) for j in range(3)]
            for node, h in zip(st.seed(*us), hs, strict=True):
                self._node_he(node, h)
            done[f] = 1
            while st.cur >= 0:
                o = st.focus
                t = twin[self.he[o]]
                g, s = divmod(t, 3)
                done[g] = 1
                h_vx = 3 * g + (s + 1) % 3
                h_xr = 3 * g + (s + 2) % 3
                x = VFl[g][(s + 2) % 3]
                L = st.size[st.cur]
                r = st.nxt[o]
                glue_l = L >= 3 and twin[h_vx] == self.he[st.prv[o]]
                glue_r = L >= 3 and twin[h_xr] == self.he[r]
                if L >= 3:
                    bands[st.left_context()].append(int(glue_l))
                    if glue_l and L == 3:
                        bands[_CLOSE].append(int(glue_r))
                if glue_l and glue_r and L == 3:
                    st.op_close()
                    continue
                if glue_l:
                    self._node_he(st.op_cl(), h_xr)
                    continue
                if L >= 3:
                    bands[st.right_context()].append(int(glue_r))
                if glue_r:
                    st.op_cr()
                    self._node_he(o, h_vx)
                    continue
                kctx = st.kind_context()
                if tid[x] < 0:
                    dummy = self.vlabel[x] < 0
                    bands[kctx].append(NEWD if dummy else NEW)
                    u = self._create(x, None if dummy else st.label_refs())
                    self._node_he(st.op_new(u), h_xr)
                    self._node_he(o, h_vx)
                    continue
                i = self._occurrence(tid[x], g)
                he_i = self.he[i]
                if st.lid[i] == st.cur:
                    bands[kctx].append(SPLIT)
                    d = self._offset(i)
                    bands[_OFFSET].append(d - 2 if d - 2 <= L - 1 - d else d - L)
                    y, y2 = st.op_split(d)
                else:
                    bands[kctx].append(MERGE)
                    u = tid[x]
                    bands[_MVERT].append(len(st.lab) - 1 - u)
                    bands[_MOCC].append(st.occ[u].index(i))
                    y, y2 = st.op_merge(i)
                self._node_he(y2, he_i)
                self._node_he(y, h_xr)
                self._node_he(o, h_vx)
        if st.n_real != m:
            raise RuntimeError("internal error: the conquest missed faces")

    def finish(self, esc_mode: int | None = None) -> tuple[int, list[list[int]]]:
        """Choose the ESC reference (the cheapest, or ``esc_mode``); return it and the
        bands."""
        if esc_mode is None:
            costs = [entropy.code_length_bits(e) if e else 0.0 for e in self.esc]
            esc_mode = int(np.argmin(costs))
        self.bands[_ESC] = self.esc[esc_mode]
        return esc_mode, self.bands


def write_any_order(writer: ByteWriter, F: np.ndarray, n_vertices: int, *,
                    rule: int | None = None, esc_mode: int | None = None) -> np.ndarray:
    """Append method 2's payload for faces ``F`` (checked by the caller) to ``writer``.

    Both focus rules are tried and the shorter stream is kept (``rule`` and ``esc_mode``
    force a choice: for tests, every choice must decode).

    Returns
    -------
    (m,3) int64 array
        The faces exactly as :func:`read_any_order` will return them.
    """
    mesh = virtual_mesh(F, n_vertices)
    best = None
    for r in range(N_RULES) if rule is None else (rule,):
        enc = _Encoder(mesh, n_vertices, r)
        enc.run()
        mode, bands = enc.finish(esc_mode)
        body = ByteWriter()
        body.varint(enc.n_components).u8(r).u8(mode)
        for b in bands:
            body.varint(len(b))
        bands = [[_SIGNED[x] for x in b] if _LAB <= i < _ESC else b
                 for i, b in enumerate(bands)]
        entropy.write_bands(body, [b for b in bands if b])  # the sizes say which are empty
        data = body.getvalue()
        if best is None or len(data) < len(best[0]):
            best = data, enc.st.faces
    writer.u8(METHOD_ANY_ORDER).varint(n_vertices).varint(len(F)).raw(best[0])
    return np.asarray(best[1], dtype=np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- decoder


def read_any_order(reader: ByteReader, n: int, m: int) -> np.ndarray:
    """Faces of a method-2 payload, read after its method byte and counts.

    Raises
    ------
    FormatError
        Only subclasses of it, on any defect of the bytes.
    """
    at = reader.pos
    n_comp = reader.varint("component count", max_value=MAX_COMPONENTS)
    if n_comp > m or (m and not n_comp):
        raise reader.corrupt(f"{n_comp} components for {m} faces", at=at)
    at = reader.pos
    rule = reader.u8("focus rule")
    if rule >= N_RULES:
        raise reader.corrupt(f"unknown focus rule {rule}", at=at)
    at = reader.pos
    esc_mode = reader.u8("ESC mode")
    if esc_mode >= N_ESC_MODES:
        raise reader.corrupt(f"unknown ESC mode {esc_mode}", at=at)
    at = reader.pos
    # at most 4m faces (with the boundary faces), each at most 5 symbols and values; a seed
    # at most 6
    limit = min(20 * m + 6 * n_comp, entropy.MAX_COUNT)
    counts = [reader.varint("band size", max_value=limit) for _ in range(N_BANDS)]
    if sum(counts) > limit:
        raise reader.corrupt("connectivity band sizes exceed the face count", at=at)
    coded = iter(entropy.read_bands(reader, [c for c in counts if c]))
    bands = [next(coded).tolist() if c else [] for c in counts]
    for i in range(_LAB, _ESC):  # unknown values become N_LABEL_SYMBOLS: corrupt when used
        bands[i] = [_UNSIGNED.get(x, N_LABEL_SYMBOLS) for x in bands[i]]
    return _decode(reader, n, m, n_comp, rule, esc_mode, bands)


def _decode(reader: ByteReader, n: int, m: int, n_comp: int, rule: int, esc_mode: int,
            bands: list[list[int]]) -> np.ndarray:
    st = _State(n, rule)
    pos = [0] * N_BANDS

    def bad(msg: str):
        return reader.corrupt(f"connectivity: {msg}")

    def take(b: int) -> int:
        i = pos[b]
        if i >= len(bands[b]):
            raise bad(f"band {b} exhausted")
        pos[b] = i + 1
        return bands[b][i]

    def flag(b: int) -> bool:
        x = take(b)
        if x not in (0, 1):
            raise bad(f"flag {x} in band {b}")
        return x == 1

    def label(refs) -> int:
        sym = take(st.label_context())
        if sym < N_CANDIDATES:
            cand = st.candidates(refs)
            if sym >= len(cand):
                raise bad(f"label candidate {sym} of {len(cand)}")
            lab = cand[sym]
        elif sym == ESC:
            ref = st.esc_refs(refs)[esc_mode]
            lab = st.unused_label(st.unused_rank(ref) + take(_ESC))
            if lab is None:
                raise bad("ESC label out of range")
        elif sym == REUSE:
            j = st.reuse_ref(refs) + take(_REUSE)
            if not 0 <= j < len(st.used):
                raise bad("REUSE label out of range")
            lab = st.used[j]
        else:
            raise bad(f"label symbol {sym}")
        st.prev_lsym = sym
        return st.vertex(lab)

    for _ in range(n_comp):
        st.seed(label(None), label(None), label(None))
        while st.cur >= 0:
            if st.n_real > m:
                raise bad("more faces than declared")
            L = st.size[st.cur]
            if L >= 3:
                if flag(st.left_context()):
                    if L == 3 and flag(_CLOSE):
                        st.op_close()
                    else:
                        st.op_cl()
                    continue
                if flag(st.right_context()):
                    st.op_cr()
                    continue
            kind = take(st.kind_context())
            if kind == NEW:
                st.op_new(label(st.label_refs()))
            elif kind == NEWD:
                st.op_new(st.vertex(-1))
            elif kind == SPLIT:
                if L < 3:
                    raise bad("split of a loop of two")
                v = take(_OFFSET)
                d = v + 2 if v >= 0 else L + v
                if not 2 <= d < L:
                    raise bad(f"split offset {v} in a loop of {L}")
                st.op_split(d)
            elif kind == MERGE:
                u = len(st.lab) - 1 - take(_MVERT)
                j = take(_MOCC)
                if not 0 <= u < len(st.lab) or not 0 <= j < len(st.occ[u]):
                    raise bad("merge target out of range")
                z = st.occ[u][j]
                if st.lid[z] == st.cur:
                    raise bad("merge within one loop")
                st.op_merge(z)
            else:
                raise bad(f"unknown operation {kind}")
    if st.n_real != m:
        raise bad(f"{st.n_real} faces decoded, {m} declared")
    if pos != [len(b) for b in bands]:
        raise bad("values left over after the last face")
    return np.asarray(st.faces, dtype=np.int64).reshape(-1, 3)
