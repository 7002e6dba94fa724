"""Fuzz targets for the animation readers: ``.npz``, OBJ (one file and ``.tar``), PC2,
MDD, glTF (``.glb``, ``.gltf``) and USD (``.usda``, ``.usdc``); driven by
:mod:`spectramesh.fuzz` beside the ``.smsh`` decoder.

The contract: whatever the bytes, :func:`spectramesh.io.read` returns a valid
:class:`~spectramesh.animation.Animation` (finite positions, faces within range: its
constructor checks) or raises an :class:`~spectramesh.errors.InputError` whose message
never suggests loading the file unsafely (``allow_pickle``, "unsafe", ``pickle.load``);
never another exception, never a hang, never an allocation the bytes do not justify.

Seeds are small files written by spectramesh's own writers (and the bundled, skinned
Khronos Fox for glTF, and hand-written OBJ with polygons, negative indices and comments).
Mutations are the byte-level ones of the stream fuzzer plus, per format, changes that get
past the first checks: numbers and lines of text formats (OBJ, ``.gltf`` JSON, ``.usda``),
JSON values of glTF (``.glb`` re-packed with correct chunk lengths), ``.npy`` headers and
members of ``.npz`` archives re-zipped with correct CRCs (including an array of pickled
Python objects), header fields of point caches, members of tar archives.
"""

from __future__ import annotations

import ast
import contextlib
import io as _io
import json
import re
import shutil
import struct
import tarfile
import tempfile
import warnings
import zipfile
from pathlib import Path

import numpy as np

from .. import io
from ..animation import Animation
from ..errors import EnvironmentFault, InputError
from ..io.usd import USD_MEMORY_PER_BYTE
from ..samples import sample_path, synthetic
from .mutators import mutate_payload
from .outcomes import NUMBERS

__all__ = ["READER_TARGETS", "UNSAFE_HINTS", "check_reader", "mutate_file", "seed_files"]

#: target name -> file suffix
READER_TARGETS = {"npz": ".npz", "obj": ".obj", "objtar": ".tar", "pc2": ".pc2",
                  "mdd": ".mdd", "glb": ".glb", "gltf": ".gltf", "usda": ".usda",
                  "usdc": ".usdc"}

#: Phrases no refusal may contain: advice to load a file in a way that can run code.
UNSAFE_HINTS = ("allow_pickle", "unsafe", "pickle.load", "allow-pickle", "trust the file")

_TEXT = {"obj", "gltf", "usda"}
_NUMBER = re.compile(rb"-?\d+(\.\d*)?([eE][-+]?\d+)?")
_INTERESTING_TOKENS = (b"0", b"-0", b"1", b"-1", b"2", b"3", b"-2", b"nan", b"inf", b"-inf",
                       b"1e308", b"-1e308", b"1e-320", b"2147483647", b"2147483648",
                       b"4294967296", b"-2147483649", b"9223372036854775808", b"1e30",
                       b"65536", b"1000000000", b"0.5", b"", b"x", b"1.5e", b"00", b"1//2")
_OBJ_LINES = (b"f 1 2 3", b"f -1 -2 -3", b"f 0 0 0", b"f 1 1 1", b"f 1 2", b"f 1 2 3 4 5 6",
              b"f 1/1/1 2/2/2 3/3/3", b"f 99999999 1 2", b"v nan 0 0", b"v 1e308 1e308 1",
              b"v 1 2", b"v 1 2 3 4", b"vt 0 0", b"vn 0 0 1", b"o other", b"g", b"usemtl x",
              b"s off", b"l 1 2", b"p 1", b"#", b"\\", b"v", b"f", b"\x00", b"mtllib x.mtl")
_JSON_VALUES = (0, 1, -1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 5120, 5121, 5122, 5123, 5125, 5126,
                34962, 34963, 2**31, 2**32, 2**53, 10**12, -(2**31), 0.5, 1e308, -1e308,
                None, True, False, "", "SCALAR", "VEC2", "VEC3", "VEC4", "MAT4", "LINEAR",
                "STEP", "CUBICSPLINE", "translation", "rotation", "scale", "weights",
                "x.bin", "/etc/passwd", "../x.bin", "data:application/octet-stream;base64,",
                "http://example.com/x.bin", [], {}, [0], [1e308, 0, 0], [-1])
_NPY_DESCR = ("<f8", "<f4", ">f8", "<f2", "<i8", "<i4", "<u1", "|b1", "<c16", "|O", "|V8",
              "<U4", "|S3", "<M8[s]", "[('a', '<f8')]")


# --------------------------------------------------------------------------- seeds


