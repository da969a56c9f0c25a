"""Coactive's clients: the batch client (batch.py) and the Blender add-on.

This folder is also the Blender extension's root: Blender imports it as the add-on and calls
`register` and `unregister`. `core/` holds everything an animator's client does that needs no
Blender (connection, calls, the choreography as plain data, armature conversion), tested with
plain pytest; `blender/` holds the operators, panels and properties, which only call the core.
"""


def register():
    from .blender import register as register_blender  # bpy exists only inside Blender

    register_blender()


def unregister():
    from .blender import (
        unregister as unregister_blender,  # bpy exists only inside Blender
    )

    unregister_blender()
