"""The Blender side of the add-on: File > Import/Export > spectramesh (.smsh), the
add-on's preferences, and the job runner that keeps Blender responsive meanwhile.

An import runs ``spectramesh decode STREAM -o decoded.npz`` and builds a mesh object
whose vertices and faces are the stream's, in its order, animated by a Mesh Cache
modifier playing a ``.pc2`` point cache written beside the stream. An export samples
the evaluated mesh over the scene's frame range, writes it as ``.npz`` and runs
``spectramesh encode``. Failures of the command are reported, never raised.
"""

from __future__ import annotations

import os
import shlex
import shutil
import tempfile
import time
import traceback
from array import array
from typing import NamedTuple

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper, axis_conversion, orientation_helper

from . import files, runner
from .runner import CommandError

ADDON = __package__


class Step(NamedTuple):
    """What a job reports after each piece of work."""

    fraction: float  # of the whole job, 0..1
    text: str
    wait: bool = False  # True: waiting on the command; come back later


# --------------------------------------------------------------------------- the command


def command_setting(context) -> str:
    """Return the command path set in the add-on preferences ('' when unset)."""
    addon = context.preferences.addons.get(ADDON)
    return addon.preferences.command if addon else ""


def find_command(context) -> str:
    """Return the spectramesh executable (preferences, else PATH); raise CommandError."""
    return runner.find_command(bpy.path.abspath(command_setting(context)))


_HELP: dict[tuple[str, float], dict[str, str]] = {}


def encode_options(command: str) -> dict[str, str]:
    """Return ``{option: help}`` of ``spectramesh encode --help``, cached per executable."""
    try:
        key = (command, os.path.getmtime(command))
    except OSError:
        key = (command, 0.0)
    if key not in _HELP:
        _HELP[key] = {}  # also when it fails: the dialog's redraws must not rerun it
        _HELP[key] = runner.help_options(runner.run_text(command, ["encode", "--help"]))
    return _HELP[key]


# Blender shows enum items by reference: Python must keep the strings alive.
_TARGET_ITEMS: list[tuple[str, str, str]] = []


def _target_items(self, context):
    try:
        options = encode_options(find_command(context))
    except CommandError:
        options = {}
    items = [("NONE", "None", "No quality target: the stream follows the settings below")]
    for option, text in runner.quality_targets(options):
        name = option[len("--target-"):]
        items.append((name, name.upper(), f"{option}: {text}" if text else option))
    _TARGET_ITEMS[:] = items
    return _TARGET_ITEMS


# The share of each step of the command's work (the status line's step names).
DECODE_STEPS = {"read": (0.0, 0.05), "decode": (0.05, 0.9), "write": (0.9, 1.0)}
ENCODE_STEPS = {"read": (0.0, 0.05), "encode": (0.05, 0.95), "write": (0.95, 1.0)}


def progress_flag(command: str) -> list[str]:
    """Return ``["--progress"]`` when the command can draw its status line into a pipe
    (spectramesh draws it only on a terminal otherwise), else ``[]``."""
    try:
        return ["--progress"] if "--progress" in encode_options(command) else []
    except CommandError:
        return []  # the command's own run will say what is wrong


def _follow(run: runner.Run, lo: float, hi: float, text: str, steps: dict):
    """Yield Steps while ``run`` is running, its progress mapped onto ``lo..hi``."""
    while run.poll():
        detail = run.status.describe() if run.status is not None else "starting"
        seconds = time.monotonic() - run.started
        yield Step(lo + (hi - lo) * run.fraction(steps),
                   f"{text}: {detail} ({seconds:.0f} s)", wait=True)


# --------------------------------------------------------------------------- job runner


