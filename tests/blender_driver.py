"""Run inside Blender by tests/test_blender.py: ``blender -b --factory-startup --python
tests/blender_driver.py -- ACTION JSON``. It installs and enables the add-on zip, does
ACTION and writes what it saw to the JSON file named ``out``; the test compares it with
``spectramesh decode``. Only Blender's Python and the standard library here (Debian's
Blender has no numpy).

Actions: ``import`` (import a stream, dump evaluated positions at some frames),
``export`` (build an armature-deformed cylinder, export it, dump its evaluated positions),
``exports`` (export it with several option sets, report the targets offered and errors),
``topology`` (export a mesh whose Build modifier changes its topology), ``error``
(import a file the command rejects). In a window (under Xvfb), ``gui`` runs the
operators from a timer, where they go modal as from the File menu: an import, an export,
and an export cancelled by Esc (``--enable-event-simulate``).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import traceback
from array import array

import bpy

ADDON = "spectramesh_blender"


def install(zip_path: str, command: str) -> None:
    bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
    bpy.ops.preferences.addon_enable(module=ADDON)
    bpy.context.preferences.addons[ADDON].preferences.command = command


def evaluated_positions(obj, frame: int) -> list[float]:
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    co = array("f", bytes(12 * len(mesh.vertices)))
    mesh.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.tolist()


def world_positions(obj, frame: int) -> list[float]:
    """Evaluated positions with the object's world matrix applied (float64)."""
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    m = ev.matrix_world.copy()
    out = []
    for v in mesh.vertices:
        out.extend(m @ v.co)
    ev.to_mesh_clear()
    return out


def clear_scene() -> None:
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)


def do_import(args: dict) -> dict:
    clear_scene()
    bpy.ops.import_scene.smsh(filepath=args["stream"], **args.get("options", {}))
    result = describe_import(bpy.context.active_object)
    # Importing the same stream again shares the cache file instead of writing another.
    bpy.ops.import_scene.smsh(filepath=args["stream"], **args.get("options", {}))
    result["second_cache"] = bpy.context.active_object.modifiers[0].filepath
    return result


