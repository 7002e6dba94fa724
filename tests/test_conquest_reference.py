"""A second decoder of connectivity method 2, written from ``docs/format.md`` alone.

Plain lists, linear searches, no shared code with :mod:`spectramesh.coding.conquest`
beyond the entropy decoder: if it returns the library's faces on every mesh and both
focus rules, the document is exact enough to write a decoder from.
"""

from __future__ import annotations

from bisect import bisect_left, insort

import numpy as np
import pytest

from spectramesh.bitstream.primitives import ByteReader, ByteWriter
from spectramesh.coding import conquest, entropy
from spectramesh.coding.connectivity import decode_connectivity
from spectramesh.samples import synthetic
from test_connectivity_any_order import MESHES, _shuffled

N_BANDS = 35
LEFT, CLOSE, RIGHT, KIND, OFFSET, MVERT, MOCC, LAB, ESC_V, REUSE_V = (
    0, 11, 12, 21, 24, 25, 26, 27, 33, 34)
ESC, REUSE = 8, 9


class _Loop:
    def __init__(self, nodes: list[int], resume: int):
        self.nodes, self.resume, self.live = nodes, resume, True


def reference_decode(data: bytes) -> np.ndarray:
    r = ByteReader(data)
    assert r.u8() == 2
    n, m, n_comp, rule, esc_mode = r.varint(), r.varint(), r.varint(), r.u8(), r.u8()
    sizes = [r.varint() for _ in range(N_BANDS)]
    coded = iter(entropy.read_bands(r, [s for s in sizes if s]))
    bands = [list(next(coded)) if s else [] for s in sizes]
    r.expect_end()
    for b in range(LAB, LAB + 6):  # stored 0, -1, 1, -2, ... -> symbols 0, 1, 2, 3, ...
        bands[b] = [2 * v if v >= 0 else -2 * v - 1 for v in bands[b]]
    pos = [0] * N_BANDS

    def read(b):
        pos[b] += 1
        return int(bands[b][pos[b] - 1])

    label, deg = [], []  # per vertex
    node_vertex, opp = [], []  # per node
    loops: list[_Loop] = []
    stack: list[_Loop] = []
    used: list[int] = []
    st = {"last": -1, "last2": -1, "prev": ESC}
    faces: list[tuple[int, int, int]] = []

    def new_vertex(lab):
        label.append(lab)
        deg.append(0)
        if lab >= 0 and lab not in used:
            insort(used, lab)
            st["last2"], st["last"] = st["last"], lab
        return len(label) - 1

    def new_node(u, o):
        node_vertex.append(u)
        opp.append(o)
        return len(node_vertex) - 1

    def face(a, b, c):
        for u in (a, b, c):
            deg[u] += 1
        if min(label[a], label[b], label[c]) >= 0:
            faces.append((label[a], label[b], label[c]))

    def unused_rank(x):
        x = min(max(x, 0), n)
        return x - bisect_left(used, x)

    def read_label(refs):
        last, last2 = st["last"], st["last2"]
        if refs is None:
            seq, esc_refs, p = [last + 1, last - 1, last + 2, last2 + 1], \
                [last + 1] * 4 + [0], bisect_left(used, last)
        else:
            lv, lr, ll, lrr, par = refs
            seq = [last + 1, lr + 1, lr - 1, lv + 1, lv - 1, last - 1, par, ll + 1, ll - 1,
                   lrr + 1, lrr - 1, last2 + 1, last2 - 1]
            esc_refs, p = [last + 1, lr, lv, par, 0], bisect_left(used, lv)
        cand = []
        for c in seq:
            if 0 <= c < n and c not in used and c not in cand and len(cand) < 8:
                cand.append(c)
        prev = st["prev"]
        sym = read(LAB + (min(prev, 3) if prev < 8 else prev - 4))
        if sym < 8:
            lab = cand[sym]
        elif sym == ESC:
            q = unused_rank(esc_refs[esc_mode]) + read(ESC_V)
            lab = [x for x in range(n) if x not in used][q]
        else:
            lab = used[p + read(REUSE_V)]
        st["prev"] = sym
        return new_vertex(lab)

    def loop_of(node):
        return next(k for k in loops if k.live and node in k.nodes)

    def smallest_node():
        live = [i for k in loops if k.live for i in k.nodes]
        if not live:
            return None
        key = lambda i: (label[node_vertex[i]] if label[node_vertex[i]] >= 0 else n, i)
        return min(live, key=key)

    for _ in range(n_comp):
        a, b, c = read_label(None), read_label(None), read_label(None)
        face(a, b, c)
        na, nb, nc = new_node(a, c), new_node(b, a), new_node(c, b)
        cur = _Loop([na, nb, nc], na)
        loops.append(cur)
        o = na if rule == 0 else smallest_node()
        while o is not None:
            cur = loop_of(o)
            ns = cur.nodes
            L, p = len(ns), ns.index(o)
            v = node_vertex[o]
            ln, rn, rrn = ns[p - 1], ns[(p + 1) % L], ns[(p + 2) % L]
            rv = node_vertex[rn]
            dclass = lambda u: 8 if label[u] < 0 else min(deg[u], 8) - 1
            op = None
            if L >= 3:
                ctx = (9 if deg[v] == 1 else 10) if L == 3 else LEFT + dclass(v)
                if read(ctx):
                    op = ("CLOSE" if read(CLOSE) else "CL") if L == 3 else "CL"
                elif read(RIGHT + dclass(rv)):
                    op = "CR"
            if op is None:
                kctx = KIND + (1 if label[v] < 0 else 2 if label[rv] < 0 else 0)
                op = ("NEW", "NEWD", "SPLIT", "MERGE")[read(kctx)]
            moved = False
            if op in ("NEW", "NEWD"):
                if op == "NEW":
                    def of(u, default):
                        return label[u] if label[u] >= 0 else default
                    lv, lr = of(v, st["last"]), of(rv, st["last"])
                    refs = (lv, lr, of(node_vertex[ln], lv), of(node_vertex[rrn], lr),
                            min(max(lv + lr - of(opp[o], lv), 0), n - 1))
                    x = read_label(refs)
                else:
                    x = new_vertex(-1)
                face(rv, v, x)
                xn = new_node(x, v)
                opp[o] = rv
                ns.insert(p + 1, xn)
            elif op == "CL":
                face(rv, v, node_vertex[ln])
                opp[ln] = v
                ns.remove(o)
                o, moved = ln, True
            elif op == "CR":
                face(rv, v, node_vertex[rrn])
                opp[o] = rv
                ns.remove(rn)
            elif op == "CLOSE":
                face(rv, v, node_vertex[ln])
                cur.live = False
                moved = True
                o = None
                while stack:
                    k = stack.pop()
                    if k.live:
                        o = k.resume
                        break
            else:
                rot = ns[p:] + ns[:p]  # o first
                if op == "SPLIT":
                    s = read(OFFSET)
                    d = s + 2 if s >= 0 else L + s
                    y = rot[d]
                    face(rv, v, node_vertex[y])
                    y2 = new_node(node_vertex[y], opp[y])
                    cur.nodes = [o, y2] + rot[d + 1:]
                    back = _Loop(rot[1:d + 1], rn)
                    loops.append(back)
                    stack.append(back)
                else:
                    u = len(label) - 1 - read(MVERT)
                    j = read(MOCC)
                    z = sorted(i for k in loops if k.live for i in k.nodes
                               if node_vertex[i] == u)[j]
                    other = loop_of(z)
                    face(rv, v, node_vertex[z])
                    z2 = new_node(node_vertex[z], opp[z])
                    q = other.nodes.index(z)
                    rot2 = other.nodes[q:] + other.nodes[:q]  # z first
                    cur.nodes = [o, z2] + rot2[1:] + [z] + rot[1:]
                    other.live = False
                    y = z
                opp[y] = v
                opp[o] = rv
            if moved and rule == 1:
                o = smallest_node()
    assert len(faces) == m and pos == [len(b) for b in bands]
    return np.array(faces, dtype=np.int64).reshape(-1, 3)


