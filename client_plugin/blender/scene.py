"""What the add-on does to the Blender scene: the song's strip and markers, the rows, the take."""

from __future__ import annotations

import math

import bpy

from ..core.armature import Bone
from ..core.performance import Take
from ..core.song import SongAnalysis, markers

TAKE = "Coactive Take"
STRIP = "Coactive Song"


def strips(scene):
    """The sequencer's strips: `strips` in Blender 4.4 and newer, `sequences` before."""
    editor = scene.sequence_editor or scene.sequence_editor_create()
    return editor.strips if hasattr(editor, "strips") else editor.sequences


def place_song(scene, path: str, duration: float | None = None, fps: float = 30.0) -> None:
    """The song as one sound strip at frame 0 (replacing the previous one); the scene's rate and range fit it."""
    existing = strips(scene)
    for strip in [s for s in existing if s.name.startswith(STRIP)]:
        existing.remove(strip)
    strip = existing.new_sound(STRIP, path, 1, 0)
    set_rate(scene, fps)
    frames = math.ceil(duration * fps) if duration else strip.frame_final_duration
    scene.frame_start, scene.frame_end = 0, max(1, frames - 1)


def set_rate(scene, fps: float) -> None:
    scene.render.fps, scene.render.fps_base = round(fps), round(fps) / fps


def place_markers(scene, analysis: SongAnalysis, every_beat: bool = False) -> int:
    """Timeline markers for every eight-count (and beat), replacing the add-on's earlier ones."""
    fps = scene.render.fps / scene.render.fps_base
    for m in [m for m in scene.timeline_markers if m.get("coactive")]:
        scene.timeline_markers.remove(m)
    placed = markers(analysis, every_beat)
    for m in placed:
        marker = scene.timeline_markers.new(m.name, frame=round(m.time * fps))
        marker["coactive"] = True
    return len(placed)


def fill_rows(props, session) -> None:
    """The UI list's rows from the session's choreography (selection kept)."""
    keep = props.row_index
    props.rows.clear()
    for row in session.rows():
        item = props.rows.add()
        item.index, item.start, item.section = row.index, row.start, row.section
        item.move, item.locked, item.score = row.move, row.locked, row.score
        item.why = ", ".join(f"{k} {v:+.2f}" for k, v in row.terms.items())
    props.row_index = min(keep, len(props.rows) - 1) if props.rows else 0
    chor = session.chor
    props.version = chor.version if chor else 0
    props.can_undo, props.can_redo = (chor.can_undo, chor.can_redo) if chor else (False, False)


def armature_bones(obj) -> list[Bone]:
    """The armature's bones in world space at rest, with their rotation limits (Limit Rotation, else IK)."""
    world = obj.matrix_world
    out = []
    for bone in obj.data.bones:
        rest = world @ bone.matrix_local
        axes = tuple(tuple(rest.col[k][:3]) for k in range(3))
        norm = [math.sqrt(sum(a * a for a in ax)) or 1.0 for ax in axes]
        axes = tuple(tuple(a / n for a in ax) for ax, n in zip(axes, norm))
        limits = {}
        pose = obj.pose.bones.get(bone.name)
        constraint = next((c for c in pose.constraints if c.type == "LIMIT_ROTATION" and c.enabled), None) if pose else None
        for axis in "xyz":
            if constraint is not None and getattr(constraint, f"use_limit_{axis}"):
                limits[axis] = (getattr(constraint, f"min_{axis}"), getattr(constraint, f"max_{axis}"))
            elif pose is not None and getattr(pose, f"use_ik_limit_{axis}"):
                limits[axis] = (getattr(pose, f"ik_min_{axis}"), getattr(pose, f"ik_max_{axis}"))
        out.append(Bone(bone.name, bone.parent.name if bone.parent else None, tuple(world @ bone.head_local),
                        tuple(world @ bone.tail_local), axes, limits))
    return out


def take_collection(scene, keep_previous: bool):
    """A fresh collection for a new take; the previous take is removed, or kept hidden as an alternative."""
    old = bpy.data.collections.get(TAKE)
    if old is not None:
        if keep_previous:
            n = 1
            while bpy.data.collections.get(f"{TAKE} (alt {n})"):
                n += 1
            old.name = f"{TAKE} (alt {n})"
            old.hide_viewport = old.hide_render = True
        else:
            for obj in list(old.all_objects):
                bpy.data.objects.remove(obj, do_unlink=True)
            bpy.data.collections.remove(old)
    fresh = bpy.data.collections.new(TAKE)
    scene.collection.children.link(fresh)
    return fresh


def import_take(scene, take: Take, keep_previous: bool = False):
    """The clip imported into its own collection: meshes named after their links, the scene's rate and range
    set from the clip (Blender's USD importer leaves the scene at its own rate)."""
    collection = take_collection(scene, keep_previous)
    before = set(bpy.data.objects)
    set_rate(scene, take.fps)
    bpy.ops.wm.usd_import(filepath=str(take.clip), set_frame_range=False, import_usd_preview=False)
    new = [o for o in bpy.data.objects if o not in before]
    for obj in new:
        for c in list(obj.users_collection):
            c.objects.unlink(obj)
        collection.objects.link(obj)
    for obj in new:
        if obj.type == "MESH" and obj.parent is not None and obj.name.startswith("geom"):
            obj.name = f"{obj.parent.name}.geom"
    for cache in {c.cache_file for o in new for c in o.constraints if c.type == "TRANSFORM_CACHE" and c.cache_file}:
        cache.name = f"{TAKE} {take.clip.name}"
    scene.frame_start, scene.frame_end = 0, take.frames - 1
    collection["coactive_clip"] = str(take.clip)
    collection["coactive_version"] = take.version
    return collection


def links_of(collection) -> list:
    """The take's link objects: those its USD clip animates through a Transform Cache constraint."""
    return [o for o in collection.all_objects if any(c.type == "TRANSFORM_CACHE" for c in o.constraints)]


def bake(scene, collection) -> int:
    """Bake the take's links to keyframes (visual keying), removing their Transform Cache constraints."""
    links = links_of(collection)
    if not links:
        return 0
    view_layer = bpy.context.view_layer
    for obj in view_layer.objects:
        obj.select_set(False)
    for obj in links:
        obj.select_set(True)
    view_layer.objects.active = links[0]
    bpy.ops.nla.bake(frame_start=scene.frame_start, frame_end=scene.frame_end, only_selected=True,
                     visual_keying=True, clear_constraints=True, use_current_action=True, bake_types={"OBJECT"})
    return len(links)


def export_take(collection, path: str) -> None:
    """The take (baked or not) written with Blender's own USD exporter, animation included."""
    view_layer = bpy.context.view_layer
    for obj in view_layer.objects:
        obj.select_set(obj.name in collection.all_objects)
    bpy.ops.wm.usd_export(filepath=path, selected_objects_only=True, export_animation=True)