class _Job:
    """Run a generator of :class:`Step` (its return value: the message of success).

    With a window, the steps run from a timer: the status bar says what is being done,
    the cursor shows the percentage, Esc cancels. Without one (``blender -b``, scripts),
    they run to the end at once. A :class:`CommandError` becomes an error report.
    """

    _steps = None
    _timer = None

    def run_steps(self, context, steps):
        self._steps = steps
        if bpy.app.background or context.window is None or self._is_redo(context):
            return self._run_blocking()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        self._show(context, Step(0.0, "starting"))
        return {"RUNNING_MODAL"}

    def _is_redo(self, context) -> bool:
        """Return True when Adjust Last Operation re-runs this operator: Blender then
        executes the registered operator itself, which a modal handler must not take
        over. (``Operator.is_repeat()`` only says that the previous one had this type.)"""
        me = self.as_pointer()
        return any(op.as_pointer() == me for op in context.window_manager.operators)

    def _run_blocking(self):
        shown = -1
        while True:
            try:
                step = next(self._steps)
            except StopIteration as done:
                return self._finished(done.value)
            except CommandError as exc:
                return self._failed(str(exc))
            except Exception as exc:  # a bug of the add-on: say so, details on the console
                return self._crashed(exc)
            decile = int(10 * step.fraction)
            if decile != shown:
                print(f"spectramesh: {step.text} ({100 * step.fraction:.0f} %)", flush=True)
                shown = decile
            if step.wait:
                time.sleep(0.05)

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self._steps.close()  # runs the job's clean-up: stops the command, removes files
            self._end(context)
            self.report({"WARNING"}, "spectramesh: cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        deadline = time.monotonic() + 0.05  # keep the interface responsive
        try:
            while True:
                step = next(self._steps)
                if step.wait or time.monotonic() > deadline:
                    break
        except StopIteration as done:
            self._end(context)
            return self._finished(done.value)
        except CommandError as exc:
            self._end(context)
            return self._failed(str(exc))
        except Exception as exc:
            self._end(context)
            return self._crashed(exc)
        self._show(context, step)
        return {"PASS_THROUGH"}

    def _show(self, context, step: Step) -> None:
        pct = 100.0 * step.fraction
        context.window_manager.progress_update(pct)
        if context.workspace is not None:
            context.workspace.status_text_set(
                f"spectramesh: {step.text}  {pct:.0f} %    Esc: cancel")

    def _end(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def _finished(self, message):
        self.report({"INFO"}, message or "spectramesh: done")
        return {"FINISHED"}

    def _failed(self, message: str):
        self.report({"ERROR"}, f"spectramesh: {message}")
        return {"CANCELLED"}

    def _crashed(self, exc: Exception):
        traceback.print_exc()
        self.report({"ERROR"}, f"spectramesh add-on: internal error: {type(exc).__name__}: "
                    f"{exc} (the system console has the details)")
        return {"CANCELLED"}


# --------------------------------------------------------------------------- import


def import_steps(filepath: str, command: str, *, forward: str, up: str, frame_start: int,
                 set_scene: bool, cache_dir: str):
    """The import job: decode, build the object, add its Mesh Cache modifier."""
    tmp = tempfile.mkdtemp(prefix="spectramesh-")
    run = None
    try:
        decoded = os.path.join(tmp, "decoded.npz")
        run = runner.Run(command, [*progress_flag(command), "decode", filepath, "-o", decoded,
                                   "--force"])
        yield from _follow(run, 0.0, 0.8, "decoding", DECODE_STEPS)
        run.finish()
        yield Step(0.8, "reading the decoded animation")
        data = files.read_npz(decoded, ("vertices", "faces", "fps", "name"))
        if "vertices" not in data or "faces" not in data:
            raise CommandError(f"{decoded}: the decoded file has no vertices or faces")
        X, F = data["vertices"], data["faces"]
        if len(X.shape) != 3 or X.shape[2] != 3 or len(F.shape) != 2 or F.shape[1] != 3:
            raise CommandError(f"unexpected decoded shapes {X.shape} and {F.shape}")
        n_frames, n_verts = X.shape[0], X.shape[1]
        stem = os.path.splitext(os.path.basename(filepath))[0]
        name = (data["name"].scalar() if "name" in data else "") or stem
        fps = float(data["fps"].scalar()) if "fps" in data else 0.0

        yield Step(0.85, "writing the point cache")
        cache = _write_cache(filepath, cache_dir, X.values, n_frames, n_verts)

        yield Step(0.95, "building the mesh")
        conv = axis_conversion(from_forward=forward, from_up=up).to_4x4()
        mesh = _mesh_from(name, X.values, n_verts, files.int32_array(F.values))
        mesh.transform(conv)  # axis swaps and sign flips: exact in float32
        obj = bpy.data.objects.new(name, mesh)
        mod = obj.modifiers.new("spectramesh", "MESH_CACHE")
        mod.cache_format = "PC2"
        mod.filepath = _blend_relative(cache)
        mod.time_mode = "FRAME"
        mod.play_mode = "SCENE"
        mod.frame_start = frame_start  # scene frame `frame_start` plays sample 0
        mod.frame_scale = 1.0
        mod.forward_axis, mod.up_axis = _cache_axes(conv)
        obj["spectramesh_stream"] = filepath

        context = bpy.context
        context.collection.objects.link(obj)
        for other in context.selected_objects:
            other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        scene = context.scene
        if set_scene:
            scene.frame_start = frame_start
            scene.frame_end = frame_start + n_frames - 1
            if fps > 0:
                scene.render.fps = max(1, round(fps))
                scene.render.fps_base = scene.render.fps / fps
            scene.frame_set(frame_start)
        rate = f" at {fps:g} fps" if fps > 0 else ""
        return (f"Imported {obj.name}: {n_frames} frames{rate}, {n_verts} vertices, "
                f"{F.shape[0]} triangles (cache {cache})")
    finally:
        if run is not None:
            run.cancel()
        shutil.rmtree(tmp, ignore_errors=True)


def _write_cache(stream: str, cache_dir: str, values, n_frames: int, n_verts: int) -> str:
    """Write the point cache as ``<stream file name>.pc2`` in ``cache_dir`` (default: the
    stream's folder); return its path. Another file of that name is never replaced."""
    folder = bpy.path.abspath(cache_dir) if cache_dir else os.path.dirname(stream)
    folder = os.path.abspath(folder or ".")
    wanted = os.path.join(folder, os.path.basename(stream) + ".pc2")
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".spectramesh-", suffix=".pc2.tmp")
        os.close(fd)
    except OSError as exc:
        raise CommandError(f"cannot write the point cache in {folder} ({exc.strerror or exc}): "
                           "choose a Cache Folder in the import options") from None
    try:
        files.write_pc2(tmp, values, n_frames, n_verts)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a cache is an ordinary file
        return files.place_beside(tmp, wanted)
    except OSError as exc:
        raise CommandError(f"cannot write the point cache {wanted}: {exc.strerror or exc}"
                           ) from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _cache_axes(conv) -> tuple[str, str]:
    """Return the Mesh Cache modifier's (forward, up) axes that apply the conversion
    ``conv`` to the cache (the modifier converts the other way round from
    ``axis_conversion``: its axes are where ``conv`` sends +Y and +Z)."""
    names = []
    for column in (1, 2):
        v = [conv[row][column] for row in range(3)]
        i = max(range(3), key=lambda k: abs(v[k]))
        names.append(("POS_" if v[i] > 0 else "NEG_") + "XYZ"[i])
    return names[0], names[1]


def _blend_relative(path: str) -> str:
    """Return ``path`` relative to the saved .blend file (``//...``), else absolute."""
    if bpy.data.filepath:
        try:
            return bpy.path.relpath(path)
        except ValueError:  # another drive (Windows)
            pass
    return path


def _mesh_from(name: str, values, n_verts: int, faces) -> bpy.types.Mesh:
    """Return a mesh with frame 0 of ``values`` as its vertices, in order, and ``faces``."""
    n_tris = len(faces) // 3
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(n_verts)
    mesh.vertices.foreach_set("co", array("f", files.float32_bytes(values, 0, 3 * n_verts)))
    mesh.loops.add(3 * n_tris)
    mesh.loops.foreach_set("vertex_index", faces)
    mesh.polygons.add(n_tris)
    mesh.polygons.foreach_set("loop_start", array("i", range(0, 3 * n_tris, 3)))
    try:
        mesh.polygons.foreach_set("loop_total", array("i", [3]) * n_tris)
    except (AttributeError, TypeError, RuntimeError):
        pass  # read-only in later Blender versions: sizes follow from loop_start
    mesh.update(calc_edges=True)
    return mesh


@orientation_helper(axis_forward="-Z", axis_up="Y")
class IMPORT_SCENE_OT_smsh(bpy.types.Operator, ImportHelper, _Job):
    """Import a spectramesh stream as a mesh animated by a Mesh Cache modifier"""

    bl_idname = "import_scene.smsh"
    bl_label = "Import spectramesh"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filename_ext = ".smsh"
    filter_glob: StringProperty(default="*.smsh", options={"HIDDEN"})
    frame_start: IntProperty(
        name="Start Frame", default=1,
        description="Scene frame of the stream's first frame")
    set_scene: BoolProperty(
        name="Set Scene Frames and Rate", default=True,
        description="Set the scene's frame range to the stream's frames and its frame rate "
        "to the stream's")
    cache_dir: StringProperty(
        name="Cache Folder", subtype="DIR_PATH", default="",
        description="Where to write the point cache the Mesh Cache modifier plays "
        "(empty: beside the stream, as <stream>.smsh.pc2)")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "axis_forward")
        layout.prop(self, "axis_up")
        layout.prop(self, "frame_start")
        layout.prop(self, "set_scene")
        layout.prop(self, "cache_dir")

    def execute(self, context):
        try:
            command = find_command(context)
        except CommandError as exc:
            return self._failed(str(exc))
        if self.axis_forward[-1] == self.axis_up[-1]:
            return self._failed("Forward and Up must be different axes")
        steps = import_steps(self.filepath, command, forward=self.axis_forward,
                             up=self.axis_up, frame_start=self.frame_start,
                             set_scene=self.set_scene, cache_dir=self.cache_dir)
        return self.run_steps(context, steps)


