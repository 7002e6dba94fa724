"""The baselines: round trips on small meshes made in code, exact faces and vertex order,
bounded error that shrinks with finer settings, deterministic bytes, defective streams."""

from __future__ import annotations

import numpy as np
import pytest

from spectramesh import Animation, metrics
from spectramesh.baselines import CODECS, Codec, get_codec
from spectramesh.errors import FormatError, InputError, UsageError
from spectramesh.samples import synthetic

#: (coarse, fine) settings of each codec for the round-trip tests
SETTINGS = {
    "spectramesh": ({"clusters": 1, "bases": 12, "coef_step": 4e-4},
                    {"clusters": 1, "bases": 40, "coef_step": 2e-5}),
    "draco": ({"bits": 7}, {"bits": 12}),
    "meshopt": ({"bits": 7}, {"bits": 12}),
    "shape_pca": ({"components": 2}, {"components": 8}),
    "coddyac": ({"components": 2}, {"components": 12}),
    "dynapack": ({"bits": 7}, {"bits": 12}),
}
#: codecs that quantise positions uniformly: bits -> per-coordinate error bound
QUANTISERS = ("draco", "meshopt", "dynapack")


@pytest.fixture(scope="module")
def anim() -> Animation:
    """A bumpy sphere bending, with vertex and face order shuffled (nothing is in order)."""
    V, F = synthetic.bumpy_sphere(2, seed=3)
    a = synthetic.bend_animation(V, F, frames=10, amount=0.8, seed=1)
    rng = np.random.default_rng(7)
    perm = rng.permutation(a.n_vertices)  # new index -> old vertex
    inv = np.empty_like(perm)
    inv[perm] = np.arange(perm.size)
    faces = inv[a.faces][rng.permutation(a.n_faces)]
    faces = np.roll(faces, 1, axis=1)
    return Animation(a.vertices[:, perm], faces, fps=24.0, name="shuffled")


@pytest.fixture(scope="module")
def coded(anim):
    """Every codec's coarse and fine stream and decoded animation, computed once."""
    out = {}
    for name, (coarse, fine) in SETTINGS.items():
        c = get_codec(name)
        out[name] = []
        for p in (coarse, fine):
            data = c.encode(anim, **p)
            out[name].append((p, data, c.decode(data)))
    return out


def test_registry_has_the_own_codecs_and_five_baselines():
    assert list(CODECS) == ["spectramesh", "spectramesh_auto", "draco", "meshopt",
                            "shape_pca", "coddyac", "dynapack"]
    for name, cls in CODECS.items():
        c = get_codec(name)
        assert isinstance(c, Codec) and c.name == name
        assert cls.label and (name == "spectramesh" or cls.leaves_out)
    with pytest.raises(UsageError):
        get_codec("zip")


@pytest.mark.parametrize("name", list(SETTINGS))
def test_round_trip_exact_faces_and_order(anim, coded, name):
    for _, _, dec in coded[name]:
        assert dec.vertices.shape == anim.vertices.shape
        assert dec.faces.dtype == np.int64
        assert np.array_equal(dec.faces, anim.faces)
    # the caller's vertex order: at the fine setting every vertex is far closer to its own
    # original position than to any other vertex
    dec = coded[name][1][2]
    d = np.linalg.norm(dec.vertices - anim.vertices, axis=2).max(axis=0)
    X0 = anim.vertices[0]
    gap = np.sort(np.linalg.norm(X0[:, None] - X0[None], axis=2), axis=1)[:, 1]
    assert np.all(d < 0.5 * gap)


@pytest.mark.parametrize("name", list(SETTINGS))
def test_error_decreases_with_finer_settings(anim, coded, name):
    (_, d0, a0), (_, d1, a1) = coded[name]
    kg0, kg1 = metrics.kg_error(anim, a0), metrics.kg_error(anim, a1)
    assert kg1 < kg0
    assert kg1 < 0.5  # percent: the fine setting is a faithful reconstruction
    assert len(d1) > len(d0)


