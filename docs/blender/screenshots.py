"""Remake the screenshots of docs/blender.md with a real Blender window (under Xvfb):

    spectramesh blender-addon -o /tmp/spectramesh_blender.zip
    blender -b --factory-startup --python-expr \\
        "import bpy; bpy.ops.wm.save_as_mainfile(filepath='/tmp/demo/start.blend')"
    BLENDER_USER_SCRIPTS=/tmp/bu BLENDER_USER_CONFIG=/tmp/bu \\
    xvfb-run -s "-screen 0 1280x800x24" blender /tmp/demo/start.blend --python \\
        docs/blender/screenshots.py -- /tmp/spectramesh_blender.zip "$(which spectramesh)" \\
        /tmp/demo/fox.smsh docs/blender
    .venv/bin/python docs/blender/screenshots.py docs/blender   # crop, fewer colours

It needs Debian's ``blender``, ``xvfb``, ``xdotool`` (the menu is opened with real mouse
events, as a person would) and ``imagemagick`` (``import -window root`` shoots the screen
with the open menus, which Blender's own screenshot leaves out).

It opens the File menu and its Import submenu with the mouse (xdotool) and shoots the
spectramesh (.smsh) entry, opens the import on the stream, shoots the file browser with
the stream listed and the import options beside it, runs the import, shoots the imported animation with its Mesh Cache
modifier, opens File > Export > spectramesh (.smsh) and shoots its options, runs the
export and shoots the status bar while it runs (the last shot before it ends is kept).
The stream of docs/blender.md: ``spectramesh encode src/spectramesh/samples/data/Fox.glb
--animation Survey --weld --clusters 4 -o /tmp/demo/fox.smsh``.
"""

import os
import subprocess
import sys
import time

try:
    import bpy
except ImportError:  # run by spectramesh's Python: crop the shots (PIL comes with matplotlib)
    bpy = None

# What docs/blender.md shows of each shot: (left, top, right, bottom) in pixels, or None.
CROPS = {"import-menu.png": (0, 0, 720, 600), "import-options.png": None, "imported.png": None,
         "export-options.png": (1036, 76, 1280, 640), "progress.png": (0, 778, 560, 800)}
ZIP = COMMAND = STREAM = OUT = ""
state = {"step": "menu", "t": time.monotonic()}
# File > Import, then down the submenu to its last entry (the add-on appends its own), with
# pauses a person's pointer would make: Blender opens a submenu on hover.
# Entries of File > Import in Blender 3.4 --factory-startup with the add-on (12 + 1).
IMPORT_ENTRIES = 13
MENU_SCRIPT = """
xdotool mousemove 300 300; sleep 0.3; xdotool mousemove 46 12; sleep 0.5; xdotool click 1
sleep 1.0; xdotool mousemove 70 295; sleep 0.4; xdotool mousemove 76 296; sleep 1.2
xdotool mousemove 300 295; sleep 0.4; xdotool mousemove 300 {y}; sleep 1.0
import -window root {out}
xdotool key Escape; sleep 0.2; xdotool key Escape; sleep 0.2; xdotool key Escape
"""


def crop(folder: str) -> None:
    from PIL import Image

    for name, box in CROPS.items():
        path = os.path.join(folder, name)
        im = Image.open(path).convert("RGB")
        im = im.crop(box) if box else im
        im.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
        print("cropped", path, im.size)


def shoot_all() -> None:
    global ZIP, COMMAND, STREAM, OUT
    ZIP, COMMAND, STREAM, OUT = sys.argv[sys.argv.index("--") + 1:]
    bpy.ops.preferences.addon_install(filepath=ZIP, overwrite=True)
    bpy.ops.preferences.addon_enable(module="spectramesh_blender")
    bpy.context.preferences.addons["spectramesh_blender"].preferences.command = COMMAND
    bpy.context.preferences.view.filebrowser_display_type = "SCREEN"  # browser in the window
    bpy.app.timers.register(tick, first_interval=2.0)


def window():
    return bpy.context.window_manager.windows[0]


def shoot(name: str, win=None) -> None:
    with bpy.context.temp_override(window=win or window()):
        bpy.ops.screen.screenshot(filepath=f"{OUT}/{name}")
    print("wrote", f"{OUT}/{name}", flush=True)


def area(kind: str, win=None):
    return next((a for a in (win or window()).screen.areas if a.type == kind), None)


def browser_window():
    wm = bpy.context.window_manager
    return next((w for w in wm.windows if area("FILE_BROWSER", w) is not None), None)


