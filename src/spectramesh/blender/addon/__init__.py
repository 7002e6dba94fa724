"""spectramesh for Blender: File > Import/Export > spectramesh (.smsh).

Blender's Python does not have spectramesh: the add-on runs the ``spectramesh`` command
(Edit > Preferences > Add-ons > spectramesh sets its path; found on PATH by default) and
exchanges plain files with it. ``spectramesh blender-addon -o spectramesh_blender.zip``
writes the installable zip of this folder. See docs/blender.md of spectramesh.
"""

bl_info = {
    "name": "spectramesh (.smsh)",
    "author": "spectramesh developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "File > Import > spectramesh (.smsh), File > Export > spectramesh (.smsh)",
    "description": "Open and save spectramesh animated-mesh streams (runs the spectramesh "
    "command)",
    "category": "Import-Export",
}


def register():
    # Imported here, not at the top: the package's pure-Python modules (runner, files)
    # then import without Blender, for spectramesh's own tests.
    from . import operators

    operators.register()


def unregister():
    from . import operators

    operators.unregister()
