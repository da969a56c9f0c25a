"""The Blender side of the add-on: classes, the scene's properties and the polling timer.

Only glue lives here and in this folder's modules; the work is the core's (client_plugin/core).
Everything registered is unregistered again: a Blender that exits with classes or timers still
registered can hang.
"""

from __future__ import annotations

import bpy

from . import operators, panels, props, runner

CLASSES = props.CLASSES + operators.CLASSES + panels.CLASSES


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    props.register_properties()
    bpy.app.timers.register(runner.tick, first_interval=runner.IDLE, persistent=True)


def unregister():
    if bpy.app.timers.is_registered(runner.tick):
        bpy.app.timers.unregister(runner.tick)
    runner.TASKS.cancel_all()
    runner.SESSION.close()
    operators.stop_local_server()
    props.unregister_properties()
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