@pytest.mark.parametrize("name", sorted(MESHES))
@pytest.mark.parametrize("rule", range(conquest.N_RULES))
def test_reference_decoder_agrees(name, rule):
    n, F = MESHES[name]
    for G in (F, _shuffled(F, n, seed=7)):
        for esc_mode in (rule, 4):
            w = ByteWriter()
            conquest.write_any_order(w, G, n, rule=rule, esc_mode=esc_mode)
            data = w.getvalue()
            np.testing.assert_array_equal(reference_decode(data), decode_connectivity(data))


def test_constants_match_the_document():
    assert (conquest.N_BANDS, conquest._LEFT, conquest._CLOSE, conquest._RIGHT, conquest._KIND,
            conquest._OFFSET, conquest._MVERT, conquest._MOCC, conquest._LAB, conquest._ESC,
            conquest._REUSE) == (N_BANDS, LEFT, CLOSE, RIGHT, KIND, OFFSET, MVERT, MOCC,
                                 LAB, ESC_V, REUSE_V)
    assert (conquest.ESC, conquest.REUSE, conquest.N_CANDIDATES) == (ESC, REUSE, 8)


def test_reference_decoder_on_a_larger_sphere():
    V, F = synthetic.bumpy_sphere(3)
    for rule in range(conquest.N_RULES):
        w = ByteWriter()
        conquest.write_any_order(w, _shuffled(F, len(V), seed=rule), len(V), rule=rule)
        data = w.getvalue()
        np.testing.assert_array_equal(reference_decode(data), decode_connectivity(data))