def describe_import(obj) -> dict:
    scene = bpy.context.scene
    mesh = obj.data
    faces = [list(p.vertices) for p in mesh.polygons]
    mods = [{"type": m.type, "filepath": m.filepath, "forward": m.forward_axis,
             "up": m.up_axis} for m in obj.modifiers]
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    sample = sorted({frames[0], frames[len(frames) // 2], frames[-1], *frames[1:3]})
    return {
        "name": obj.name, "frame_start": scene.frame_start, "frame_end": scene.frame_end,
        "fps": scene.render.fps / scene.render.fps_base, "faces": faces,
        "modifiers": mods, "matrix_world": [list(r) for r in obj.matrix_world],
        "positions": {str(f): evaluated_positions(obj, f) for f in sample},
        "selected": [o.name for o in bpy.context.selected_objects],
    }


def cylinder(name: str, rings: int = 9, segments: int = 12, height: float = 2.0):
    """A capped cylinder along z (quads, two n-gon caps), its base at z = 0."""
    verts, faces = [], []
    for i in range(rings):
        z = height * i / (rings - 1)
        for j in range(segments):
            a = 2 * math.pi * j / segments
            verts.append((0.3 * math.cos(a), 0.3 * math.sin(a), z))
    for i in range(rings - 1):
        for j in range(segments):
            k, n = i * segments + j, i * segments + (j + 1) % segments
            faces.append((k, n, n + segments, k + segments))
    faces.append(tuple(reversed(range(segments))))
    faces.append(tuple(range((rings - 1) * segments, rings * segments)))
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.collection.objects.link(obj)
    return obj


def rigged_cylinder(frames: int):
    """The cylinder, deformed by a two-bone armature whose upper bone swings."""
    obj = cylinder("Cylinder")
    arm_data = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", arm_data)
    bpy.context.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    lower = arm_data.edit_bones.new("lower")
    lower.head, lower.tail = (0, 0, 0), (0, 0, 1)
    upper = arm_data.edit_bones.new("upper")
    upper.head, upper.tail = (0, 0, 1), (0, 0, 2)
    upper.parent = lower
    bpy.ops.object.mode_set(mode="OBJECT")
    g_lower, g_upper = obj.vertex_groups.new(name="lower"), obj.vertex_groups.new(name="upper")
    for v in obj.data.vertices:
        w = min(1.0, max(0.0, (v.co.z - 0.6) / 0.8))  # a smooth blend around the joint
        g_lower.add([v.index], 1.0 - w, "REPLACE")
        g_upper.add([v.index], w, "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = rig
    bone = rig.pose.bones["upper"]
    bone.rotation_mode = "XYZ"
    for f in range(1, frames + 1):
        bone.rotation_euler = (1.2 * math.sin(2 * math.pi * (f - 1) / frames), 0.0, 0.0)
        bone.keyframe_insert("rotation_euler", frame=f)
    obj.location = (1.0, 2.0, 0.5)
    obj.keyframe_insert("location", frame=1)
    obj.location = (1.5, 2.0, 0.5)
    obj.keyframe_insert("location", frame=frames)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    scene.render.fps, scene.render.fps_base = 24, 1.0
    return obj


def select_only(obj) -> None:
    for o in bpy.context.selected_objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def do_export(args: dict) -> dict:
    obj = prepare_export(args)
    bpy.ops.export_scene.smsh(filepath=args["stream"], **args.get("options", {}))
    return describe_export(obj, args)


def prepare_export(args: dict):
    clear_scene()
    obj = rigged_cylinder(args.get("frames", 10))
    select_only(obj)
    bpy.context.scene.frame_set(3)
    return obj


def describe_export(obj, args: dict) -> dict:
    frames = args.get("frames", 10)
    scene = bpy.context.scene
    return {
        "frame_after": scene.frame_current,
        "faces": [list(t.vertices) for t in _loop_triangles(obj)],
        "world": [world_positions(obj, f) for f in range(1, frames + 1)],
    }


def do_exports(args: dict) -> dict:
    """Export the rigged cylinder once per entry of ``args["exports"]``; report the quality
    targets the export dialog offers and each export's error (None when it worked)."""
    obj = prepare_export(args)
    operators = sys.modules[ADDON + ".operators"]
    targets = [item[0] for item in operators._target_items(None, bpy.context)]
    errors = []
    for spec in args["exports"]:
        select_only(obj)
        outcome = _expect_failure(lambda s=spec: bpy.ops.export_scene.smsh(
            filepath=s["stream"], **s.get("options", {})))
        errors.append(outcome["error"])
    return {"targets": targets, "errors": errors, **describe_export(obj, args)}


def _loop_triangles(obj):
    obj.data.calc_loop_triangles()
    return obj.data.loop_triangles


def do_topology(args: dict) -> dict:
    clear_scene()
    obj = cylinder("Growing")
    mod = obj.modifiers.new("Build", "BUILD")
    mod.frame_start, mod.frame_duration = 1, 6
    mod.use_reverse = True  # all faces at frame 1, fewer later
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 8
    select_only(obj)
    return _expect_failure(lambda: bpy.ops.export_scene.smsh(filepath=args["stream"]))


def do_error(args: dict) -> dict:
    clear_scene()
    return _expect_failure(lambda: bpy.ops.import_scene.smsh(filepath=args["stream"]))


def _expect_failure(call) -> dict:
    try:
        call()
    except RuntimeError as exc:  # how bpy.ops hands an operator's error report to a script
        return {"error": str(exc), "objects": [o.name for o in bpy.data.objects]}
    return {"error": None}


def start_gui(args: dict) -> None:
    """In a window: run each task of ``args["tasks"]`` (``import``, ``export``, ``cancel``)
    from a timer, where the operators go modal as from the File menu; wait for each to
    end, then dump all results."""
    tasks = list(args["tasks"])
    results: dict = {}
    state: dict = {}
    ops = {"import": "IMPORT_SCENE_OT_smsh", "export": "EXPORT_SCENE_OT_smsh",
           "cancel": "EXPORT_SCENE_OT_smsh", "redo": "IMPORT_SCENE_OT_smsh"}

    def tick():
        try:
            return step()
        except Exception:
            traceback.print_exc()
            leave(1)

    def step():
        wm = bpy.context.window_manager
        win = wm.windows[0]
        task = tasks[0]
        spec = args[task]
        if "returned" not in state:
            state["before"] = last_operator(wm)
            view = next(a for a in win.screen.areas if a.type == "VIEW_3D")
            if task == "import":
                clear_scene()
                call = lambda: bpy.ops.import_scene.smsh(  # noqa: E731
                    "EXEC_DEFAULT", filepath=spec["stream"])
            elif task == "redo":  # what Adjust Last Operation does on a changed option
                last = wm.operators[-1]
                last.properties.frame_start = spec["frame_start"]
                call = lambda: bpy.ops.ed.undo_redo()  # noqa: E731
            else:
                state["obj"] = prepare_export(spec)
                call = lambda: bpy.ops.export_scene.smsh(  # noqa: E731
                    "EXEC_DEFAULT", filepath=spec["stream"], **spec.get("options", {}))
            with bpy.context.temp_override(window=win, area=view):
                state["returned"] = sorted(call())
            state["t0"] = time.monotonic()
            return 0.1
        waited = time.monotonic() - state["t0"]
        if task == "cancel" and "esc" not in state and waited > spec.get("esc_after", 0.5):
            win.event_simulate(type="ESC", value="PRESS")
            state["esc"] = waited
            return 0.1
        # A finished operator (REGISTER) becomes the last of wm.operators; a cancelled one
        # does not.
        last = last_operator(wm)
        registered = last != state["before"] and last[1] == ops[task]
        finished = registered
        if task == "cancel" and "esc" in state:
            finished = waited > state["esc"] + 1.0  # Esc was handled: the job cleaned up
        if task == "redo":
            finished = True  # a redo runs to its end inside the call
        if not finished and waited < 120:
            return 0.1
        result = {"returned": state["returned"], "finished": finished, "waited": waited,
                  "registered": registered, "esc": state.get("esc"),
                  "frame_after": bpy.context.scene.frame_current,
                  "exists": os.path.exists(spec["stream"])}
        if task == "redo":
            result["objects"] = [o.name for o in bpy.data.objects]
        if task in ("import", "redo") and bpy.context.active_object is not None:
            result.update(describe_import(bpy.context.active_object))
        elif task == "export":
            result.update(describe_export(state["obj"], spec))
        results[task] = result
        tasks.pop(0)
        state.clear()
        if tasks:
            return 0.1
        with open(args["out"], "w") as fh:
            json.dump(results, fh)
        leave(0)

    bpy.app.timers.register(tick, first_interval=0.5)


def last_operator(wm) -> tuple[int, str]:
    if not len(wm.operators):
        return (0, "")
    op = wm.operators[-1]
    return (op.as_pointer(), op.bl_idname)


def leave(code: int) -> None:
    sys.stdout.flush()
    # blender --python does not pass a script's exit status on: leave explicitly.
    os._exit(code)


def main() -> None:
    argv = sys.argv[sys.argv.index("--") + 1:]
    action, args = argv[0], json.loads(argv[1])
    try:
        install(args["zip"], args["command"])
        if action == "gui":
            start_gui(args)
            return
        result = {"import": do_import, "export": do_export, "exports": do_exports,
                  "topology": do_topology, "error": do_error}[action](args)
        # What Blender's Python had of the launcher's environment, and whether it imported
        # the packages the command needs (test_blenders_pythonpath_does_not_reach_...).
        result["python"] = {**{k: os.environ[k] for k in ("PYTHONPATH", "PYTHONHOME")
                               if k in os.environ},
                            "modules": sorted({"scipy", "constriction"} & set(sys.modules))}
    except Exception:
        traceback.print_exc()
        leave(1)
    with open(args["out"], "w") as fh:
        json.dump(result, fh)
    leave(0)


if __name__ == "__main__":
    main()
