"""The Blender add-on, shipped as package data and written out as an installable zip.

The add-on's source is the package :mod:`spectramesh.blender.addon`; in the zip it is the
folder ``spectramesh_blender/`` that Blender's *Install...* button expects. Its modules
``runner`` and ``files`` do not import ``bpy`` and are tested with spectramesh's Python;
``operators`` runs only inside Blender.
"""

from __future__ import annotations

import ast
import os
import zipfile
from importlib import resources

from ..runtime.files import atomic_path

#: The add-on's module name inside Blender (the zip's top folder).
ADDON_MODULE = "spectramesh_blender"
#: The oldest Blender the add-on supports.
MIN_BLENDER = (3, 4, 0)


def addon_sources() -> dict[str, bytes]:
    """Return ``{file name: contents}`` of the add-on's Python files."""
    root = resources.files(__name__).joinpath("addon")
    return {p.name: p.read_bytes() for p in sorted(root.iterdir(), key=lambda p: p.name)
            if p.name.endswith(".py")}


def bl_info() -> dict:
    """Return the add-on's ``bl_info``, read as Blender reads it (without running it)."""
    tree = ast.parse(addon_sources()["__init__.py"])
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "bl_info" for t in node.targets):
            return ast.literal_eval(node.value)
    raise LookupError("the add-on's __init__.py has no bl_info")


def write_addon_zip(path: str | os.PathLike, *, force: bool = False) -> list[str]:
    """Write the installable add-on zip to ``path`` (atomically); return its member names.

    The zip is reproducible: fixed member order and time stamps, so the same spectramesh
    version writes the same bytes.

    Raises
    ------
    OutputExistsError
        When ``path`` exists and ``force`` is false.
    """
    names = []
    with atomic_path(path, force=force) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for name, data in addon_sources().items():
                info = zipfile.ZipInfo(f"{ADDON_MODULE}/{name}", date_time=(1980, 1, 1, 0, 0, 0))
                info.external_attr = 0o644 << 16
                info.compress_type = zipfile.ZIP_DEFLATED
                z.writestr(info, data)
                names.append(info.filename)
    return names


__all__ = ["ADDON_MODULE", "MIN_BLENDER", "addon_sources", "bl_info", "write_addon_zip"]