# --------------------------------------------------------------------------- export


def export_steps(obj, filepath: str, command: str, args: list[str], conv, world: bool):
    """The export job: sample the evaluated mesh over the scene's frames, then encode."""
    scene = bpy.context.scene
    first, last = scene.frame_start, scene.frame_end
    saved = scene.frame_current, scene.frame_subframe
    tmp = tempfile.mkdtemp(prefix="spectramesh-")
    run = None
    try:
        positions = array("f")
        reference = faces = None
        for i, frame in enumerate(range(first, last + 1)):
            scene.frame_set(frame)
            evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
            mesh = evaluated.to_mesh()
            try:
                topology = _topology(mesh)
                if reference is None:
                    reference, faces = (frame, topology), _triangles(mesh)
                    if not faces:
                        raise CommandError(f"'{obj.name}' has no faces at frame {frame}")
                elif topology != reference[1]:
                    raise CommandError(_topology_message(obj, reference, frame, topology))
                mesh.transform(conv @ evaluated.matrix_world if world else conv)
                co = array("f", bytes(12 * len(mesh.vertices)))
                mesh.vertices.foreach_get("co", co)
                positions.extend(co)
            finally:
                evaluated.to_mesh_clear()
            yield Step(0.3 * (i + 1) / (last - first + 1), f"reading frame {frame}")
        n_frames, n_verts = last - first + 1, reference[1][0]
        fps = scene.render.fps / scene.render.fps_base
        exchange = os.path.join(tmp, "export.npz")
        files.write_npz(exchange, {
            "vertices": files.Array(positions, (n_frames, n_verts, 3)),
            "faces": files.Array(faces, (len(faces) // 3, 3)),
            "fps": files.Array(array("d", [fps]), ()),
            "name": files.Array(obj.name, ()),
        })
        run = runner.Run(command, [*progress_flag(command), "encode", exchange, "-o", filepath,
                                   "--force", *args])
        yield from _follow(run, 0.3, 1.0, "encoding", ENCODE_STEPS)
        summary = run.finish()
        return f"Exported {obj.name}: {summary}" if summary else f"Exported {obj.name}"
    finally:
        if run is not None:
            run.cancel()
        scene.frame_set(saved[0], subframe=saved[1])
        shutil.rmtree(tmp, ignore_errors=True)


def _topology(mesh) -> tuple[int, bytes, bytes]:
    """Return what must stay constant over the frames: the vertex count, the polygon
    sizes and the vertex indices of the polygons' corners."""
    sizes = array("i", bytes(4 * len(mesh.polygons)))
    mesh.polygons.foreach_get("loop_total", sizes)
    corners = array("i", bytes(4 * len(mesh.loops)))
    mesh.loops.foreach_get("vertex_index", corners)
    return len(mesh.vertices), sizes.tobytes(), corners.tobytes()


def _triangles(mesh) -> array:
    """Return the triangles of ``mesh`` (polygons split as Blender splits them), flat."""
    mesh.calc_loop_triangles()
    tris = array("i", bytes(12 * len(mesh.loop_triangles)))
    mesh.loop_triangles.foreach_get("vertices", tris)
    return tris


def _topology_message(obj, reference, frame: int, topology) -> str:
    (f0, (v0, s0, _)), (v1, s1, _) = reference, topology
    p0, p1 = len(s0) // 4, len(s1) // 4
    if (v0, p0) != (v1, p1):
        change = (f"frame {f0} has {v0} vertices and {p0} faces, frame {frame} has {v1} "
                  f"vertices and {p1} faces")
    else:
        change = f"frame {frame} connects its {v1} vertices differently from frame {f0}"
    mods = [m.name for m in obj.modifiers if m.show_viewport]
    hint = (f"; disable or apply the modifiers that change it ({', '.join(mods)})" if mods
            else "")
    return (f"'{obj.name}' changes topology over time: {change}. A spectramesh stream has "
            f"one connectivity for all frames{hint}")


# The export settings and the encode options they set.
_OPTIONS = {"tool": "--tool", "rank": "--rank", "pca_step": "--pca-step",
            "clusters": "--clusters", "bases": "--bases", "keyframe": "--keyframe",
            "keyframe_bits": "--keyframe-bits", "coef_step": "--coef-step"}


def _listed_options(context) -> dict[str, str] | None:
    """Return the options of the command's ``encode --help``, or None when unknown (then
    every setting is shown, and the command's run says what it rejects)."""
    try:
        return encode_options(find_command(context)) or None
    except CommandError:
        return None


def export_object(context):
    """Return the mesh object to export: the active one when selected, else the one
    selected mesh object; raise CommandError otherwise."""
    active = context.active_object
    if active is not None and active.type == "MESH" and active.select_get():
        return active
    meshes = [o for o in context.selected_objects if o.type == "MESH"]
    if len(meshes) == 1:
        return meshes[0]
    if not meshes:
        raise CommandError("select the mesh object to export")
    raise CommandError(f"{len(meshes)} mesh objects are selected: make the one to export "
                       "active")


@orientation_helper(axis_forward="-Z", axis_up="Y")
class EXPORT_SCENE_OT_smsh(bpy.types.Operator, ExportHelper, _Job):
    """Export the selected mesh object's animation over the scene's frame range"""

    bl_idname = "export_scene.smsh"
    bl_label = "Export spectramesh"
    bl_options = {"REGISTER", "PRESET"}

    filename_ext = ".smsh"
    filter_glob: StringProperty(default="*.smsh", options={"HIDDEN"})
    use_world_space: BoolProperty(
        name="World Space", default=True,
        description="Include the object's transform and its animation; off: the mesh's "
        "own coordinates")
    target: EnumProperty(
        name="Quality Target", items=_target_items,
        description="Rate control of spectramesh encode (the options --target-* that the "
        "installed command lists)")
    target_value: FloatProperty(
        name="Target Value", default=0.0, min=0.0, precision=4,
        description="The value of the quality target (units as spectramesh encode --help "
        "says)")
    tool: EnumProperty(
        name="Tool", default="DEFAULT",
        items=[("DEFAULT", "Default", "The command's choice"),
               ("auto", "Auto", "Try the coding tools, keep the best"),
               ("predictive", "Predictive", "Predictive spectral coefficients (format 1.0)"),
               ("spectral", "Spectral PCA", "Trajectory PCA of the spectral coefficients, "
                "with deformation transfer"),
               ("vertex", "Vertex PCA", "Trajectory PCA of the vertex positions")],
        description="Coding tool, --tool")
    rank: IntProperty(
        name="Rank", default=0, min=0,
        description="Temporal components of the trajectory tools, --rank (0: chosen)")
    pca_step: FloatProperty(
        name="PCA Step", default=0.0, min=0.0, precision=5, step=0.01,
        description="Step of the trajectory tools relative to the bounding-box diagonal, "
        "--pca-step (0: the command's default)")
    clusters: IntProperty(
        name="Clusters", default=0, min=0,
        description="Pose clusters, --clusters (0: automatic, about one per 30 frames)")
    bases: IntProperty(
        name="Bases", default=0, min=0,
        description="Manifold-harmonic bases per cluster, --bases (0: automatic, "
        "min(1000, V/3))")
    keyframe: EnumProperty(
        name="Key-frame", default="medoid",
        items=[("medoid", "Medoid", "The cluster's medoid pose"),
               ("average", "Average", "The edge-space average of the cluster's poses")],
        description="Key-frame of a cluster, --keyframe")
    keyframe_bits: IntProperty(
        name="Key-frame Bits", default=0, min=0, max=30,
        description="Quantisation bits of the key-frame positions, --keyframe-bits "
        "(0: the command's default)")
    coef_step: FloatProperty(
        name="Coefficient Step", default=0.0, min=0.0, precision=6, step=0.001,
        description="Coefficient quantisation step, --coef-step (0: the command's "
        "default). Larger: smaller stream, larger error")
    extra_args: StringProperty(
        name="Extra Arguments", default="",
        description="More arguments for spectramesh encode, as on the command line "
        "(e.g. --step-tilt 0.5)")

    def invoke(self, context, event):
        if not self.filepath:
            try:
                name = bpy.path.clean_name(export_object(context).name)
            except CommandError:
                name = ""
            if name:
                folder = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else ""
                self.filepath = os.path.join(folder, name + self.filename_ext)
        return ExportHelper.invoke(self, context, event)

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        box = layout.box()
        box.label(text="Transform")
        box.prop(self, "axis_forward")
        box.prop(self, "axis_up")
        box.prop(self, "use_world_space")
        listed = _listed_options(context)
        box = layout.box()
        box.use_property_split = False  # the sidebar is narrow: labels inside the fields
        if len(_target_items(self, context)) > 1:
            box.label(text="Rate Control")
            box.prop(self, "target", text="")
            row = box.row()
            row.enabled = self.target != "NONE"
            row.prop(self, "target_value")
            box = layout.box()
            box.use_property_split = False
        box.label(text="Codec Parameters (0: default)")
        for names in (("tool",), ("rank",), ("pca_step",), ("clusters", "bases"),
                      ("keyframe",), ("keyframe_bits",), ("coef_step",)):
            shown = [n for n in names if listed is None or _OPTIONS[n] in listed]
            if shown:
                row = box.row(align=True)
                for n in shown:
                    row.prop(self, n, expand=n == "keyframe")
        box.label(text="Extra Arguments:")
        box.prop(self, "extra_args", text="")

    def encode_args(self, command: str) -> list[str]:
        """Return the ``spectramesh encode`` options these settings ask for (a setting at
        its default adds nothing: the command's default applies)."""
        wanted = []
        if self.target != "NONE":
            if not self.target_value > 0:
                raise CommandError(f"the {self.target.upper()} target needs a Target Value "
                                   "above 0")
            wanted.append(("--target-" + self.target, repr(self.target_value)))
        for name in ("tool", "rank", "pca_step", "clusters", "bases", "keyframe",
                     "keyframe_bits", "coef_step"):
            value = getattr(self, name)
            if value and value not in ("DEFAULT", "medoid"):
                wanted.append((_OPTIONS[name], repr(value) if isinstance(value, float)
                               else str(value)))
        listed = encode_options(command)
        args = []
        for option, value in wanted:
            if option not in listed:
                raise CommandError(f"this spectramesh encode has no {option}: update "
                                   "spectramesh, or leave that setting at its default")
            args += [option, value]
        try:
            args += shlex.split(self.extra_args)
        except ValueError as exc:
            raise CommandError(f"Extra Arguments: {exc}") from None
        return args

    def execute(self, context):
        try:
            obj = export_object(context)
            command = find_command(context)
            args = self.encode_args(command)
        except CommandError as exc:
            return self._failed(str(exc))
        if self.axis_forward[-1] == self.axis_up[-1]:
            return self._failed("Forward and Up must be different axes")
        if context.scene.frame_end < context.scene.frame_start:
            return self._failed("the scene's frame range is empty")
        if obj.mode == "EDIT":
            obj.update_from_editmode()  # export what the artist sees
        conv = axis_conversion(to_forward=self.axis_forward, to_up=self.axis_up).to_4x4()
        steps = export_steps(obj, self.filepath, command, args, conv, self.use_world_space)
        return self.run_steps(context, steps)


# --------------------------------------------------------------------------- preferences


class SPECTRAMESH_OT_check_command(bpy.types.Operator):
    """Run the spectramesh command once and report its version"""

    bl_idname = "spectramesh.check_command"
    bl_label = "Check Command"

    def execute(self, context):
        try:
            command = find_command(context)
            version = runner.run_text(command, ["--version"]).strip()
            targets = runner.quality_targets(encode_options(command))
        except CommandError as exc:
            self.report({"ERROR"}, f"spectramesh: {exc}")
            return {"CANCELLED"}
        extra = (", quality targets " + " ".join(t for t, _ in targets)) if targets else ""
        self.report({"INFO"}, f"{version} ({command}){extra}")
        return {"FINISHED"}


class SpectrameshPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    command: StringProperty(
        name="spectramesh Command", subtype="FILE_PATH", default="",
        description="The spectramesh executable, or the folder that holds it (e.g. a "
        "virtual environment's bin). Empty: the first spectramesh on PATH")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "command")
        row = layout.row()
        row.operator(SPECTRAMESH_OT_check_command.bl_idname)
        row.label(text="Empty: found on PATH" if not self.command else "")


# --------------------------------------------------------------------------- registration


def _menu_import(self, context):
    self.layout.operator(IMPORT_SCENE_OT_smsh.bl_idname, text="spectramesh (.smsh)")


def _menu_export(self, context):
    self.layout.operator(EXPORT_SCENE_OT_smsh.bl_idname, text="spectramesh (.smsh)")


CLASSES = (SpectrameshPreferences, SPECTRAMESH_OT_check_command, IMPORT_SCENE_OT_smsh,
           EXPORT_SCENE_OT_smsh)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(_menu_import)
    bpy.types.TOPBAR_MT_file_export.append(_menu_export)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_export.remove(_menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(_menu_import)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
