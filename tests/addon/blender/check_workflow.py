"""The add-on's whole workflow inside real Blender (the bpy module), as an animator runs it.

Run by tests/addon/test_blender_addon.py in its own process under a hard timeout (a Blender
process that exits with classes or timers registered can hang): pytest with
`-o python_files=check_*.py --noconftest`. The outer test passes, in the environment, the
extension zip, the address of a real `coactive serve`, a song, and a folder for what it checks
afterwards with usd-core (which must not load into this process beside Blender's own USD).
Blender runs no timers in background mode, so each step calls runner.finish(), the function
the timer polls, until the step's tasks ended.
"""

import importlib
import json
import os
import sys
from pathlib import Path

import pytest

USER = Path(os.environ["BLENDER_USER_RESOURCES"])
WHEELS = USER / "extensions" / ".local" / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
WHEELS.mkdir(parents=True, exist_ok=True)
sys.path.insert(0, str(WHEELS))  # the add-on's bundled grpcio and protobuf first, not this venv's

import bpy

ZIP, SERVER = os.environ["COACTIVE_ADDON_ZIP"], os.environ["COACTIVE_SERVER"]
SONG, OUT = os.environ["COACTIVE_SONG"], Path(os.environ["COACTIVE_CHECK_OUT"])
MODULE = "bl_ext.user_default.coactive"
STATE: dict = {}


class Layout:
    """A stand-in for bpy's UILayout: panels never draw in background mode, so their draw runs on this."""

    def __getattr__(self, name):
        return lambda *args, **kwargs: Layout()

    def __setattr__(self, name, value):
        pass


@pytest.fixture(scope="module", autouse=True)
def addon():
    bpy.ops.wm.read_homefile(use_empty=True)
    result = bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default", enable_on_install=True)
    assert result == {"FINISHED"}
    importlib.invalidate_caches()
    root = importlib.import_module(MODULE)
    STATE["runner"] = importlib.import_module(MODULE + ".blender.runner")
    STATE["scene"] = importlib.import_module(MODULE + ".blender.scene")
    STATE["panels"] = importlib.import_module(MODULE + ".blender.panels")
    yield root
    bpy.ops.preferences.addon_disable(module=MODULE)  # unregisters classes and the timer
    assert not bpy.app.timers.is_registered(STATE["runner"].tick)


def run(op, **kwargs):
    """Call an operator as the UI would, wait for its tasks, and fail on any error it reported."""
    runner = STATE["runner"]
    before = len(runner.REPORTS)
    result = op(**kwargs)
    runner.finish(timeout=300)
    errors = [m for level, m in runner.REPORTS[before:] if level == "ERROR"]
    assert result == {"FINISHED"} and not errors, (result, errors)
    return runner.REPORTS[before:]


def draw_panels():
    """Each panel's draw, and the list's draw_item for every row, on a stand-in layout: none may raise."""
    fake = type("Drawn", (), {"layout": Layout()})()
    for panel in STATE["panels"].CLASSES:
        if issubclass(panel, bpy.types.Panel):
            panel.draw(fake, bpy.context)
    props = bpy.context.scene.coactive
    for i, row in enumerate(props.rows):
        STATE["panels"].COACTIVE_UL_counts.draw_item(fake, bpy.context, Layout(), props, row, 0, props, "row_index", i)


def test_the_extension_installs_with_its_wheels(addon):
    import google.protobuf
    import grpc

    assert MODULE in bpy.context.preferences.addons
    assert Path(grpc.__file__).is_relative_to(WHEELS), grpc.__file__  # the bundled wheel, not the venv's
    assert Path(google.protobuf.__file__).is_relative_to(WHEELS), google.protobuf.__file__
    assert hasattr(bpy.types, "COACTIVE_PT_choreography")
    draw_panels()  # before connecting: nothing to show, and nothing may raise


def test_connect_shows_health_and_version_and_lists_characters():
    bpy.context.preferences.addons[MODULE].preferences.address = SERVER
    run(bpy.ops.coactive.connect)
    props = bpy.context.scene.coactive
    assert "SERVING" in props.server and "Coactive 0.1.0" in props.server
    names = [c.name for c in STATE["runner"].SESSION.characters]
    assert "salamander" in names and props.character
    draw_panels()


