"""``spectramesh decode --format glb --embed-stream``: a glTF whose plain mesh is the
stream's decoded first frame and whose ``SMSH_vertex_animation`` extension carries the
stream's bytes in a buffer view (docs/gltf-extension.md)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from spectramesh import codec
from spectramesh.cli.commands import main
from spectramesh.errors import InputError
from spectramesh.io import read
from spectramesh.io.gltf import SMSH_EXTENSION, embedded_stream, write_gltf
from spectramesh.samples import synthetic

FIXTURES = Path(__file__).parent / "fixtures"


@pytest.fixture(scope="module")
def stream() -> bytes:
    V, F = synthetic.bumpy_sphere(2)
    return codec.encode(synthetic.bend_animation(V, F, frames=12), clusters=2, bases=30)


def glb_json(data: bytes) -> dict:
    assert data[:4] == b"glTF"
    n, kind = struct.unpack("<II", data[12:20])
    assert kind == 0x4E4F534A
    return json.loads(data[20:20 + n])


def test_glb_carries_the_stream_beside_the_rest_pose(tmp_path, stream):
    src = tmp_path / "clip.smsh"
    src.write_bytes(stream)
    out = tmp_path / "clip.glb"
    assert main(["-q", "decode", str(src), "-o", str(out), "--embed-stream"]) == 0
    g = glb_json(out.read_bytes())
    assert g["extensionsUsed"] == [SMSH_EXTENSION]
    assert SMSH_EXTENSION not in g.get("extensionsRequired", [])
    (prim,) = g["meshes"][0]["primitives"]
    ext = prim["extensions"][SMSH_EXTENSION]
    assert ext["restFrame"] == 0
    assert "target" not in g["bufferViews"][ext["bufferView"]]
    assert "targets" not in prim and not g.get("animations")  # no morph copies
    assert embedded_stream(out) == stream
    # what a viewer without the extension shows: the decoded first frame, same order
    dec = codec.decode(stream)
    rest = read(out)
    assert rest.n_frames == 1
    np.testing.assert_array_equal(rest.faces, dec.faces)
    np.testing.assert_array_equal(rest.vertices[0], dec.vertices[0].astype(np.float32))
    # small: the stream plus one frame (positions, indices) and the JSON
    V, T = dec.n_vertices, dec.n_faces
    assert out.stat().st_size < len(stream) + 12 * V + 12 * T + 2000


def test_gltf_json_and_stdout(tmp_path, stream, capsysbinary):
    src = tmp_path / "clip.smsh"
    src.write_bytes(stream)
    out = tmp_path / "clip.gltf"
    assert main(["-q", "decode", str(src), "-o", str(out), "--embed-stream"]) == 0
    g = json.loads(out.read_text())
    assert g["buffers"][0]["uri"].startswith("data:application/octet-stream;base64,")
    assert embedded_stream(out) == stream
    capsysbinary.readouterr()
    assert main(["-q", "decode", str(src), "-o", "-", "--format", "glb",
                 "--embed-stream"]) == 0
    data = capsysbinary.readouterr().out
    piped = tmp_path / "piped.glb"
    piped.write_bytes(data)
    assert embedded_stream(piped) == stream


def test_a_plain_glb_has_no_stream(tmp_path):
    out = tmp_path / "plain.glb"
    assert main(["-q", "decode", str(FIXTURES / "v1_1_auto.smsh"), "-o", str(out)]) == 0
    assert embedded_stream(out) is None
    assert "extensionsUsed" not in glb_json(out.read_bytes())


@pytest.mark.parametrize("extra", [["-o", "{tmp}/x.npz"], ["-o", "{tmp}/x.glb", "--frames",
                                   "2:4"], ["-o", "{tmp}/x.obj"]])
def test_embed_stream_refuses_what_it_cannot_write(tmp_path, capsys, extra):
    args = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    code = main(["decode", str(FIXTURES / "v1_1_auto.smsh"), *args, "--embed-stream"])
    assert code == 2
    assert "--embed-stream" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_writer_wants_the_rest_pose_alone(tmp_path, stream):
    anim = codec.decode(stream)
    with pytest.raises(InputError, match="one frame"):
        write_gltf(tmp_path / "x.glb", anim, embed_stream=stream)
