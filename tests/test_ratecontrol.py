"""Rate control and the format 1.1 trajectory tools, on small meshes made in code."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import spectramesh
from spectramesh import metrics
from spectramesh.animation import Animation
from spectramesh.codec import stream_info
from spectramesh.codec.defaults import DEFAULT_MAX_KG
from spectramesh.codec.params import EncodeParams
from spectramesh.coding.keyframes import coding_order
from spectramesh.coding.trajectory import (
    BlockShape,
    Layout,
    SpatialCoder,
    component_groups,
    decode_block,
    encode_block,
)
from spectramesh.errors import CorruptStreamError, FormatError, UsageError
from spectramesh.samples import synthetic


def _walker(frames: int = 48) -> Animation:
    """A bumpy sphere that bends, twists and walks: rig-like, low-rank motion."""
    V, F = synthetic.bumpy_sphere(3)
    base = synthetic.bend_animation(V, F, frames=frames, amount=0.8)
    X = base.vertices.copy()
    t = np.linspace(0, 2 * np.pi, frames)
    w = 0.5 * (1.0 + np.tanh(3.0 * V[:, 2]))  # a smooth weight: the upper half twists
    for i in range(frames):
        a = 0.4 * np.sin(t[i]) * w
        c, s = np.cos(a), np.sin(a)
        x, y = X[i, :, 0].copy(), X[i, :, 1].copy()
        X[i, :, 0], X[i, :, 1] = c * x - s * y, s * x + c * y
        X[i] += [0.05 * i, 0, 0.02 * np.sin(3 * t[i])]  # and the whole walks
    return Animation(X, F, fps=30.0, name="walker")


@pytest.fixture(scope="module")
def walker():
    return _walker()


_CACHE: dict = {}


def _encode(anim, **params):
    """Encode (once per parameter set and animation) and decode; return both and stats."""
    key = (id(anim), tuple(sorted(params.items())))
    if key not in _CACHE:
        _CACHE[key] = _encode_now(anim, **params)
    return _CACHE[key]


def _encode_now(anim, **params):
    st = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a missed target warns: fail on it here
        # (the deprecated absolute LR target warns: _encode_lr checks that it does)
        warnings.filterwarnings("always", "target_lr is in absolute", DeprecationWarning)
        data = spectramesh.encode(anim, stats=st, workers=1, **params)
    out = spectramesh.decode(data, workers=1)
    assert np.array_equal(out.faces, anim.faces)
    return data, out, st


@pytest.mark.parametrize("target", [0.3, 0.5, 1.0, 2.0])
def test_target_kg_is_reached_in_its_window(walker, target):
    data, out, st = _encode(walker, target_kg=target)
    kg = metrics.kg_error(walker.vertices, out.vertices)
    assert 0.85 * target <= kg <= target, (kg, st["plan"])
    # what the encoder says it reached is what the decoder gives
    assert st["reached"]["kg"] == pytest.approx(kg, rel=1e-3)
    assert st["target"] == {"kg": target} and st["target_met"]


@pytest.mark.parametrize("target", [1.2, 2.0, 3.0])
def test_target_bpvf_is_reached_in_its_window(walker, target):
    # (this mesh's faces, in their exact order, cost 0.8 bpvf of it)
    data, out, st = _encode(walker, target_bpvf=target)
    bpvf = 8.0 * len(data) / (walker.n_frames * walker.n_vertices)
    assert 0.9 * target <= bpvf <= target, (bpvf, st["plan"])
    assert st["reached"]["bpvf"] == pytest.approx(bpvf)


def test_size_target_quality_matches_the_kg_target_at_that_size(walker):
    """A size target picks a plan about as good as a KG target does at that size (its
    key-frame grid once came from the trajectory step alone: 6 bits, a KG floor of 2.8 %
    on horse_gallop at 0.6 bpvf, where the KG mode gave 0.9 %)."""
    data, out, st = _encode(walker, target_kg=1.0)
    size = 8.0 * len(data) / (walker.n_frames * walker.n_vertices)
    data2, out2, st2 = _encode(walker, target_bpvf=size * 1.02)
    assert metrics.kg_error(walker.vertices, out2.vertices) <= 1.25 * \
        metrics.kg_error(walker.vertices, out.vertices), (st["plan"], st2["plan"])


def test_size_target_near_the_spectral_floor_is_not_beaten(walker):
    """Issue 23 item 5: near the spectral floor a size target returned a stream bigger
    and worse than one the codec makes (here: KG 0.057 % in 1.72 bpvf where the KG
    target's stream has 0.045 % in 1.82 bpvf: the key-frame grid, chosen for the KG of
    the vertex tool at that size, was the floor). The size target now returns about that
    quality (within 5 %: the search is not exhaustive), and no point its search evaluated
    is smaller and of lower KG."""
    data, out, st = _encode(walker, target_kg=0.05)
    fv = walker.n_frames * walker.n_vertices
    size, kg = 8.0 * len(data) / fv, metrics.kg_error(walker.vertices, out.vertices)
    data2, out2, st2 = _encode(walker, target_bpvf=1.01 * size)
    kg2 = metrics.kg_error(walker.vertices, out2.vertices)
    assert 8.0 * len(data2) / fv <= 1.01 * size
    assert kg2 <= 1.05 * kg, (kg2, kg, st2["plan"])  # (before: 0.057 against 0.045)
    assert st2["reached"]["kg"] == pytest.approx(kg2, rel=1e-3)
    points = st2["rate_control"]["points"]
    assert points and any(x["full"] for x in points)
    beaten = [x for x in points if x["bytes"] < len(data2) and x["kg"] < st2["reached"]["kg"]]
    assert not beaten, beaten


def _encode_lr(anim, **params):
    """An LR-target encode: the deprecated absolute form warns, nothing else may."""
    if "target_lr" in params:
        with pytest.warns(DeprecationWarning, match="target_lr_rel"):
            return _encode(anim, **params)
    return _encode(anim, **params)


def test_target_lr(walker):
    ref = metrics.lr_error(walker.vertices, _encode(walker, target_kg=1.0)[1].vertices,
                           walker.faces)
    target = 0.5 * ref
    _CACHE.pop((id(walker), (("target_lr", target),)), None)  # (the warning, each time)
    data, out, st = _encode_lr(walker, target_lr=target)
    lr = metrics.lr_error(walker.vertices, out.vertices, walker.faces)
    assert 0.85 * target <= lr <= target * (1 + 1e-6), (lr, st["plan"])
    assert st["target"] == {"lr": target} and st["max_kg"] == DEFAULT_MAX_KG


@pytest.mark.parametrize("target", [0.05, 0.5])
def test_target_lr_rel_lands_and_is_scale_free(walker, target):
    """Issue 23 item 4: LR_rel (%) = LR over the original's own edge energy, so that a
    target means the same on any mesh: scaling the mesh by 10 leaves the result's LR_rel
    (and the plan) unchanged, where the absolute LR grows 100-fold."""
    data, out, st = _encode_lr(walker, target_lr_rel=target)
    lr, rel = metrics.lr_errors(walker.vertices, out.vertices, walker.faces)
    assert 0.85 * target <= rel <= target * (1 + 1e-6), (rel, st["plan"])
    assert st["reached"]["lr_rel"] == pytest.approx(rel, rel=1e-3)
    assert st["target"] == {"lr_rel": target}
    assert st["reached"]["kg"] <= DEFAULT_MAX_KG
    big = Animation(10.0 * walker.vertices, walker.faces, fps=30.0, name="walker x10")
    data10, out10, st10 = _encode_lr(big, target_lr_rel=target)
    lr10, rel10 = metrics.lr_errors(big.vertices, out10.vertices, big.faces)
    assert rel10 == pytest.approx(rel, rel=0.02), (st["plan"], st10["plan"])
    assert lr10 == pytest.approx(100.0 * lr, rel=0.02)
    assert st10["plan"]["tool"] == st["plan"]["tool"]
    assert len(data10) == pytest.approx(len(data), rel=0.02)


def test_lr_target_never_trades_kg_past_its_bound(walker):
    """A loose LR target alone would take a KG far above what anyone would accept: the
    bound (max_kg) binds, the stream is then the smallest within it (its LR below the
    target)."""
    loose = 20.0  # LR_rel %, a 'rigid but misplaced' stream
    data, out, st = _encode_lr(walker, target_lr_rel=loose, max_kg=1.0)
    kg = metrics.kg_error(walker.vertices, out.vertices)
    rel = metrics.lr_rel(walker.vertices, out.vertices, walker.faces)
    assert 0.85 <= kg <= 1.0, (kg, st["plan"])
    assert rel <= loose
    assert st["max_kg"] == 1.0 and st["target_met"]
    # the bound is the KG target's quality: about the KG target's stream, not far bigger
    kg_data = _encode(walker, target_kg=1.0)[0]
    assert len(data) <= 1.1 * len(kg_data)


def test_lr_rel_target_and_its_bound_through_the_ghost_scheme(walker):
    """The multi-resolution scheme takes the LR_rel target and the KG bound for the
    full mesh (the inner stream gets them translated to the ghost)."""
    data, out, st = _encode_lr(walker, ghost=250, target_lr_rel=0.5, max_kg=1.0)
    kg = metrics.kg_error(walker.vertices, out.vertices)
    rel = metrics.lr_rel(walker.vertices, out.vertices, walker.faces)
    assert kg <= 1.0 and rel <= 0.5, (kg, rel)
    assert st["target"] == {"lr_rel": 0.5} and st["target_met"] and st["max_kg"] == 1.0
    assert st["reached"]["lr_rel"] == pytest.approx(rel, rel=1e-3)


def test_max_kg_needs_an_lr_target():
    with pytest.raises(UsageError, match="max_kg"):
        EncodeParams(target_kg=1.0, max_kg=2.0).check()
    with pytest.raises(UsageError, match="max_kg"):
        EncodeParams(target_lr_rel=1.0, max_kg=-1.0).check()
    with pytest.raises(UsageError):
        EncodeParams(target_lr_rel=1.0, target_lr=1.0).check()


def test_finer_target_costs_more_and_default_aims_at_the_documented_quality(walker):
    from spectramesh.codec.defaults import DEFAULT_TARGET_KG

    sizes = [len(_encode(walker, target_kg=t)[0]) for t in (2.0, 0.5)]
    assert sizes[0] < sizes[1]
    data, out, st = _encode(walker)
    assert st["target"] == {"kg": DEFAULT_TARGET_KG}
    assert metrics.kg_error(walker.vertices, out.vertices) <= DEFAULT_TARGET_KG


def test_unreachable_target_warns_and_gives_the_closest(walker):
    with pytest.warns(UserWarning, match="no plan reaches") as rec:
        data = spectramesh.encode(walker, target_bpvf=0.01, workers=1)
    assert spectramesh.decode(data).vertices.shape == walker.vertices.shape
    # a size target says what the closest stream's quality is, and where bits are left
    text = str(rec[0].message)
    assert "at KG" in text and "--any-face-order" in text


def test_one_target_at_a_time(walker):
    with pytest.raises(UsageError):
        spectramesh.encode(walker, target_kg=1.0, target_bpvf=1.0)
    with pytest.raises(UsageError):
        EncodeParams(target_kg=-1.0).check()


@pytest.mark.parametrize("params", [
    dict(tool="vertex"), dict(tool="vertex", rank=5, layout="shape"),
    dict(tool="spectral", bases=60), dict(tool="spectral", clusters=2, bases=40, rank=4,
                                          layout="trajectory"),
    dict(tool="vertex", align=False, pca_step=1e-3),
])
def test_fixed_trajectory_tools_round_trip(walker, params):
    data, out, st = _encode(walker, **params)
    info = stream_info(data)
    assert info["version"] == "1.1"
    tool = {"vertex": "vertex_pca", "spectral": "spectral_pca"}[params["tool"]]
    assert {c["tool"] for c in info["clusters"]} == {tool}
    assert metrics.kg_error(walker.vertices, out.vertices) < 3.0
    if tool == "vertex_pca":
        assert info["sections"]["KEYFRAMES"]["bytes"] == 0
    if "rank" in params:
        assert all(c["rank"] <= params["rank"] for c in info["clusters"])
    # the bytes do not depend on the worker count
    assert spectramesh.encode(walker, workers=2, **params) == data


def test_fixed_settings_alone_keep_format_1_0_coder(walker):
    data = spectramesh.encode(walker, clusters=2, bases=40, workers=1)
    info = stream_info(data)
    assert {c["tool"] for c in info["clusters"]} == {"predictive"}
    assert "TOOLS" not in info["sections"]


def test_streaming_and_random_access_of_trajectory_streams(walker):
    for params in (dict(tool="vertex"), dict(tool="spectral", clusters=2, bases=40)):
        data = spectramesh.encode(walker, workers=1, **params)
        full = spectramesh.decode(data, workers=1).vertices
        part = spectramesh.decode(data, frames=[30, 3, 17], workers=1).vertices
        np.testing.assert_allclose(part, full[[30, 3, 17]], rtol=0, atol=1e-12)
        for i, x in spectramesh.codec.decode_frames(data, frames=range(5, 9)):
            np.testing.assert_allclose(x, full[i], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- the block


def _block_input(units=50, frames=12, seed=0):
    rng = np.random.default_rng(seed)
    # low rank plus a little noise
    Z = (rng.normal(size=(units, 3, 1, 4)) * rng.normal(size=(1, 1, frames, 4))).sum(-1)
    return Z + 1e-3 * rng.normal(size=Z.shape)


@pytest.mark.parametrize("layout", list(Layout))
def test_block_bands_round_trip_and_error_bound(layout):
    Z = _block_input()
    bands = np.array([0, 8, 20, 50])
    shape = BlockShape(50, 12, SpatialCoder.BANDS, bands=bands)
    ws = np.array([1e-3, 2e-3, 4e-3])
    blk = encode_block(Z, shape, rank=12, step=1e-3, weight_steps=ws, layout=layout)
    back = decode_block(blk.data, shape, ws)
    np.testing.assert_allclose(back, blk.Z_hat, rtol=0, atol=1e-12)
    assert np.abs(back - Z).max() < 0.05


def test_block_mesh_coder_with_mean():
    V, F = synthetic.icosphere(2)
    tr = coding_order(F, len(V))
    Z = _block_input(units=len(V)) + 5.0  # an offset the mean removes
    shape = BlockShape(len(V), 12, SpatialCoder.MESH, traversal=tr, mean=True)
    blk = encode_block(Z, shape, rank=5, step=1e-3, weight_steps=[1e-3])
    np.testing.assert_allclose(decode_block(blk.data, shape, [1e-3]), blk.Z_hat, atol=1e-12)
    assert blk.bits["mean"] > 0


def test_component_groups():
    assert component_groups(0).tolist() == [0]
    assert component_groups(1).tolist() == [0, 1]
    assert component_groups(7).tolist() == [0, 1, 2, 4, 7]
    assert component_groups(16).tolist() == [0, 1, 2, 4, 8, 16]


def test_block_damage_raises_format_errors_only():
    Z = _block_input()
    shape = BlockShape(50, 12, SpatialCoder.BANDS, bands=np.array([0, 25, 50]))
    blk = encode_block(Z, shape, rank=4, step=1e-3, weight_steps=[1e-3, 1e-3])
    data = bytearray(blk.data)
    rng = np.random.default_rng(3)
    for _ in range(200):
        d = bytearray(data)
        for i in rng.integers(0, len(d), size=3):
            d[i] ^= 1 << int(rng.integers(0, 8))
        try:
            out = decode_block(bytes(d), shape, [1e-3, 1e-3])
            assert np.isfinite(out).all()
        except FormatError:
            pass
    for cut in range(0, len(data), 7):
        with pytest.raises(FormatError):
            decode_block(bytes(data[:cut]), shape, [1e-3, 1e-3])
    bad = bytearray(data)
    bad[0] = 9  # unknown layout
    with pytest.raises(CorruptStreamError, match="layout"):
        decode_block(bytes(bad), shape, [1e-3, 1e-3])


def test_tools_section_is_checked(walker):
    from spectramesh.fuzz.driver import parse_sections, seal

    data = spectramesh.encode(walker, tool="vertex", workers=1)
    p = parse_sections(data)
    tools = next(s for s in p.sections if s.tag == 13)
    tools.payload = tools.payload[:1] + bytes([7])  # unknown tool
    with pytest.raises(CorruptStreamError, match="unknown tool"):
        spectramesh.decode(seal(p))
    p = parse_sections(data)
    tools = next(s for s in p.sections if s.tag == 13)
    tools.payload = tools.payload[:1] + bytes([0])  # claims PREDICTIVE: no key-frame
    with pytest.raises(FormatError):
        spectramesh.decode(seal(p))
    p = parse_sections(data)
    p.sections = [s for s in p.sections if s.tag != 13]  # TOOLS dropped: a 1.0 reading
    with pytest.raises(FormatError):
        spectramesh.decode(seal(p))


def test_any_face_order_keeps_the_face_set_and_vertex_order(walker):
    exact = spectramesh.encode(walker, tool="vertex", workers=1)
    data = spectramesh.encode(walker, tool="vertex", any_face_order=True, workers=1)
    info = stream_info(data)
    assert info["sections"]["CONNECTIVITY"]["bytes"] < 0.6 * stream_info(exact)[
        "sections"]["CONNECTIVITY"]["bytes"]
    out = spectramesh.decode(data, workers=1)

    def canon(F):  # each face rotated to its smallest index first, orientation kept
        F = np.asarray(F)
        r = np.argmin(F, axis=1)
        rows = np.arange(len(F))[:, None]
        return sorted(map(tuple, F[rows, (r[:, None] + np.arange(3)) % 3]))

    assert canon(out.faces) == canon(walker.faces)
    # the vertex order is the caller's: the error is that of the exact-order stream
    ref = spectramesh.decode(exact, workers=1)
    assert metrics.kg_error(walker.vertices, out.vertices) == pytest.approx(
        metrics.kg_error(walker.vertices, ref.vertices), rel=0.05)
    data2 = spectramesh.encode(walker, target_kg=1.0, any_face_order=True, workers=1)
    kg = metrics.kg_error(walker.vertices, spectramesh.decode(data2).vertices)
    assert 0.85 <= kg <= 1.0