def test_a_bad_address_is_reported_not_raised():
    runner = STATE["runner"]
    prefs = bpy.context.preferences.addons[MODULE].preferences
    prefs.address = "127.0.0.1:1"
    before = len(runner.REPORTS)
    bpy.ops.coactive.connect()
    runner.finish(timeout=120)
    prefs.address = SERVER
    errors = [m for level, m in runner.REPORTS[before:] if level == "ERROR"]
    assert errors and "not reachable" in errors[0]
    assert runner.SESSION.server.address == SERVER  # the working connection is kept


def test_send_the_selected_armature_as_a_character():
    data = bpy.data.armatures.new("rig")
    obj = bpy.data.objects.new("rig", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    spine = data.edit_bones.new("spine")
    spine.head, spine.tail = (0, 0, 0.1), (0.3, 0, 0.1)
    for name, head, tail in (("tail.001", (0.3, 0, 0.1), (0.5, 0, 0.1)), ("leg.L", (0.1, 0.05, 0.1), (0.1, 0.05, 0)),
                             ("leg.R", (0.1, -0.05, 0.1), (0.1, -0.05, 0))):
        bone = data.edit_bones.new(name)
        bone.head, bone.tail, bone.parent = head, tail, spine
    bpy.ops.object.mode_set(mode="OBJECT")
    limit = obj.pose.bones["leg.L"].constraints.new("LIMIT_ROTATION")
    limit.use_limit_x, limit.min_x, limit.max_x = True, -0.3, 0.6
    props = bpy.context.scene.coactive
    props.armature_name, props.total_mass = "blender_rig", 0.5
    reports = run(bpy.ops.coactive.send_armature)
    made = [c for c in STATE["runner"].SESSION.characters if c.label == "blender_rig"]
    assert made and made[0].dofs == 9 and made[0].segments == 4, reports
    assert props.character == made[0].name


def test_choose_character_then_song_places_the_strip_and_fits_the_scene():
    props = bpy.context.scene.coactive
    props.character = "salamander"
    assert STATE["runner"].SESSION.character == "salamander"
    run(bpy.ops.coactive.choose_song, filepath=SONG)
    scene = bpy.context.scene
    strips = STATE["scene"].strips(scene)
    assert len(strips) == 1 and strips[0].frame_start == 0 and strips[0].type == "SOUND"
    assert props.song_id and scene.render.fps == 30


def test_analyse_adds_a_marker_per_eight_count_named_by_section():
    run(bpy.ops.coactive.analyse)
    scene, analysis = bpy.context.scene, STATE["runner"].SESSION.analysis
    markers = sorted(scene.timeline_markers, key=lambda m: m.frame)
    assert [m.name for m in markers] == list(analysis.count_sections) and markers[0].name == "A1"
    assert [m.frame for m in markers] == [round(t * 30) for t in analysis.count_starts]
    assert scene.frame_start == 0 and scene.frame_end == pytest.approx(analysis.duration * 30, abs=2)


def test_recommend_fills_one_row_per_eight_count():
    bpy.context.preferences.addons[MODULE].preferences.user = "animator"
    bpy.context.scene.coactive.project = "workflow"
    bpy.context.scene.coactive.energy = "calm"
    run(bpy.ops.coactive.recommend)  # builds the salamander's moves first (a vocabulary job)
    props, session = bpy.context.scene.coactive, STATE["runner"].SESSION
    assert session.chor.energy == "calm"  # the panel's energy went to the server and came back
    assert len(props.rows) == len(session.analysis.count_starts) >= 2
    assert [r.move for r in props.rows] == list(session.chor.moves) and props.version == 1
    assert [r.section for r in props.rows] == list(session.analysis.count_sections)
    props.row_index = 1
    assert bpy.context.scene.frame_current == round(props.rows[1].start * 30)
    draw_panels()


def test_edit_a_row_from_its_ranked_alternatives_then_lock_it():
    props, session = bpy.context.scene.coactive, STATE["runner"].SESSION
    props.row_index = 0
    run(bpy.ops.coactive.rank)
    choices = session.alternatives[0]
    assert len(choices) >= 2 and all("profile" in c.terms for c in choices)
    other = next(c.move for c in choices if c.move != props.rows[0].move)
    props.alternative = str(other)
    run(bpy.ops.coactive.set_move)
    assert props.rows[0].move == other and props.version == 2
    run(bpy.ops.coactive.toggle_lock, count=0)
    assert props.rows[0].locked and props.version == 3
    STATE["edited"] = other


def test_rerecommend_keeps_the_locked_row_and_undo_reaches_the_server():
    props, session = bpy.context.scene.coactive, STATE["runner"].SESSION
    run(bpy.ops.coactive.rerecommend)
    assert props.rows[0].move == STATE["edited"] and props.rows[0].locked and props.version == 4
    run(bpy.ops.coactive.undo)
    assert props.version == 5 and props.can_redo and props.rows[0].locked
    (OUT / "edited.json").write_text(json.dumps({"id": session.chor.id, "version": session.chor.version,
                                                 "moves": list(session.chor.moves),
                                                 "locked": sorted(session.chor.locked)}))


def test_the_edits_taught_the_recommender_and_reset_forgets_them():
    props = bpy.context.scene.coactive
    run(bpy.ops.coactive.learned)
    learned = STATE["runner"].SESSION.learned()
    assert learned.user == "animator" and learned.project == "workflow" and learned.preferences >= 1
    assert learned.weights != learned.default_weights and "preferences" in props.learned
    run(bpy.ops.coactive.learned, reset=True)
    after = STATE["runner"].SESSION.learned()
    assert after.preferences == 0 and after.weights == pytest.approx(after.default_weights)
    draw_panels()


def test_a_stale_version_is_reported_and_the_list_refreshed():
    runner, props = STATE["runner"], bpy.context.scene.coactive
    session = runner.SESSION
    # someone else edits the same choreography: a second session on the server
    other = type(session)()
    other.connect(SERVER)
    other.chor = session.chor
    other.set_lock(1, True)
    with pytest.raises(RuntimeError, match="edited elsewhere"):  # background Blender raises an ERROR report
        bpy.ops.coactive.toggle_lock(count=2)
    assert props.version == other.chor.version and props.rows[1].locked and not props.rows[2].locked
    other.close()
    STATE["version"] = props.version


def test_perform_imports_the_take_at_the_songs_rate_and_range():
    props, scene = bpy.context.scene.coactive, bpy.context.scene
    props.take_folder = str(OUT / "takes")
    scene.render.fps = 24  # what a new scene has; the take must set the clip's rate
    reports = run(bpy.ops.coactive.perform)
    take = STATE["runner"].SESSION.take
    assert take.version == STATE["version"] and take.clip.is_file()
    assert scene.render.fps == 30 and scene.frame_start == 0 and scene.frame_end == take.frames - 1
    collection = bpy.data.collections["Coactive Take"]
    links = STATE["scene"].links_of(collection)
    assert len(links) == 17, reports  # the salamander's links
    meshes = [o for o in collection.all_objects if o.type == "MESH"]
    assert meshes and not any(o.name.startswith("geom") for o in meshes)
    run(bpy.ops.coactive.perform)  # performing again replaces the take
    assert len([c for c in bpy.data.collections if c.name.startswith("Coactive Take")]) == 1
    assert len(STATE["scene"].links_of(bpy.data.collections["Coactive Take"])) == 17


def test_bake_to_keyframes_then_export():
    scene = bpy.context.scene
    collection = bpy.data.collections["Coactive Take"]
    run(bpy.ops.coactive.bake)
    links = [o for o in collection.all_objects if o.animation_data and o.animation_data.action]
    assert len(links) == 17 and not STATE["scene"].links_of(collection)  # constraints cleared
    frames = [0, scene.frame_end // 2, scene.frame_end]
    baked = {}
    for frame in frames:
        scene.frame_set(frame)
        baked[frame] = {o.name: [list(row) for row in o.matrix_world] for o in links}
    take = STATE["runner"].SESSION.take
    (OUT / "baked.json").write_text(json.dumps({"clip": str(take.clip), "frames": frames, "baked": baked}))
    run(bpy.ops.coactive.export, filepath=str(OUT / "exported.usda"))
    assert (OUT / "exported.usda").is_file()