def tick():
    step, waited = state["step"], time.monotonic() - state["t"]
    if step == "menu":  # the add-on's entry is the Import submenu's last
        y = 294 + 21 * (IMPORT_ENTRIES - 1)
        state["menu"] = subprocess.Popen(
            ["bash", "-c", MENU_SCRIPT.format(y=y, out=f"{OUT}/import-menu.png")])
        state.update(step="menu-wait", t=time.monotonic())
        return 0.5
    if step == "menu-wait":
        if state["menu"].poll() is None:
            return 0.2
        print("wrote", f"{OUT}/import-menu.png", flush=True)
        state.update(step="open", t=time.monotonic())
        return 1.0
    if step == "open":
        for obj in list(bpy.data.objects):
            bpy.data.objects.remove(obj)
        view = area("VIEW_3D")
        with bpy.context.temp_override(window=window(), area=view):
            bpy.ops.import_scene.smsh("INVOKE_DEFAULT", filepath=STREAM)
        state.update(step="dialog", t=time.monotonic())
        return 1.5
    if step == "dialog":  # list the stream, select it and show the options panel
        win = browser_window()
        browser = area("FILE_BROWSER", win)
        browser.spaces[0].show_region_tool_props = True
        region = next(r for r in browser.regions if r.type == "WINDOW")
        with bpy.context.temp_override(window=win, area=browser, region=region):
            bpy.ops.file.refresh()
        state.update(step="select", t=time.monotonic())
        return 1.5
    if step == "select":
        win = browser_window()
        browser = area("FILE_BROWSER", win)
        region = next(r for r in browser.regions if r.type == "WINDOW")
        # a click on the stream's row (the first of the list), as a person would select it
        row_y = 800 - (region.y + region.height) + 33
        subprocess.run(["xdotool", "mousemove", str(region.x + 60), str(row_y), "click", "1"],
                       check=True)
        state.update(step="options", t=time.monotonic())
        return 1.5
    if step == "options":
        execute_browser("import-options.png")
        state.update(step="running", t=time.monotonic())
        return 0.3
    if step == "running":
        if not bpy.data.objects:
            return 0.1 if waited < 120 else bpy.ops.wm.quit_blender()
        obj = bpy.data.objects[0]
        scene = bpy.context.scene
        scene.frame_set((scene.frame_start + scene.frame_end) // 2)
        view = area("VIEW_3D")
        region = next(r for r in view.regions if r.type == "WINDOW")
        obj.select_set(True)
        with bpy.context.temp_override(window=window(), area=view, region=region):
            bpy.ops.view3d.view_selected()
        state.update(step="modifier", t=time.monotonic())
        return 1.0
    if step == "modifier":  # the object's tabs exist once the editor has redrawn
        area("PROPERTIES").spaces[0].context = "MODIFIER"
        state.update(step="done", t=time.monotonic())
        return 1.0
    if step == "done":
        shoot("imported.png")
        view = area("VIEW_3D")
        with bpy.context.temp_override(window=window(), area=view):
            bpy.ops.export_scene.smsh("INVOKE_DEFAULT")
        state.update(step="refresh", t=time.monotonic())
        return 1.0
    if step == "refresh":  # the second browser lists its files only when asked again
        win = browser_window()
        browser = area("FILE_BROWSER", win)
        region = next(r for r in browser.regions if r.type == "WINDOW")
        with bpy.context.temp_override(window=win, area=browser, region=region):
            bpy.ops.file.refresh()
        state.update(step="export", t=time.monotonic())
        return 2.0
    if step == "export":  # this script's own output of an earlier run would end it at once
        params = area("FILE_BROWSER", browser_window()).spaces[0].params
        earlier = os.path.join(params.directory.decode(), params.filename)
        if os.path.exists(earlier):
            os.remove(earlier)
        state["output"] = execute_browser("export-options.png")
        state.update(step="exporting", t=time.monotonic())
        return 0.2
    if not os.path.exists(state["output"]) and waited < 120:
        shoot("progress.png")  # overwritten until the export ends: the furthest progress
        return 0.05
    bpy.ops.wm.quit_blender()
    return None


def execute_browser(shot: str) -> str:
    """Shoot the open file browser, press its button; return the chosen path."""
    win = browser_window()
    shoot(shot, win)
    browser = area("FILE_BROWSER", win)
    params = browser.spaces[0].params
    path = os.path.join(params.directory.decode(), params.filename)
    region = next(r for r in browser.regions if r.type == "WINDOW")
    with bpy.context.temp_override(window=win, area=browser, region=region):
        bpy.ops.file.execute()
    return path


if __name__ == "__main__":
    if bpy is None:
        crop(sys.argv[1])
    else:
        shoot_all()