def _hand_obj() -> list[bytes]:
    return [
        b"# polygons, relative indices, comments\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        b"v 0.5 0.5 1\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -5 -4 -1\n"
        b"f 2 3 5\ng part\nf 3 4 5\nf 4 1 5\n",
        b"o tri\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    ]


def seed_files() -> dict[str, list[bytes]]:
    """Return valid files per reader target, made in code (about 1 s).

    PC2 and MDD seeds are of the mesh :func:`companion_mesh` gives, so that the fuzz
    worker reads them with that mesh's faces.
    """
    V, F = synthetic.icosphere(1)
    anims = [synthetic.bend_animation(V, F, frames=4)]
    a = synthetic.bend_animation(V, F, frames=3, seed=1)
    anims.append(Animation(a.vertices, a.faces, times=np.arange(3) / 24.0, fps=24.0,
                           name="seed"))
    G, T = synthetic.grid(4, 3)
    anims.append(synthetic.bend_animation(G, T, frames=2))
    out: dict[str, list[bytes]] = {t: [] for t in READER_TARGETS}
    with tempfile.TemporaryDirectory(prefix="spectramesh-fuzz-seeds-") as tmp:
        d = Path(tmp)
        for i, anim in enumerate(anims):
            for target, suffix in READER_TARGETS.items():
                if target in ("pc2", "mdd") and anim.n_vertices != len(V):
                    continue
                one = Animation(anim.vertices[:1], anim.faces) if target == "obj" else anim
                path = d / f"s{i}{suffix}"
                io.write(path, one)
                out[target].append(path.read_bytes())
        np.savez(d / "plain.npz", vertices=anims[0].vertices, faces=anims[0].faces)
        out["npz"].append((d / "plain.npz").read_bytes())
    out["obj"] += _hand_obj()
    try:
        out["glb"].append(Path(sample_path()).read_bytes())  # skinned, three clips
    except Exception:  # noqa: BLE001 - the sample is optional for the fuzzer
        pass
    return out


def companion_mesh() -> bytes:
    """The OBJ whose faces the PC2 and MDD cases are read with."""
    V, F = synthetic.icosphere(1)
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    return ("\n".join(lines) + "\n").encode()


# --------------------------------------------------------------------------- mutations


def _mutate_text(b: bytes, rng: np.random.Generator) -> bytes:
    op = int(rng.integers(5))
    if op <= 1:  # a number becomes an interesting token
        spans = [m.span() for m in _NUMBER.finditer(b)]
        if spans:
            s, e = spans[int(rng.integers(len(spans)))]
            tok = _INTERESTING_TOKENS[int(rng.integers(len(_INTERESTING_TOKENS)))]
            return b[:s] + tok + b[e:]
    lines = b.split(b"\n")
    i = int(rng.integers(len(lines)))
    if op == 2:
        lines.insert(i, lines[int(rng.integers(len(lines)))])
    elif op == 3 and len(lines) > 1:
        del lines[i]
    else:
        lines.insert(i, _OBJ_LINES[int(rng.integers(len(_OBJ_LINES)))])
    return b"\n".join(lines)


def _paths(obj, prefix=()):
    """Every (path, value) of a JSON document."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


def _mutate_json(doc, rng: np.random.Generator):
    paths = [p for p, _ in _paths(doc) if p]
    if not paths:
        return doc
    path = paths[int(rng.integers(len(paths)))]
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    op = int(rng.integers(4))
    if op == 0 and isinstance(parent, dict):
        del parent[key]
    elif op == 1 and isinstance(parent, list):
        parent.append(parent[key])
    elif op == 2 and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
        parent[key] = parent[key] + int(rng.choice([-1, 1, 4, -4, 1 << 20]))
    else:
        parent[key] = _JSON_VALUES[int(rng.integers(len(_JSON_VALUES)))]
    return doc


def _glb_chunks(b: bytes):
    if len(b) < 20 or b[:4] != b"glTF":
        return None
    pos, chunks = 12, []
    while pos + 8 <= len(b):
        n, kind = struct.unpack_from("<II", b, pos)
        chunks.append([kind, bytes(b[pos + 8:pos + 8 + n])])
        pos += 8 + n
    return chunks


def _glb_pack(chunks) -> bytes:
    body = b""
    for kind, data in chunks:
        pad = (-len(data)) % 4
        data = data + (b" " if kind == 0x4E4F534A else b"\0") * pad
        body += struct.pack("<II", len(data), kind) + data
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def _mutate_gltf(b: bytes, rng: np.random.Generator, binary: bool) -> bytes:
    chunks = _glb_chunks(b) if binary else None
    text = chunks[0][1] if chunks else b
    try:
        doc = json.loads(text)
    except (ValueError, UnicodeDecodeError):
        return _mutate_text(b, rng) if not binary else b
    doc = _mutate_json(doc, rng)
    new = json.dumps(doc, allow_nan=True).encode()
    if not binary:
        return new
    chunks[0][1] = new
    if len(chunks) > 1 and rng.random() < 0.3:  # damage the binary chunk as well
        data = bytearray(chunks[1][1])
        if data:
            i = int(rng.integers(len(data)))
            data[i:i + 4] = struct.pack("<f", float(rng.choice([np.nan, np.inf, 1e30, -1e30,
                                                              0.0, 1e-40])))
            chunks[1][1] = bytes(data)
    return _glb_pack(chunks)


def _npy(arr_header: dict, payload: bytes) -> bytes:
    head = repr(arr_header).encode()
    pad = (-(10 + len(head) + 1)) % 64
    head = head + b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(head)) + head + payload


def _pickled_member() -> bytes:
    buf = _io.BytesIO()
    np.save(buf, np.array([{"x": 1}, None], dtype=object), allow_pickle=True)
    return buf.getvalue()


def _mutate_npz(b: bytes, rng: np.random.Generator) -> bytes:
    try:
        with zipfile.ZipFile(_io.BytesIO(b)) as z:
            members = [(i.filename, z.read(i)) for i in z.infolist()]
    except Exception:  # noqa: BLE001 - not a zip any more: bytes only
        return b
    if not members:
        return b
    i = int(rng.integers(len(members)))
    name, data = members[i]
    op = int(rng.integers(6))
    if op == 0 and data.startswith(b"\x93NUMPY"):  # the .npy header
        hlen = struct.unpack_from("<H", data, 8)[0] if data[6] == 1 else \
            struct.unpack_from("<I", data, 8)[0]
        start = 10 if data[6] == 1 else 12
        try:
            hdr = ast.literal_eval(data[start:start + hlen].decode("latin1"))
            payload = data[start + hlen:]
            which = int(rng.integers(3))
            if which == 0:
                hdr["descr"] = _NPY_DESCR[int(rng.integers(len(_NPY_DESCR)))]
            elif which == 1:
                shape = list(hdr.get("shape", ()))
                choice = [0, 1, 2, 3, 4, 1 << 31, 1 << 40, -1]
                if shape and rng.random() < 0.7:
                    shape[int(rng.integers(len(shape)))] = int(rng.choice(choice))
                else:
                    shape.append(int(rng.choice(choice)))
                hdr["shape"] = tuple(shape)
            else:
                hdr["fortran_order"] = not hdr.get("fortran_order", False)
            data = _npy(hdr, payload)
        except Exception:  # noqa: BLE001
            pass
    elif op == 1:  # an array of pickled objects where a number array was
        data = _pickled_member()
    elif op == 2:
        del members[i]
        data = None
    elif op == 3:
        name = name.replace("vertices", "faces") if "vertices" in name else "vertices.npy"
    else:  # damage the member's bytes; the zip's CRC is recomputed below
        data = mutate_payload(data, rng, [])
    if data is not None:
        members[i] = (name, data)
    out = _io.BytesIO()
    with warnings.catch_warnings(), zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as z:
        warnings.simplefilter("ignore")  # duplicate member names are a mutation here
        for n, d in members:
            z.writestr(n, d)
    return out.getvalue()


def _mutate_cache(b: bytes, rng: np.random.Generator, target: str) -> bytes:
    b = bytearray(b)
    if target == "pc2" and len(b) >= 32:
        fields = [(12, "<i"), (16, "<i"), (20, "<f"), (24, "<f"), (28, "<i")]
    elif target == "mdd" and len(b) >= 8:
        fields = [(0, ">i"), (4, ">i"), (8, ">f")]
    else:
        return bytes(b)
    fields = [(o, f) for o, f in fields if o + 4 <= len(b)]
    off, fmt = fields[int(rng.integers(len(fields)))]
    if fmt.endswith("i"):
        v = int(rng.choice([0, 1, -1, 2, 41, 42, 43, 1 << 30, -(1 << 31), (1 << 31) - 1]))
    else:
        v = float(rng.choice([0.0, -1.0, 1e-30, 1e30, np.nan, np.inf, -np.inf, 3.4e38]))
    struct.pack_into(fmt, b, off, v)
    return bytes(b)


def _mutate_tar(b: bytes, rng: np.random.Generator) -> bytes:
    try:
        with tarfile.open(fileobj=_io.BytesIO(b), mode="r:") as t:
            members = [(m, t.extractfile(m).read() if m.isfile() else None)
                       for m in t.getmembers()]
    except Exception:  # noqa: BLE001
        return b
    files = [i for i, (m, d) in enumerate(members) if d is not None]
    if not files:
        return b
    i = files[int(rng.integers(len(files)))]
    m, d = members[i]
    op = int(rng.integers(4))
    if op <= 1:
        d = _mutate_text(d, rng)
    elif op == 2:
        m.name = rng.choice(["../evil.obj", "/abs.obj", "x/frame_0001.obj", "a.txt",
                             m.name + ".obj"])
    else:
        members.append((tarfile.TarInfo(m.name), d))
    members[i] = (m, d)
    out = _io.BytesIO()
    with tarfile.open(fileobj=out, mode="w", format=tarfile.PAX_FORMAT) as t:
        for m, d in members:
            if d is None:
                t.addfile(m)
            else:
                m.size = len(d)
                t.addfile(m, _io.BytesIO(d))
    return out.getvalue()


def mutate_file(data: bytes, target: str, rng: np.random.Generator,
                donors: list[bytes]) -> tuple[bytes, str]:
    """Return a damaged copy of a ``target`` file and the strategy that made it
    (``"format"``: format-aware, ``"bytes"``: the stream fuzzer's byte changes)."""
    out = data
    for _ in range(int(rng.choice([1, 1, 2, 3]))):
        if rng.random() < 0.35:
            out = mutate_payload(out, rng, donors)
            strategy = "bytes"
            continue
        strategy = "format"
        if target in ("glb", "gltf"):
            out = _mutate_gltf(out, rng, binary=target == "glb")
        elif target in _TEXT:
            out = _mutate_text(out, rng)
        elif target == "npz":
            out = _mutate_npz(out, rng)
        elif target in ("pc2", "mdd"):
            out = _mutate_cache(out, rng, target)
        elif target == "objtar":
            out = _mutate_tar(out, rng)
        else:  # usdc: a binary crate file; its own structure is USD's to check
            out = mutate_payload(out, rng, donors)
            strategy = "bytes"
    return out, strategy


# --------------------------------------------------------------------------- one case


class ReaderWorkspace:
    """A private folder in which the worker writes each case (and the PC2/MDD mesh)."""

    def __init__(self):
        base = "/dev/shm" if Path("/dev/shm").is_dir() else None
        self.dir = Path(tempfile.mkdtemp(prefix="spectramesh-fuzz-", dir=base))
        self.mesh = self.dir / "companion.obj"
        self.mesh.write_bytes(companion_mesh())

    def path(self, target: str) -> Path:
        return self.dir / f"case{READER_TARGETS[target]}"

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


@contextlib.contextmanager
def _nothing():
    yield


@contextlib.contextmanager
def _usd_memory_cap(size: int):
    """The isolated USD reader's memory allowance, here in the worker: the address space
    now plus what spectramesh.io.usd grants beyond usd-core's own import, for one read."""
    try:
        import resource  # defers resource: POSIX only

        with open("/proc/self/status") as fh:
            vm = next(int(line.split()[1]) << 10 for line in fh if line.startswith("VmSize:"))
    except (ImportError, OSError, StopIteration, ValueError):
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = vm + (512 << 20) + USD_MEMORY_PER_BYTE * size
    if soft != resource.RLIM_INFINITY:
        cap = min(cap, soft)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def check_reader(data: bytes, target: str, ws: ReaderWorkspace):
    """Read ``data`` as a ``target`` file as the contract demands; return
    ``(outcome, signature, deep)``, outcome ``"ok"``, an InputError subclass's name, or
    ``"FAIL"`` (raised as an AssertionError with the reason, for the caller to record)."""
    path = ws.path(target)
    path.write_bytes(data)
    opts = {}
    if target in ("pc2", "mdd"):
        opts["mesh"] = ws.mesh
    elif target in ("glb", "gltf") and data[-1:] and data[-1] & 1:
        opts["weld"] = True  # the welding path too, on half the cases
    elif target in ("usda", "usdc"):
        # This worker is the isolation: a crash of usd-core here is recorded as a
        # failure (the default isolated reader turns it into an UnreadableFileError).
        opts["isolate"] = False
    try:
        with _usd_memory_cap(len(data)) if target in ("usda", "usdc") else _nothing():
            anim = io.read(path, **opts)
    except EnvironmentFault as exc:  # nothing in the environment fails here: a bug
        raise AssertionError(f"EnvironmentFault from a {target} reader: {exc}") from exc
    except InputError as exc:
        msg = str(exc)
        low = msg.lower()
        for hint in UNSAFE_HINTS:
            if hint in low:
                raise AssertionError(f"refusal suggests unsafe loading ({hint!r}): {msg}") from exc
        if not msg.strip():
            raise AssertionError(f"{type(exc).__name__} without a message") from exc
        msg = msg.replace(str(path), "<file>").replace(str(ws.dir), "<dir>")
        sig = f"{type(exc).__name__}|{target}|{NUMBERS.sub('#', msg)[:120]}"
        first = any(s in low for s in ("not a", "no such", "magic", "truncated", "not utf"))
        return type(exc).__name__, sig, not first
    X = anim.vertices
    if not np.isfinite(X).all() or anim.faces.min() < 0 or anim.faces.max() >= X.shape[1]:
        raise AssertionError(f"the {target} reader returned non-finite vertices or bad faces")
    return "ok", f"ok|{target}", True