@pytest.mark.parametrize("name", QUANTISERS)
def test_quantisers_error_bound(anim, coded, name):
    X = anim.vertices
    for p, _, dec in coded[name]:
        err = np.abs(dec.vertices - X)
        levels = (1 << p["bits"]) - 1
        if name == "draco":  # each frame on its own box, positions back as float32
            ext = (X.max(axis=1) - X.min(axis=1)).max(axis=1)
            bound = (0.5 * ext / levels * (1 + 1e-5) + 1e-6 * ext)[:, None, None]
        else:  # one cube around the whole animation
            P = X.reshape(-1, 3)
            bound = 0.5 * (P.max(0) - P.min(0)).max() / levels * (1 + 1e-9)
        assert np.all(err <= bound)


@pytest.mark.parametrize("name", list(SETTINGS))
def test_deterministic_bytes(anim, coded, name):
    p, data, _ = coded[name][0]
    assert get_codec(name).encode(anim, **p) == data


@pytest.mark.parametrize("name", [n for n in SETTINGS if n != "spectramesh"])
def test_connectivity_counted_inside_the_stream(coded, name):
    _, data, _ = coded[name][0]
    n = get_codec(name).connectivity_bytes(data)
    assert 0 < n < len(data)


@pytest.mark.parametrize("name", [n for n in SETTINGS if n != "spectramesh"])
def test_defective_streams_raise_format_errors(coded, name):
    _, data, _ = coded[name][0]
    c = get_codec(name)
    for cut in (0, 3, 8, len(data) // 2, len(data) - 1):
        with pytest.raises(FormatError):
            c.decode(data[:cut])
    with pytest.raises(FormatError):
        c.decode(data + b"\x00")
    other = "dynapack" if name != "dynapack" else "draco"
    with pytest.raises(FormatError):
        get_codec(other).decode(data)


def test_unreferenced_vertex_and_several_components():
    """Two spheres, one vertex no face uses: every baseline keeps it, at its place."""
    V1, F1 = synthetic.icosphere(1)
    V = np.vstack([V1, V1 + [3.0, 0, 0], [[1.5, 2.0, 0.0]]])
    F = np.vstack([F1, F1 + len(V1)])
    a = synthetic.bend_animation(V, F, frames=6)
    for name in ("draco", "meshopt", "shape_pca", "coddyac", "dynapack"):
        c = get_codec(name)
        p = SETTINGS[name][1]
        dec = c.decode(c.encode(a, **p))
        assert np.array_equal(dec.faces, a.faces)
        lone = np.abs(dec.vertices[:, -1] - a.vertices[:, -1]).max()
        assert lone < 1e-2 * metrics.bbox_diagonal(a), name


def test_draco_restores_order_with_duplicate_positions():
    """Seam duplicates (same position, different index) decode to the right index."""
    V, F = synthetic.icosphere(1)
    n = len(V)
    dup = np.array([0, 5, 9])
    V2 = np.vstack([V, V[dup]])
    # faces around the duplicated vertices use the copies in half of their faces
    F2 = F.copy()
    for i, v in enumerate(dup):
        rows = np.flatnonzero((F2 == v).any(axis=1))[::2]
        F2[rows] = np.where(F2[rows] == v, n + i, F2[rows])
    a = synthetic.bend_animation(V2, F2, frames=5)
    c = get_codec("draco")
    dec = c.decode(c.encode(a, bits=12))
    assert np.array_equal(dec.faces, a.faces)
    assert np.abs(dec.vertices - a.vertices).max() < 1e-3 * metrics.bbox_diagonal(a)


def test_sweeps_fit_the_sequence(anim):
    for name in CODECS:
        c = get_codec(name)
        quick = c.sweep(True, anim)
        full = c.sweep(False, anim)
        assert 1 <= len(quick) <= 3 and len(full) >= len(quick)
        for p in full:
            assert isinstance(p, dict) and p
    assert all(p["components"] < anim.n_frames for p in get_codec("shape_pca").sweep(False, anim))


def test_bad_parameters_are_input_errors(anim):
    with pytest.raises(InputError):
        get_codec("draco").encode(anim, bits=0)
    with pytest.raises(InputError):
        get_codec("meshopt").encode(anim, bits=17)
    with pytest.raises(InputError):
        get_codec("dynapack").encode(anim, bits=2)
    with pytest.raises(InputError):
        get_codec("coddyac").encode(anim, components=0)
    with pytest.raises(InputError):
        get_codec("shape_pca").encode(anim, components=4, step=-1.0)
