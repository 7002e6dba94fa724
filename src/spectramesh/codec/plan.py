"""The plan of an encode: the input prepared once for any plan (centred, its rigid motion
found, the faces as the decoder will have them), the :class:`Plan` (one tool for every
cluster and its settings, fixed or chosen by rate control), and the pose clustering with
its key-frames."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..animation import Animation
from ..cluster import keyframes as choose_keyframes
from ..coding.connectivity import encode_connectivity, encode_connectivity_any_order
from ..coding.keyframes import Traversal, coding_order
from ..coding.motion import encode_motion
from ..coding.trajectory import Layout
from ..geometry.rigid import align_frames, rigid_alignment
from .components import code_keyframes
from .params import (
    DEFAULT_COEF_STEP,
    DEFAULT_KEYFRAME_BITS,
    DEFAULT_PCA_STEP,
    TOOL_NAMES,
    ClusterTool,
    EncodeParams,
    default_bases,
    default_clusters,
)


def pca_layout(layout: str, tool: ClusterTool) -> Layout:
    """Return the matrix layout of a trajectory tool for ``EncodeParams.layout``
    (``"auto"``: the measured better one of ``tool``)."""
    if layout == "trajectory":
        return Layout.TRAJECTORY
    if layout == "shape":
        return Layout.SHAPE
    # measured (cesium_man, chicken_crossing): trajectories are the better layout of the
    # vertex domain (a rigid part is rank 4), shapes slightly of the spectral domain
    return Layout.TRAJECTORY if tool == ClusterTool.VERTEX_PCA else Layout.SHAPE


@dataclass(frozen=True)
class Plan:
    """Everything the encoder decides: one tool for every cluster, and its settings.

    Attributes
    ----------
    tool : ClusterTool
    clusters : int
        Pose clusters J.
    bases : int or None
        Basis size K of the spectral tools.
    step : float
        PREDICTIVE: the relative coefficient step; trajectory tools: the step relative
        to the bounding-box diagonal.
    rank : int or None
        Components of the trajectory tools (None: from the step).
    layout : Layout or None
        Matrix layout of the trajectory tools.
    keyframe_bits : int
        Key-frame quantisation bits (spectral tools).
    align : bool
        Whether the rigid motion of each frame is removed first.
    """

    tool: ClusterTool
    clusters: int
    bases: int | None
    step: float
    rank: int | None = None
    layout: Layout | None = None
    keyframe_bits: int = DEFAULT_KEYFRAME_BITS
    align: bool = True

    def describe(self) -> dict:
        """JSON-ready summary."""
        d = {"tool": self.tool.name.lower(), "clusters": self.clusters, "step": self.step,
             "align": self.align}
        if self.tool.spectral:
            d.update(bases=self.bases, keyframe_bits=self.keyframe_bits)
        if self.tool != ClusterTool.PREDICTIVE:
            d.update(rank=self.rank, layout=None if self.layout is None else
                     self.layout.name.lower())
        return d


@dataclass
class Prepared:
    """The input made ready for any plan: centred, its motion found (not yet coded).

    Attributes
    ----------
    X : (F, V, 3) float64
        The input positions relative to ``origin``.
    F : (T, 3) int64
        The faces exactly as the decoder will have them (the caller's, or with
        ``any_face_order`` the connectivity coder's order).
    origin : (3,) float64
    diag : float
        Bounding-box diagonal of ``X``.
    R, t : (F,3,3), (F,3)
        Each frame's rigid motion from the reference frame (unquantised).
    """

    animation: Animation
    X: np.ndarray
    F: np.ndarray
    origin: np.ndarray
    diag: float
    R: np.ndarray
    t: np.ndarray
    _motion: dict = None  # align -> (bytes, R_hat, t_hat, Y)
    _traversal: Traversal | None = None
    _conn: bytes | None = None

    @property
    def n_frames(self) -> int:
        return int(self.X.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.X.shape[1])

    def motion(self, p: EncodeParams, align: bool):
        """Return ``(motion bytes, R_hat, t_hat, Y)``: the coded motion and the frames
        aligned by exactly what the decoder undoes (identity when ``align`` is False)."""
        if self._motion is None:
            self._motion = {}
        if align not in self._motion:
            if align:
                R, t = self.R, self.t
            else:
                R = np.broadcast_to(np.eye(3), (self.n_frames, 3, 3)).copy()
                t = np.zeros((self.n_frames, 3))
            data, R_hat, t_hat = encode_motion(R, t, rot_bits=p.rot_bits,
                                               trans_step=p.trans_step * self.diag)
            Y = align_frames(self.X, R_hat, t_hat) if align else self.X
            self._motion[align] = (data, R_hat, t_hat, Y)
        return self._motion[align]

    @property
    def traversal(self) -> Traversal:
        if self._traversal is None:
            self._traversal = coding_order(self.F, self.n_vertices)
        return self._traversal

    @property
    def connectivity(self) -> bytes:
        if self._conn is None:
            self._conn = encode_connectivity(self.F, self.n_vertices)
        return self._conn


def prepare(animation: Animation, *, any_face_order: bool = False) -> Prepared:
    """Return the input centred on the reference frame, with its rigid motion found.

    With ``any_face_order`` the faces are coded first, in the connectivity coder's own
    order, and everything after works on the faces the decoder will have.
    """
    if not isinstance(animation, Animation):
        raise TypeError("encode() takes an Animation (see spectramesh.io.read)")
    X, F = animation.vertices, animation.faces
    conn = None
    if any_face_order:
        conn, F = encode_connectivity_any_order(F, animation.n_vertices)
        F = np.asarray(F, dtype=np.int64)
    # Code positions relative to the reference frame's centroid: rigid motions then rotate
    # about the mesh, and a rotation's quantisation error stays a fraction of its size
    # however far from the coordinate origin the mesh sits.
    used = np.unique(F)
    origin = X[0, used].mean(axis=0)
    X = X - origin
    lo, hi = X.min(axis=(0, 1)), X.max(axis=(0, 1))
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    R, t = rigid_alignment(X, X[0])
    return Prepared(animation, X, F, origin, diag, R, t, _conn=conn)


def fixed_plan(prep: Prepared, p: EncodeParams) -> Plan:
    """Return the plan of explicit parameters (no rate control)."""
    nf, n = prep.n_frames, prep.n_vertices
    tool = ClusterTool.PREDICTIVE if p.tool == "auto" else TOOL_NAMES[p.tool]
    if tool == ClusterTool.PREDICTIVE:
        J = default_clusters(nf) if p.clusters is None else int(p.clusters)
        step = DEFAULT_COEF_STEP if p.coef_step is None else float(p.coef_step)
    else:
        J = 1 if p.clusters is None else int(p.clusters)
        step = DEFAULT_PCA_STEP if p.pca_step is None else float(p.pca_step)
    K = (default_bases(n) if p.bases is None else int(p.bases)) if tool.spectral else None
    layout = None if tool == ClusterTool.PREDICTIVE else pca_layout(p.layout, tool)
    bits = DEFAULT_KEYFRAME_BITS if p.keyframe_bits is None else int(p.keyframe_bits)
    return Plan(tool, J, K, step, None if p.rank is None else int(p.rank), layout, bits,
                True if p.align is None else bool(p.align))


def cluster_key(clustering, j: int, keyframe: str) -> int:
    """The frame that is cluster ``j``'s key-frame, or -1 (``keyframe="average"``: the
    key-frame is no frame of the animation, and every frame is coded)."""
    return int(clustering.medoids[j]) if keyframe == "medoid" else -1


def cluster_keyframes(Y: np.ndarray, F: np.ndarray, clustering, keyframe: str, bits: int, *,
                      warn=None):
    """Choose each cluster's key-frame (``keyframe``: ``"medoid"`` or ``"average"``) and
    code them; return ``(bits, KEYFRAMES payload, decoded key-frames (J, V, 3))`` as
    :func:`~spectramesh.codec.components.code_keyframes` (which ``warn`` goes to)."""
    keys = choose_keyframes(Y, F, clustering, method=keyframe)
    return code_keyframes(keys, F, bits, warn=warn)
