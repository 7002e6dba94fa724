"""The published points of Chen et al., Tables 2 and 3, for the sequences we also have.

Typed in from the paper (``paper/chen-et-al-animated-mesh-compression.txt``); the rows
that appear in both tables (Horse 2 clusters / 800 bases, Samba 6 / 600) are listed once.
Caveats, which the plots and the report repeat:

* the paper's bpvf leaves the connectivity out;
* its Samba has 250 frames (ours: 175, the first part of the same capture);
* its LR error uses an epsilon-ball neighbourhood of unstated radius on its copy of the
  mesh, so LR values are not comparable with ours in absolute terms.
"""

from __future__ import annotations

#: the paper's sequence name for each of ours
PAPER_SEQUENCE = {"horse_gallop": "Horse", "samba": "Samba"}

#: (clusters, bases, bpvf, KG %, LR, table)
_ROWS = {
    "horse_gallop": [
        (1, 800, 0.96, 0.84, 1.63, "2"),
        (2, 800, 1.32, 0.68, 1.40, "2, 3"),
        (4, 800, 2.20, 0.46, 1.17, "2"),
        (2, 600, 1.25, 1.04, 1.46, "3"),
        (2, 1000, 1.54, 0.63, 1.31, "3"),
    ],
    "samba": [
        (4, 600, 0.90, 0.61, 0.48, "2"),
        (6, 600, 1.00, 0.68, 0.32, "2, 3"),
        (10, 600, 1.35, 0.65, 0.21, "2"),
        (6, 400, 0.90, 0.97, 0.37, "3"),
        (6, 800, 1.14, 0.70, 0.26, "3"),
    ],
}

NOTE = ("Chen et al. Tables 2-3: bpvf without connectivity; Samba with 250 frames; "
        "LR with an epsilon-ball of unstated radius (not comparable in absolute value)")


def paper_points(sequence: str) -> list[dict]:
    """Return the paper's points for one of our sequence names (empty when it has none).

    Each point: ``clusters``, ``bases``, ``bpvf``, ``kg`` (percent), ``lr``, ``table``.
    """
    key = sequence_key(sequence)
    return [dict(clusters=c, bases=b, bpvf=r, kg=k, lr=lr, table=t)
            for c, b, r, k, lr, t in _ROWS.get(key, [])]


def sequence_key(sequence: str) -> str | None:
    """Return the key of :data:`PAPER_SEQUENCE` that ``sequence`` names, if any.

    ``horse_gallop``, ``horse-gallop`` and ``horse_gallop_small`` all name the horse;
    a sequence matches when its name starts with one of the keys.
    """
    s = sequence.lower().replace("-", "_")
    for key in PAPER_SEQUENCE:
        if s == key or s.startswith(key + "_"):
            return key
    return None
