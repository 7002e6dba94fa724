"""glTF reader and writer: skinning / morph bakes against closed forms, round trips,
clip selection, welding, bad files, and the Khronos samples against their reference bakes."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pygltflib
import pytest

import spectramesh.io as smio
from conftest import shared_file
from spectramesh.animation import Animation
from spectramesh.errors import InputError, UnreadableFileError
from spectramesh.io.gltf import read_gltf, write_gltf
from spectramesh.samples import sample_path, synthetic

# --------------------------------------------------------------------------- builders


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _qz(a):
    """Quaternion (x, y, z, w) of a rotation by ``a`` about z."""
    return [0.0, 0.0, math.sin(a / 2), math.cos(a / 2)]


def _affine(R=None, t=(0, 0, 0)):
    M = np.eye(4)
    if R is not None:
        M[:3, :3] = R
    M[:3, 3] = t
    return M


ROOT_T = np.array([1.0, 2.0, 3.0])
J0_ANGLE = math.radians(30)  # static rotation of joint 0 about y
J1_OFFSET = np.array([0.0, 1.0, 0.0])


def _ribbon():
    """A vertical strip x in {-0.5, 0.5}, y in 0..2: ``V (10, 3)``, ``F (8, 3)``, and the
    weight of joint 1 per vertex (0 below y = 0.5, 1 above y = 1.5)."""
    y = np.repeat(np.arange(5) * 0.5, 2)
    x = np.tile([-0.5, 0.5], 5)
    V = np.c_[x, y, np.zeros(10)] + ROOT_T  # bind pose in world space
    i = np.arange(4) * 2
    F = np.concatenate([np.c_[i, i + 1, i + 3], np.c_[i, i + 3, i + 2]])
    w1 = np.clip(y - 0.5, 0.0, 1.0)
    return V, F, w1


class _Builder:
    """A glTF 2.0 document made with pygltflib, its buffer growing as data are added."""

    def __init__(self):
        self.blob = bytearray()
        self.g = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0"), scene=0)

    def add(self, array, ctype, kind, *, bounds=False):
        a = np.ascontiguousarray(array)
        self.g.bufferViews.append(
            pygltflib.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=a.nbytes)
        )
        self.blob.extend(a.tobytes())
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        n = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[kind]
        flat = a.reshape(-1, n)
        self.g.accessors.append(
            pygltflib.Accessor(
                bufferView=len(self.g.bufferViews) - 1, componentType=ctype,
                count=flat.shape[0], type=kind,
                min=flat.min(axis=0).tolist() if bounds else None,
                max=flat.max(axis=0).tolist() if bounds else None,
            )
        )
        return len(self.g.accessors) - 1

    def view(self, data: bytes, stride=None):
        self.g.bufferViews.append(pygltflib.BufferView(
            buffer=0, byteOffset=len(self.blob), byteLength=len(data), byteStride=stride))
        self.blob.extend(data)
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        return len(self.g.bufferViews) - 1

    def save(self, path, patch=None):
        """Write a GLB; ``patch(doc)`` edits the JSON first (for fields pygltflib lacks)."""
        self.g.buffers = [pygltflib.Buffer(byteLength=len(self.blob))]
        doc = json.loads(self.g.gltf_to_json())
        if patch is not None:
            patch(doc)
        text = json.dumps(doc).encode()
        text += b" " * (-len(text) % 4)
        blob = bytes(self.blob)
        size = 12 + 8 + len(text) + 8 + len(blob)
        path.write_bytes(
            struct.pack("<4sII", b"glTF", 2, size)
            + struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(blob), 0x004E4942) + blob
        )
        return path


def _skinned_file(path, *, channels=(), morph=False, mesh_weights=None, node_weights=None,
                  root_matrix=False, soup=False, perturb=False, packed=False):
    """Write a two-joint skinned ribbon; ``channels``: (node, path, interp, times, values).

    Nodes: 0 root (translation ROOT_T, or the same as a matrix), 1 joint 0 (static rotation
    about y), 2 joint 1 (translated J1_OFFSET, animated), 3 the mesh, which has a
    transform of its own that skinning must ignore. ``packed``: positions interleaved
    (byteStride 20), weights as normalized uint8, the morph target as a sparse accessor.
    """
    V, F, w1 = _ribbon()
    joints = np.zeros((10, 4), np.uint8)
    joints[:, 1] = 1
    weights = np.zeros((10, 4), np.float32)
    weights[:, 0], weights[:, 1] = 1 - w1, w1
    delta = np.zeros((10, 3), np.float32)
    delta[V[:, 1] == V[:, 1].max(), 2] = 0.25  # the morph target lifts the top edge
    if soup:
        corners = F.reshape(-1)
        V, joints, weights, delta = V[corners], joints[corners], weights[corners], delta[corners]
        if perturb:
            weights[5, :2] = [0.25, 0.75]  # same position as others, different skin
    b = _Builder()
    g = b.g
    root = pygltflib.Node(name="root", children=[1])
    if root_matrix:
        root.matrix = _affine(t=ROOT_T).T.reshape(-1).tolist()
    else:
        root.translation = ROOT_T.tolist()
    j0 = pygltflib.Node(name="j0", rotation=[0, math.sin(J0_ANGLE / 2), 0,
                                             math.cos(J0_ANGLE / 2)], children=[2])
    j1 = pygltflib.Node(name="j1", translation=J1_OFFSET.tolist())
    body = pygltflib.Node(name="body", mesh=0, skin=0, translation=[10.0, 0.0, 0.0])
    g.nodes = [root, j0, j1, body]
    g.scenes = [pygltflib.Scene(nodes=[0, 3])]
    G0 = _affine(t=ROOT_T) @ _affine(_ry(J0_ANGLE))
    G1 = G0 @ _affine(t=J1_OFFSET)
    ibm = np.stack([np.linalg.inv(G0).T, np.linalg.inv(G1).T]).astype(np.float32)
    g.skins = [pygltflib.Skin(joints=[1, 2], inverseBindMatrices=b.add(ibm, 5126, "MAT4"))]
    attrs = pygltflib.Attributes(
        POSITION=b.add(V.astype(np.float32), 5126, "VEC3", bounds=True),
        JOINTS_0=b.add(joints, 5121, "VEC4"),
        WEIGHTS_0=b.add(weights, 5126, "VEC4"),
    )
    if packed:
        n = V.shape[0]
        rows = np.zeros((n, 5), np.float32)  # x y z + 8 bytes of something else
        rows[:, :3] = V
        rows[:, 3:] = -7.0
        g.accessors.append(pygltflib.Accessor(
            bufferView=b.view(rows.tobytes(), stride=20), componentType=5126, count=n,
            type="VEC3", min=V.min(axis=0).tolist(), max=V.max(axis=0).tolist()))
        attrs.POSITION = len(g.accessors) - 1
        q = np.round(weights * 255).astype(np.uint8)
        g.accessors.append(pygltflib.Accessor(
            bufferView=b.view(q.tobytes()), componentType=5121, normalized=True, count=n,
            type="VEC4"))
        attrs.WEIGHTS_0 = len(g.accessors) - 1
    prim = pygltflib.Primitive(attributes=attrs, mode=4)
    if not soup:
        prim.indices = b.add(F.astype(np.uint16).reshape(-1), 5123, "SCALAR")
    if morph and packed:
        moved = np.flatnonzero(delta[:, 2]).astype(np.uint8)
        g.accessors.append(pygltflib.Accessor(
            componentType=5126, count=delta.shape[0], type="VEC3",
            min=delta.min(axis=0).tolist(), max=delta.max(axis=0).tolist(),
            sparse=pygltflib.Sparse(
                count=moved.size,
                indices=pygltflib.AccessorSparseIndices(bufferView=b.view(moved.tobytes()),
                                                        componentType=5121),
                values=pygltflib.AccessorSparseValues(
                    bufferView=b.view(delta[moved].tobytes())))))
        prim.targets = [pygltflib.Attributes(POSITION=len(g.accessors) - 1)]
    elif morph:
        prim.targets = [pygltflib.Attributes(POSITION=b.add(delta, 5126, "VEC3", bounds=True))]
    g.meshes = [pygltflib.Mesh(primitives=[prim], weights=mesh_weights)]
    clip = pygltflib.Animation(name="move", channels=[], samplers=[])
    for node, what, interp, times, values in channels:
        clip.samplers.append(pygltflib.AnimationSampler(
            input=b.add(np.asarray(times, np.float32), 5126, "SCALAR", bounds=True),
            output=b.add(np.asarray(values, np.float32), 5126,
                         "SCALAR" if what == "weights" else ("VEC4" if what == "rotation"
                                                              else "VEC3")),
            interpolation=interp))
        clip.channels.append(pygltflib.AnimationChannel(
            sampler=len(clip.samplers) - 1,
            target=pygltflib.AnimationChannelTarget(node=node, path=what)))
    if clip.channels:
        g.animations = [clip, pygltflib.Animation(name="other", channels=[], samplers=[])]
    if node_weights is None:
        return b.save(path)
    return b.save(path, patch=lambda doc: doc["nodes"][3].update(weights=node_weights))


def _expected(P, theta, w1, root_shift=(0.0, 0.0, 0.0)):
    """Closed form of the ribbon's skinning: joint 1 turned by ``theta`` about its local z.

    ``P (V, 3)`` bind positions (morphs already added), ``w1 (V,)`` joint-1 weights; the
    root moved by ``root_shift`` from its bind translation. Returns ``(V, 3)``.
    """
    local = (P - ROOT_T) @ _ry(J0_ANGLE)  # into joint 0's frame: R^T (p - t)
    turned = (local - J1_OFFSET) @ _rz(theta).T + J1_OFFSET
    back = turned @ _ry(J0_ANGLE).T + ROOT_T
    return (1 - w1)[:, None] * P + w1[:, None] * back + np.asarray(root_shift)


def _rot_channel(interp="LINEAR", angles=(0.0, math.pi / 2), times=(0.0, 1.0)):
    return (2, "rotation", interp, list(times), [_qz(a) for a in angles])


# --------------------------------------------------------------------------- skinning


@pytest.mark.parametrize("root_matrix", [False, True])
def test_skinned_bake_matches_closed_form(tmp_path, root_matrix):
    f = _skinned_file(tmp_path / "s.glb", channels=[_rot_channel()], root_matrix=root_matrix)
    A = read_gltf(f, fps=4)
    V, _, w1 = _ribbon()
    assert A.n_frames == 5 and A.fps == 4.0 and A.name == "move"
    np.testing.assert_allclose(A.times, np.arange(5) / 4)
    for i, t in enumerate(A.times):
        # LINEAR rotation keys are slerped: the angle grows linearly in time.
        np.testing.assert_allclose(A.vertices[i], _expected(V, t * math.pi / 2, w1), atol=1e-6)


def test_frame_zero_is_rest_pose_and_mesh_node_transform_is_ignored(tmp_path):
    f = _skinned_file(tmp_path / "s.glb", channels=[_rot_channel()])
    A = read_gltf(f, fps=10)
    V, _, _ = _ribbon()
    np.testing.assert_allclose(A.vertices[0], V, atol=1e-6)


def test_step_holds_each_key_until_the_next(tmp_path):
    lin = read_gltf(_skinned_file(tmp_path / "l.glb", channels=[_rot_channel("LINEAR")]), fps=4)
    step = read_gltf(_skinned_file(tmp_path / "s.glb", channels=[_rot_channel("STEP")]), fps=4)
    V, _, w1 = _ribbon()
    for i in range(4):
        np.testing.assert_allclose(step.vertices[i], _expected(V, 0.0, w1), atol=1e-6)
    np.testing.assert_allclose(step.vertices[4], lin.vertices[4], atol=1e-6)
    assert np.abs(step.vertices[2] - lin.vertices[2]).max() > 0.1


def test_slerp_takes_the_shortest_path(tmp_path):
    # The second key is the same rotation as -q: the shorter way is +20 degrees, not -340.
    a = math.radians(20)
    ch = (2, "rotation", "LINEAR", [0.0, 1.0], [_qz(0.0), [-c for c in _qz(a)]])
    A = read_gltf(_skinned_file(tmp_path / "s.glb", channels=[ch]), fps=2)
    V, _, w1 = _ribbon()
    np.testing.assert_allclose(A.vertices[1], _expected(V, a / 2, w1), atol=1e-6)


@pytest.mark.parametrize("root_matrix", [False, True])  # an animated matrix node decomposes
def test_cubic_spline_translation(tmp_path, root_matrix):
    # Zero tangents: the Hermite blend is 3s^2 - 2s^3 between the two values.
    lo, hi = ROOT_T, ROOT_T + [0.0, 2.0, 0.0]
    zero = [0.0, 0.0, 0.0]
    ch = (0, "translation", "CUBICSPLINE", [0.0, 1.0], [zero, lo, zero, zero, hi, zero])
    A = read_gltf(_skinned_file(tmp_path / "c.glb", channels=[ch], root_matrix=root_matrix),
                  fps=4)
    V, _, w1 = _ribbon()
    for i, s in enumerate(A.times):
        shift = (0.0, 2.0 * (3 * s**2 - 2 * s**3), 0.0)
        np.testing.assert_allclose(A.vertices[i], _expected(V, 0.0, w1, shift), atol=1e-6)


def test_morph_targets_combined_with_skinning(tmp_path):
    chans = [_rot_channel(), (3, "weights", "LINEAR", [0.0, 1.0], [0.0, 1.0])]
    A = read_gltf(_skinned_file(tmp_path / "m.glb", channels=chans, morph=True), fps=4)
    V, _, w1 = _ribbon()
    top = V[:, 1] == V[:, 1].max()
    for i, t in enumerate(A.times):
        P = V.copy()
        P[top, 2] += 0.25 * t  # morph first, in bind space
        np.testing.assert_allclose(A.vertices[i], _expected(P, t * math.pi / 2, w1), atol=1e-6)


def test_strided_normalized_and_sparse_accessors(tmp_path):
    chans = [_rot_channel(), (3, "weights", "LINEAR", [0.0, 1.0], [0.0, 1.0])]
    plain = read_gltf(_skinned_file(tmp_path / "a.glb", channels=chans, morph=True), fps=4)
    f = _skinned_file(tmp_path / "p.glb", channels=chans, morph=True, packed=True)
    A = read_gltf(f, fps=4)
    V, _, w1 = _ribbon()
    q = np.round(np.c_[1 - w1, w1] * 255)
    w1q = q[:, 1] / q.sum(axis=1)  # normalized uint8 weights, renormalised to sum 1
    top = V[:, 1] == V[:, 1].max()
    for i, t in enumerate(A.times):
        P = V.copy()
        P[top, 2] += 0.25 * t
        np.testing.assert_allclose(A.vertices[i], _expected(P, t * math.pi / 2, w1q), atol=1e-6)
    np.testing.assert_allclose(A.vertices, plain.vertices, atol=1e-6)  # 0.5 is 128/256


@pytest.mark.parametrize(("mesh_w", "node_w", "w"), [(None, None, 0.0), ([0.5], None, 0.5),
                                                     ([0.5], [1.0], 1.0)])
def test_default_morph_weights(tmp_path, mesh_w, node_w, w):
    f = _skinned_file(tmp_path / "d.glb", morph=True, mesh_weights=mesh_w, node_weights=node_w)
    A = read_gltf(f)
    V, _, _ = _ribbon()
    V[V[:, 1] == V[:, 1].max(), 2] += 0.25 * w
    assert A.n_frames == 1
    np.testing.assert_allclose(A.vertices[0], V, atol=1e-6)


# --------------------------------------------------------------------------- clips


def test_clip_by_name_and_index_and_errors(tmp_path):
    f = _skinned_file(tmp_path / "s.glb", channels=[_rot_channel()])
    assert read_gltf(f, animation="move", fps=4).n_frames == 5
    assert read_gltf(f, animation=0, fps=4).n_frames == 5
    assert read_gltf(f, animation="1").n_frames == 1  # a clip without channels: rest pose
    with pytest.raises(InputError, match=r"'nope'.*available: move, other"):
        read_gltf(f, animation="nope")
    with pytest.raises(InputError, match="out of range"):
        read_gltf(f, animation=5)
    with pytest.raises(InputError, match="fps"):
        read_gltf(f, fps=0)


def test_sampling_grid_includes_the_end_only_on_the_grid(tmp_path):
    f = _skinned_file(tmp_path / "s.glb", channels=[_rot_channel(times=(0.25, 0.7))])
    A = read_gltf(f, fps=10)  # 0.25 .. 0.65 (0.75 is past the end)
    np.testing.assert_allclose(A.times, 0.25 + np.arange(5) / 10)
    B = read_gltf(f, fps=20)  # 0.25 .. 0.70, the end key on the grid
    assert B.n_frames == 10 and abs(B.times[-1] - 0.7) < 1e-6


# --------------------------------------------------------------------------- weld


def test_weld_soup_back_to_the_indexed_mesh(tmp_path):
    chans = [_rot_channel(), (3, "weights", "LINEAR", [0.0, 1.0], [0.0, 1.0])]
    f = _skinned_file(tmp_path / "w.glb", channels=chans, morph=True, soup=True)
    soup = read_gltf(f, fps=4)
    W = read_gltf(f, fps=4, weld=True)
    indexed = read_gltf(_skinned_file(tmp_path / "i.glb", channels=chans, morph=True), fps=4)
    a2w = W.extras["authored_to_welded"]
    assert soup.n_vertices == 24 and W.n_vertices == 10
    assert a2w.dtype == np.int64 and a2w.shape == (24,)
    # First-occurrence order: ids appear for the first time as 0, 1, 2, ...
    first_seen = a2w[np.sort(np.unique(a2w, return_index=True)[1])]
    np.testing.assert_array_equal(first_seen, np.arange(W.n_vertices))
    np.testing.assert_array_equal(W.faces, a2w[soup.faces])
    # The merge is exact in every frame.
    np.testing.assert_array_equal(W.vertices[:, a2w], soup.vertices)
    # Same mesh as the authored indexed version, up to the vertex renumbering.
    np.testing.assert_allclose(
        np.sort(W.vertices.reshape(-1, 3), axis=0),
        np.sort(indexed.vertices.reshape(-1, 3), axis=0), atol=1e-12)


def test_weld_keeps_vertices_with_different_skin_apart(tmp_path):
    f = _skinned_file(tmp_path / "p.glb", channels=[_rot_channel()], soup=True, perturb=True)
    W = read_gltf(f, fps=4, weld=True)
    soup = read_gltf(f, fps=4)
    assert W.n_vertices == 11
    np.testing.assert_array_equal(W.vertices[:, W.extras["authored_to_welded"]], soup.vertices)


# --------------------------------------------------------------------------- primitives


def _static_file(path, mode, *, node_matrix=None, n=5):
    """An unskinned non-indexed primitive of ``n`` points on a planar zigzag."""
    b = _Builder()
    x = np.arange(n) // 2
    y = np.arange(n) % 2
    P = np.c_[x, y, np.zeros(n)].astype(np.float32)
    b.g.meshes = [pygltflib.Mesh(primitives=[pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=b.add(P, 5126, "VEC3", bounds=True)),
        mode=mode)])]
    node = pygltflib.Node(mesh=0, name="thing")
    if node_matrix is not None:
        node.matrix = node_matrix.T.reshape(-1).tolist()
    b.g.nodes = [node]
    b.g.scenes = [pygltflib.Scene(nodes=[0])]
    return b.save(path), P.astype(np.float64)


def _normals(V, F):
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


def test_strips_and_fans_become_consistently_wound_triangles(tmp_path):
    strip = read_gltf(_static_file(tmp_path / "s.glb", 5)[0])
    assert strip.n_faces == 3
    nz = _normals(strip.vertices[0], strip.faces)[:, 2]
    assert np.all(nz != 0) and len(np.unique(np.sign(nz))) == 1
    fan = read_gltf(_static_file(tmp_path / "f.glb", 6, n=4)[0])
    assert fan.n_faces == 2 and np.all(fan.faces[:, 2] == 0)
    with pytest.raises(InputError, match="not triangles"):
        read_gltf(_static_file(tmp_path / "p.glb", 0)[0])


def test_unskinned_mesh_placed_by_its_node(tmp_path):
    M = _affine(_rx(0.3) * 2.0, (1.0, -2.0, 0.5))
    f, P = _static_file(tmp_path / "n.glb", 4, node_matrix=M, n=6)
    A = read_gltf(f)
    assert A.n_frames == 1 and A.name == "n"
    np.testing.assert_allclose(A.vertices[0], P @ M[:3, :3].T + M[:3, 3], atol=1e-6)
    np.testing.assert_array_equal(A.faces, np.arange(6).reshape(2, 3))


def _two_node_file(path):
    """Mesh ``m`` of two non-indexed triangle primitives, on nodes ``a`` and ``b`` (b moved)."""
    b = _Builder()
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    prims = [
        pygltflib.Primitive(mode=4, attributes=pygltflib.Attributes(
            POSITION=b.add((tri + [k, 0, 0]).astype(np.float32), 5126, "VEC3", bounds=True)))
        for k in (0, 5)
    ]
    b.g.meshes = [pygltflib.Mesh(name="m", primitives=prims)]
    b.g.nodes = [pygltflib.Node(name="a", mesh=0),
                 pygltflib.Node(name="b", mesh=0, translation=[0.0, 0.0, 9.0])]
    b.g.scenes = [pygltflib.Scene(nodes=[0, 1])]
    return b.save(path)


def test_primitives_concatenate_and_mesh_nodes_are_chosen(tmp_path):
    f = _two_node_file(tmp_path / "two.glb")
    A = read_gltf(f)
    np.testing.assert_array_equal(A.faces, [[0, 1, 2], [3, 4, 5]])
    assert A.vertices[0, 3:, 0].min() == 5.0 and A.vertices[0, :, 2].max() == 0.0
    for pick in ("b", 1):
        assert read_gltf(f, node=pick).vertices[0, :, 2].max() == 9.0
    both = read_gltf(f, node="all", weld=True)
    assert both.n_vertices == 12 and both.n_faces == 4
    np.testing.assert_array_equal(both.vertices[0, 6:], A.vertices[0] + [0, 0, 9])
    with pytest.raises(InputError, match=r"'c'.*0 \(a\), 1 \(b\)"):
        read_gltf(f, node="c")
    # mesh= is the point-cache option, which every reader is handed: glTF ignores it.
    np.testing.assert_array_equal(read_gltf(f, mesh="faces.obj").vertices, A.vertices)


# --------------------------------------------------------------------------- writer


@pytest.mark.parametrize("suffix", [".glb", ".gltf", ".tmp.glb", ".tmp.gltf"])
def test_write_read_round_trip(tmp_path, suffix):
    V, F = synthetic.icosphere(2)
    A = synthetic.bend_animation(V, F, frames=9)
    path = tmp_path / f"out{suffix}"
    write_gltf(path, A)
    head = path.read_bytes()[:4]
    assert (head == b"glTF") == suffix.endswith(".glb")
    B = read_gltf(path, fps=A.fps)
    assert B.n_frames == A.n_frames and B.name == A.name
    np.testing.assert_array_equal(B.faces, A.faces)
    np.testing.assert_allclose(B.times, A.frame_times(), atol=1e-7)
    scale = np.abs(A.vertices).max()
    np.testing.assert_allclose(B.vertices, A.vertices, rtol=0, atol=2 * scale * 2.0**-24)


def test_long_clips_store_their_weights_sparse(tmp_path, monkeypatch):
    import spectramesh.io.gltf as gltf_module

    V, F = synthetic.icosphere(1)
    A = synthetic.bend_animation(V, F, frames=7)
    monkeypatch.setattr(gltf_module, "_DENSE_WEIGHTS_MAX", 0)
    write_gltf(tmp_path / "s.glb", A)
    data = (tmp_path / "s.glb").read_bytes()
    (n,) = struct.unpack_from("<I", data, 12)
    doc = json.loads(data[20 : 20 + n])
    output = doc["accessors"][doc["animations"][0]["samplers"][0]["output"]]
    assert "bufferView" not in output and "byteOffset" not in output
    assert output["sparse"]["count"] == 6
    B = read_gltf(tmp_path / "s.glb", fps=A.fps)
    np.testing.assert_allclose(B.vertices, A.vertices, atol=1e-6)


def test_written_file_is_plain_morph_animation(tmp_path):
    V, F = synthetic.icosphere(1)
    A = synthetic.bend_animation(V, F, frames=4)
    write_gltf(tmp_path / "a.glb", A)
    g = pygltflib.GLTF2().load(str(tmp_path / "a.glb"))
    (prim,) = g.meshes[0].primitives
    assert len(prim.targets) == 3
    (sampler,) = g.animations[0].samplers
    assert sampler.interpolation == "STEP"
    assert g.animations[0].channels[0].target.path == "weights"


def test_write_one_frame_and_through_the_dispatcher(tmp_path):
    V, F = synthetic.icosphere(1)
    one = Animation(V, F, name="still")
    smio.write(tmp_path / "one.gltf", one)
    B = smio.read(tmp_path / "one.gltf")
    assert B.n_frames == 1
    np.testing.assert_allclose(B.vertices, one.vertices, atol=1e-6)
    A = synthetic.bend_animation(V, F, frames=5)
    smio.write(tmp_path / "a.glb", A)
    np.testing.assert_allclose(smio.read(tmp_path / "a.glb", fps=30).vertices, A.vertices,
                               atol=1e-6)


def test_write_refuses_times_that_do_not_increase(tmp_path):
    V, F = synthetic.icosphere(0)
    A = Animation(np.stack([V, V]), F, times=[0.0, 0.0])
    with pytest.raises(InputError, match="increase"):
        write_gltf(tmp_path / "a.glb", A)


# --------------------------------------------------------------------------- bad files


def _json_file(path, doc):
    path.write_text(json.dumps(doc))
    return path


def _gltf_json(tmp_path):
    """The ribbon as ``.gltf`` JSON with its buffer as a separate ``.bin`` file."""
    f = _skinned_file(tmp_path / "r.glb", channels=[_rot_channel()])
    g = pygltflib.GLTF2().load(str(f))
    (tmp_path / "r.bin").write_bytes(g.binary_blob())
    doc = json.loads(g.gltf_to_json())
    doc["buffers"][0]["uri"] = "r.bin"
    return doc


def test_separate_bin_buffer_reads(tmp_path):
    A = read_gltf(_json_file(tmp_path / "r.gltf", _gltf_json(tmp_path)), fps=4)
    B = read_gltf(tmp_path / "r.glb", fps=4)
    np.testing.assert_array_equal(A.vertices, B.vertices)


def test_truncated_glb_prefixes(tmp_path):
    data = _skinned_file(tmp_path / "s.glb", channels=[_rot_channel()]).read_bytes()
    cut = tmp_path / "cut.glb"
    for n in [0, 3, 11, 12, 19, 20, 100, len(data) // 2, len(data) - 1]:
        cut.write_bytes(data[:n])
        with pytest.raises(UnreadableFileError, match="truncated|not a GLB"):
            read_gltf(cut)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["buffers"][0].update(uri="missing.bin"), "missing"),
        (lambda d: d["accessors"][d["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
         .update(count=10**6), "accessor"),
        (lambda d: d["bufferViews"][0].update(byteLength=10**8), "bufferView 0"),
        (lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(POSITION=99),
         "accessor index 99"),
        (lambda d: d["asset"].update(version="1.0"), "version"),
        (lambda d: d.update(extensionsRequired=["KHR_draco_mesh_compression"]), "draco"),
    ],
)
def test_bad_files(tmp_path, edit, match):
    doc = _gltf_json(tmp_path)
    edit(doc)
    with pytest.raises(UnreadableFileError, match=match):
        read_gltf(_json_file(tmp_path / "bad.gltf", doc))


def test_not_gltf_at_all(tmp_path):
    (tmp_path / "a.gltf").write_text("{not json")
    with pytest.raises(UnreadableFileError, match="JSON"):
        read_gltf(tmp_path / "a.gltf")
    (tmp_path / "b.glb").write_bytes(b"\x00" * 64)
    with pytest.raises(UnreadableFileError, match="GLB"):
        read_gltf(tmp_path / "b.glb")
    with pytest.raises(UnreadableFileError):
        read_gltf(tmp_path / "absent.glb")


# --------------------------------------------------------------------------- samples


def test_bundled_sample():
    path = sample_path()
    assert path.is_file() and path.name == "Fox.glb"
    assert (path.parent / "ATTRIBUTION.md").is_file()
    A = read_gltf(path, animation="Walk", weld=True)
    assert A.n_vertices == 290 and A.n_faces == 576 and A.name == "Walk"
    with pytest.raises(InputError, match="Survey, Walk, Run"):
        read_gltf(path, animation="Sit")


def _check_against(A: Animation, ref_path, *, welded: bool):
    ref = np.load(ref_path)
    X = ref["vertices"].astype(np.float64)
    assert A.vertices.shape == X.shape
    np.testing.assert_array_equal(A.faces, ref["faces"])
    lo, hi = X.reshape(-1, 3).min(axis=0), X.reshape(-1, 3).max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    assert np.abs(A.vertices - X).max() <= 1e-5 * diag
    np.testing.assert_allclose(A.times, ref["times"], atol=1e-6)
    if welded:
        np.testing.assert_array_equal(A.extras["authored_to_welded"], ref["authored_to_welded"])


@pytest.mark.data
@pytest.mark.parametrize("clip", ["Survey", "Walk", "Run"])
@pytest.mark.parametrize("weld", [True, False])
def test_fox_matches_reference_bake(clip, weld):
    glb = shared_file("fox/Fox.glb")
    ref = shared_file(f"fox/fox_{clip.lower()}{'' if weld else '_soup'}.npz")
    A = read_gltf(glb, animation=clip, fps=30, weld=weld)
    assert A.fps == 30.0 and A.name == clip
    _check_against(A, ref, welded=weld)


@pytest.mark.data
@pytest.mark.parametrize(("weld", "ref"), [(False, "cesium_man.npz"),
                                           (True, "cesium_man_welded.npz")])
def test_cesium_man_matches_reference_bake(weld, ref):
    glb = shared_file("cesium_man/CesiumMan.glb")
    A = read_gltf(glb, fps=30, weld=weld)
    _check_against(A, shared_file(f"cesium_man/{ref}"), welded=weld)


def test_buffer_uri_no_file_can_have_is_bad_input(tmp_path):
    # a mutated data URI read as a file name of 6 000 characters: ENAMETOOLONG from the
    # file system, which is the glTF's fault, not the machine's (found by the fuzzer)
    import json

    from spectramesh import io
    from spectramesh.errors import EnvironmentFault, UnreadableFileError

    doc = {"asset": {"version": "2.0"}, "buffers": [{"uri": "d\x7fta" + "A" * 6000,
                                                      "byteLength": 12}],
           "bufferViews": [{"buffer": 0, "byteLength": 12}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 1,
                          "type": "VEC3"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
           "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}
    p = tmp_path / "long.gltf"
    p.write_text(json.dumps(doc))
    with pytest.raises(UnreadableFileError, match="not a file name") as e:
        io.read(p)
    assert not isinstance(e.value, EnvironmentFault)
    assert len(str(e.value)) < 400
