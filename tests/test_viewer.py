"""Viewer (jaxsim.viewer): scene contents, playback, batches, export, errors, and a real browser.

The browser tests drive headless Chromium (Debian's ``chromium`` package) with playwright's
Python package -- no browser download. Without a chromium binary they are skipped, unless
``JAXSIM_REQUIRE_BROWSER=1`` (CI), where a missing browser fails. ``JAXSIM_CHROMIUM`` overrides
the binary's path.

Run files here are synthetic (no simulation): a small scene with every geom type, terrain
(plane, step boxes, height field) and a free box obstacle, and the built-in humanoid.
"""

import io
import os
import shutil
import socket
import time
import urllib.request

import mujoco
import numpy as np
import pytest

from jaxsim import cli, runfile, viewer
from jaxsim.load import load_mjmodel, load_mjmodel_from_xml_string

_ELEVATION = " ".join(f"{v:.3f}" for v in 0.5 + 0.5 * np.sin(np.arange(12 * 16) * 0.7))
SCENE_XML = f"""
<mujoco model="viewer_scene">
  <asset>
    <mesh name="tetra" vertex="0 0 0  0.2 0 0  0 0.2 0  0 0 0.2"/>
    <hfield name="bumps" nrow="12" ncol="16" size="1.0 0.8 0.15 0.05" elevation="{_ELEVATION}"/>
    <material name="blue" rgba="0.1 0.3 0.9 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.9 0.9 0.9 1"/>
    <geom name="step1" type="box" size="0.3 0.5 0.05" pos="1.5 0 0.05" rgba="0.6 0.5 0.4 1"/>
    <geom name="step2" type="box" size="0.3 0.5 0.10" pos="2.1 0 0.10" rgba="0.6 0.5 0.4 1"/>
    <geom name="rough" type="hfield" hfield="bumps" pos="-2 0 0" rgba="0.4 0.6 0.3 1"/>
    <body name="robot" pos="0 0 0.6">
      <freejoint name="root"/>
      <geom name="torso" type="box" size="0.1 0.15 0.2" material="blue"/>
      <geom name="head" type="sphere" size="0.08" pos="0 0 0.3" rgba="0.95 0.6 0.25 1"/>
      <body name="arm" pos="0 0.22 0.1">
        <joint name="shoulder" type="hinge" axis="0 1 0"/>
        <geom name="upper_arm" type="capsule" size="0.04 0.12" pos="0 0 -0.12"/>
        <geom name="hand" type="ellipsoid" size="0.05 0.03 0.07" pos="0 0 -0.3"
              rgba="0.9 0.2 0.2 1"/>
      </body>
      <body name="leg" pos="0 0 -0.25">
        <joint name="hip" type="hinge" axis="0 1 0"/>
        <geom name="thigh" type="cylinder" size="0.05 0.12" pos="0 0 -0.12" rgba="0.3 0.3 0.3 1"/>
        <geom name="foot_mesh" type="mesh" mesh="tetra" pos="0 0 -0.3" rgba="0.2 0.8 0.8 1"/>
        <geom name="sole" type="box" size="0.11 0.06 0.015" pos="0 0 -0.34" group="3"/>
        <geom name="ghostly" type="sphere" size="0.02" rgba="1 1 1 0"/>
      </body>
    </body>
    <body name="obstacle" pos="0.8 0.6 0.1">
      <freejoint name="box_free"/>
      <geom name="pushed_box" type="box" size="0.1 0.1 0.1" rgba="0.9 0.7 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
"""

BROWSER_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run"]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def synthetic_run(mjm, xml, T=30, batch=0, walking=True, P=4):
    """A moving run: base walks along +x (hinges swing), the obstacle slides along +x, four
    foot contact points of which two carry no force in the first third."""
    t = np.arange(1, T + 1) * 0.02
    q = np.tile(mjm.qpos0, (T, 1))
    q[:, 0] = 0.5 * t
    for j in range(1, mjm.njnt):  # hinges swing; a second free joint slides along x
        adr = mjm.jnt_qposadr[j]
        if mjm.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            q[:, adr] += 0.6 * t
        else:
            q[:, adr] = 0.4 * np.sin((2 + j) * t)
    com = q[:, :3].copy()
    cpos = np.zeros((T, P, 3))
    cpos[:, :, 0] = q[:, :1] + np.array([-0.1, 0.1, 0.1, -0.1])[:P]
    cpos[:, :, 1] = np.array([-0.06, -0.06, 0.06, 0.06])[:P]
    cf = np.zeros((T, P, 3))
    cf[:, :, 2] = 50.0
    cf[:, :, 0] = 5.0
    cf[: T // 3, 2:, :] = 0.0
    run = {"schema": np.asarray(1), "model_xml": np.asarray(xml), "time": t, "qpos": q,
               "qvel": np.zeros((T, mjm.nv)), "com": com, "momentum": np.zeros((T, 6)),
               "energy": np.zeros(T), "contact_force": cf, "contact_pos": cpos,
               "diverged": np.asarray(False), "first_bad_step": np.asarray(-1)}
    if walking:
        run.update(zmp=com[:, :2] + 0.02, zmp_ref=com[:, :2].copy(), com_ref=com + [0, 0, 0.01],
                   footsteps=np.array([[0.0, 0.1, 0, 0], [0.3, -0.1, 0, 0.1],
                                       [0.6, 0.1, 0, 0.2]]),
                   start_feet=np.array([[0.0, 0.1, 0, 0], [0.0, -0.1, 0, 0]]),
                   footprint=np.array([0.2, 0.1]))
    if batch:
        off = np.linspace(0.0, 1.0, batch)
        for k in ("time", "qpos", "qvel", "com", "momentum", "energy", "contact_force",
                  "contact_pos", "zmp", "zmp_ref", "com_ref"):
            if k in run:
                run[k] = np.repeat(np.asarray(run[k])[None], batch, axis=0).copy()
        run["qpos"][:, :, 2] += 0.3 * off[:, None]  # final base height grows with the index...
        run["qpos"][:, :, 1] += off[:, None]
        run["com"][:, :, 2] += 0.3 * off[:, None]
        run["qpos"][0, :, 2] -= 0.2  # ...except rollout 0, the lowest by far
        run["diverged"] = np.arange(batch) == 2
        run["first_bad_step"] = np.where(run["diverged"], 10, -1)
        run["qpos"][2, 20:] = np.nan  # a diverged rollout: the viewer holds its last pose
    return run


@pytest.fixture(scope="module")
def scene_model():
    return load_mjmodel_from_xml_string(SCENE_XML)


@pytest.fixture(scope="module")
def humanoid():
    return load_mjmodel("humanoid")


@pytest.fixture(scope="module")
def scene_run_file(scene_model, tmp_path_factory):
    path = tmp_path_factory.mktemp("viewer") / "scene.npz"
    return runfile.write_run(path, synthetic_run(scene_model.mjmodel, scene_model.xml))


@pytest.fixture(scope="module")
def humanoid_run_file(humanoid, tmp_path_factory):
    path = tmp_path_factory.mktemp("viewer") / "humanoid.npz"
    run = synthetic_run(humanoid.mjmodel, humanoid.xml, T=40, walking=False, P=4)
    if humanoid.mjmodel.nkey:
        run["qpos"][:, :] = humanoid.mjmodel.key_qpos[0]
    run["qpos"][:, 0] = np.linspace(0, 0.3, 40)
    run["qpos"][:, 2] -= np.linspace(0, 0.2, 40)  # base sinks: every link moves
    return runfile.write_run(path, run)


@pytest.fixture(scope="module")
def scene_viewer(scene_run_file):
    run, loaded = viewer.load_run(scene_run_file)
    v = viewer.Viewer(run, loaded, host="127.0.0.1", port=free_port())
    yield v
    v.stop()


def node(v, name):
    return v.server.scene.get_handle_by_name(name)


# ---------------------------------------------------------------------------------------------
# server side


def test_scene_has_every_geom_once_and_terrain(scene_viewer, scene_model):
    v, mjm = scene_viewer, scene_model.mjmodel
    assert set(v.bodies) == {"robot", "arm", "leg", "obstacle"}
    kinds = {}
    for g in range(mjm.ngeom):
        b = int(mjm.geom_bodyid[g])
        parent = "/terrain" if b == 0 else f"/robot/{viewer.body_node_name(mjm, b)}"
        h = node(v, f"{parent}/{viewer.geom_node_name(mjm, g)}")
        if mjm.geom_rgba[g, 3] == 0:
            assert h is None  # fully transparent geoms are not drawn
            continue
        assert h is not None, mjm.geom(g).name
        kinds[mjm.geom(g).name] = type(h).__name__
        assert h.visible == (mjm.geom_group[g] < 3)  # group 3 ("sole") added hidden
    assert kinds == {"floor": "GridHandle", "step1": "BoxHandle", "step2": "BoxHandle",
                     "rough": "MeshHandle", "torso": "BoxHandle", "head": "IcosphereHandle",
                     "upper_arm": "MeshHandle", "hand": "IcosphereHandle",
                     "thigh": "CylinderHandle", "foot_mesh": "MeshHandle", "sole": "BoxHandle",
                     "pushed_box": "BoxHandle"}
    # model colours: material (torso) and geom rgba (head)
    torso = node(v, f"/robot/{viewer.body_node_name(mjm, 1)}/"
                    f"{viewer.geom_node_name(mjm, mjm.geom('torso').id)}")
    np.testing.assert_allclose(torso.color, (25.5, 76.5, 229.5), atol=0.6)
    # the mesh geom carries the model's own vertices (no Draco, no GLB)
    foot = node(v, f"/robot/{viewer.body_node_name(mjm, 3)}/"
                   f"{viewer.geom_node_name(mjm, mjm.geom('foot_mesh').id)}")
    assert np.asarray(foot.vertices).shape == (4, 3)


def test_slider_moves_links_and_frames_send_only_updates(scene_viewer):
    v = scene_viewer
    v.gui.frame_slider.value = 0
    base0, arm0 = v.bodies["robot"].position.copy(), v.bodies["arm"].wxyz.copy()
    box0 = v.bodies["obstacle"].position.copy()
    serializer = v.server.get_scene_serializer()
    n_before = len(serializer._messages)
    v.gui.frame_slider.value = 25  # the server-side GUI value, as a browser would set it
    assert v.frame == 25 and v.gui.time_text.value == f"{0.02 * 26:.3f}"
    d = v.rollout_data(0)
    np.testing.assert_allclose(v.bodies["robot"].position, d.xpos[25, 1])
    assert np.linalg.norm(v.bodies["robot"].position - base0) > 0.2
    assert not np.allclose(v.bodies["arm"].wxyz, arm0)
    assert v.bodies["obstacle"].position[0] - box0[0] > 0.25  # the pushed box moved
    for k in range(v.num_frames):
        v.show_frame(k)
    rec = viewer.read_recording(serializer.serialize())
    types = {m["type"] for _, m in rec["messages"][n_before:]}
    assert types <= {"SetPositionMessage", "SetOrientationMessage", "SceneNodeUpdateMessage",
                     "SetSceneNodeVisibilityMessage"}, types  # never geometry per frame
    # step buttons and real-time playback
    v.gui.frame_slider.value = 10
    v.step(1)
    assert v.frame == 11
    v.step(-2)
    assert v.frame == 9
    v.gui.speed_slider.value = 1.0
    v.gui.loop_checkbox.value = False  # 0.4 s of playback must not wrap past the last frame
    v.play()
    time.sleep(0.4)
    v.pause()
    assert 11 <= v.frame < v.num_frames and not v.playing


def test_overlays(scene_viewer, scene_model, humanoid_run_file):
    v = scene_viewer
    assert set(v.overlays.groups) == {"com", "com_ref", "zmp", "zmp_ref", "support",
                                      "forces", "footsteps"}
    v.show_frame(20)
    d = v.rollout_data(0)
    np.testing.assert_allclose(v.overlays.com_marker.position, d.com[20])
    np.testing.assert_allclose(v.overlays.com_ref_marker.position, d.com_ref[20])
    np.testing.assert_allclose(v.overlays.zmp_marker.position[:2], d.zmp[20])
    # support polygon: the 4 loaded contact points; arrows: pos -> pos + f * scale
    support = np.asarray(v.overlays.support_polygon.points)
    assert support.shape == (4, 2, 3)
    hull, pts = support[:, 0, :2], d.contact_pos[20, :, :2]
    np.testing.assert_allclose(hull[np.lexsort(hull.T[::-1])], pts[np.lexsort(pts.T[::-1])],
                               atol=1e-6)
    np.testing.assert_allclose(support[:, 1], np.roll(support[:, 0], -1, axis=0))  # closed
    arrows = np.asarray(v.overlays.force_arrows.points)
    np.testing.assert_allclose(arrows[:, 1] - arrows[:, 0],
                               d.contact_force[20] * v.overlays.force_scale, rtol=1e-5)
    v.gui.force_slider.value = 2.0  # mm/N
    arrows = np.asarray(v.overlays.force_arrows.points)
    np.testing.assert_allclose(arrows[:, 1] - arrows[:, 0], d.contact_force[20] * 2e-3,
                               rtol=1e-5)
    v.show_frame(2)  # two points unloaded: the polygon is their segment
    assert np.asarray(v.overlays.support_polygon.points).shape[0] == 2
    assert np.asarray(v.overlays.force_arrows.points).shape[0] == 2
    steps = np.asarray(v.overlays.footstep_plan.points)
    assert steps.shape == (25, 2, 3)  # (2 start feet + 3 steps) x (4 edges + heading)
    edges = np.linalg.norm(steps[:4, 1] - steps[:4, 0], axis=-1)
    np.testing.assert_allclose(edges, [0.2, 0.1, 0.2, 0.1], atol=1e-6)  # the footprint
    v.gui.overlay_checkboxes["zmp"].value = False
    assert not v.overlays.groups["zmp"].visible
    v.gui.overlay_checkboxes["zmp"].value = True
    # a run without walking keys has no walking overlays
    run, loaded = viewer.load_run(humanoid_run_file)
    h = viewer.Viewer(run, loaded, host="127.0.0.1", port=free_port())
    try:
        assert set(h.overlays.groups) == {"com", "support", "forces"}
    finally:
        h.stop()


def test_com_marker_label_and_ground_projection(scene_viewer, scene_model):
    v = scene_viewer
    v.show_frame(20)
    com = v.rollout_data(0).com[20]
    ov = v.overlays
    np.testing.assert_allclose(ov.com_marker.position, com)
    np.testing.assert_allclose(ov.com_label.position, com)  # drawn over the robot's geometry
    assert ov.com_label.depth_test is False and ov.com_label.text == "CoM"
    # the ground projection: CoM xy on the floor (z = 0), a vertical line up to the CoM
    np.testing.assert_allclose(ov.com_ground.position, (com[0], com[1], 0.0), atol=1e-9)
    plumb = np.asarray(ov.com_plumb.points).reshape(-1, 2, 3)
    np.testing.assert_allclose(plumb, [[[0, 0, 0], [0, 0, com[2]]]], atol=1e-3)
    assert node(v, "/overlay/com/ground/disc") is not None
    # over the first step (top z = 0.1) the projection sits on the step
    run = synthetic_run(scene_model.mjmodel, scene_model.xml)
    run["com"][:, 0] += 1.5
    s = viewer.Viewer(run, scene_model, host="127.0.0.1", port=free_port())
    try:
        s.show_frame(20)
        com = s.rollout_data(0).com[20]
        assert 1.2 < com[0] < 1.8
        np.testing.assert_allclose(s.overlays.com_marker.position, com)
        np.testing.assert_allclose(s.overlays.com_ground.position, (com[0], com[1], 0.1),
                                   atol=1e-9)
        plumb = np.asarray(s.overlays.com_plumb.points).reshape(-1, 2, 3)
        np.testing.assert_allclose(plumb[0, 1], (0, 0, com[2] - 0.1), atol=1e-3)
    finally:
        s.stop()


def test_ground_height_under_terrain(scene_model):
    from jaxsim.viewer.scene import Ground

    ground = Ground(scene_model.mjmodel)
    z = ground.height([[0.0, 0.0], [1.5, 0.2], [2.1, -0.3], [-2.0, 0.0], [50.0, 50.0],
                       [np.nan, 0.0]])
    np.testing.assert_allclose(z[:3], [0.0, 0.1, 0.2], atol=1e-9)  # floor, step1, step2
    assert 0.0 < z[3] <= 0.15  # the height field's surface (elevation x 0.15 m)
    assert z[4] == 0.0 and np.isnan(z[5])  # the infinite floor; no point


def test_convex_hull_xy():
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0]], float)
    assert sorted(viewer.convex_hull_xy(pts).tolist()) == [0, 1, 2, 3]
    assert len(viewer.convex_hull_xy(pts[:2])) == 2


def test_batched_rollouts_metrics_and_ghosts(scene_model):
    run = synthetic_run(scene_model.mjmodel, scene_model.xml, T=30, batch=5)
    v = viewer.Viewer(run, scene_model, host="127.0.0.1", port=free_port())
    try:
        assert v.batch == 5
        m = v.metrics
        assert m["diverged"].tolist() == [0, 0, 1, 0, 0]
        assert np.argmin(m["final base height"]) == 0
        assert v.pick("final base height", "max") == 4 and v.rollout == 4
        assert v.pick("diverged", "max") == 2
        d2 = v.rollout_data(2)  # diverged from frame 20: the last finite pose is held
        np.testing.assert_allclose(d2.xpos[29], d2.xpos[19])
        v.gui.rollout_slider.value = 1
        assert v.rollout == 1
        v.show_frame(10)
        np.testing.assert_allclose(v.bodies["robot"].position, v.rollout_data(1).xpos[10, 1])
        v.gui.ghost_slider.value = 3
        assert len(v.ghosts.rollouts) == 3 and 1 not in v.ghosts.rollouts
        roots = [g.root for g in v.ghosts.nodes]
        for g in v.ghosts.nodes:
            b = g.rollout
            np.testing.assert_allclose(g.bodies[1].position, v.rollout_data(b).xpos[10, 1])
        v.set_ghosts([0, 4])
        assert v.ghosts.rollouts == [0, 4]
        assert all(node(v, r) is None for r in roots if r not in
                   [g.root for g in v.ghosts.nodes])
        v.set_ghosts(0)
        assert v.ghosts.nodes == [] and node(v, roots[0]) is None
    finally:
        v.stop()


# ---------------------------------------------------------------------------------------------
# export and CLI


def test_export_viser_and_html_one_frame_per_step(scene_run_file, tmp_path, capsys):
    rec_path, html_path = tmp_path / "out" / "scene.viser", tmp_path / "out" / "scene.html"
    code = cli.main(["view", str(scene_run_file), "--export", str(rec_path),
                     "--html", str(html_path)])
    assert code == 0
    assert "wrote" in capsys.readouterr().err
    run = runfile.read_run(scene_run_file)
    T = len(run["time"])
    rec = viewer.read_recording(rec_path)
    assert rec_path.stat().st_size > 1000 and len(rec["messages"]) > 100
    assert len(rec["frames"]) == T  # the initial scene + one frame per later saved step
    np.testing.assert_allclose(rec["frames"], run["time"] - run["time"][0], atol=1e-9)
    assert rec["durationSeconds"] == pytest.approx(run["time"][-1] - run["time"][0])
    creations = {m["type"] for t, m in rec["messages"] if t > 0} & {
        "MeshMessage", "BoxMessage", "IcosphereMessage", "CylinderMessage", "GridMessage"}
    assert not creations  # geometry only in the initial scene
    base = "/robot/" + viewer.body_node_name(load_mjmodel_from_xml_string(SCENE_XML).mjmodel, 1)
    moves = [t for t, m in rec["messages"]
             if m["type"] == "SetPositionMessage" and m["name"] == base]
    assert len(set(moves)) == T
    html = html_path.read_text()
    assert "__VISER_EMBED_DATA__" in html and "<script" in html
    assert len(viewer.read_recording(html_path)["frames"]) == T


def test_recorded_frames_hold_one_step_each(scene_run_file, scene_model, tmp_path):
    """At each recorded frame the time label, the robot and the overlays are those of one saved
    step (the synthetic run's CoM is its base position, its contacts are at base x +- 0.1)."""
    written = viewer.export(scene_run_file, tmp_path / "s.viser", tmp_path / "s.html")
    run = runfile.read_run(scene_run_file)
    t, T = run["time"], len(run["time"])
    mjm = scene_model.mjmodel
    xpos, _ = viewer.body_poses(mjm, run["qpos"])
    base = "/robot/" + viewer.body_node_name(mjm, 1)
    rec, page = viewer.read_recording(written["viser"]), viewer.read_recording(written["html"])
    assert rec["frames"] == page["frames"] and len(rec["frames"]) == T
    for k in (0, 1, 7, T // 3 + 1, T - 1):
        s = viewer.scene_at(rec, rec["frames"][k])
        assert s["/overlay/time"]["text"] == f"t = {t[k]:.3f} s"
        pose = s[base]["position"]
        np.testing.assert_allclose(pose, xpos[k, 1])
        np.testing.assert_allclose(s["/overlay/com/marker"]["position"], pose)  # CoM = base
        np.testing.assert_allclose(s["/overlay/com/label"]["position"], pose)
        np.testing.assert_allclose(s["/overlay/com/ground"]["position"][:2], pose[:2])
        np.testing.assert_allclose(s["/overlay/time"]["position"][:2], pose[:2])
        # support polygon and force arrows: the loaded contacts of step k, around the base
        loaded = np.linalg.norm(run["contact_force"][k], axis=-1) > 0
        pts = run["contact_pos"][k, loaded]
        support = np.asarray(s["/overlay/support/polygon"]["points"]).reshape(-1, 2, 3)
        assert len(support) == (4 if k > T // 3 else 2)
        hull = support[:, 0, :2]
        np.testing.assert_allclose(hull[np.lexsort(hull.T[::-1])],
                                   pts[np.lexsort(pts[:, :2].T[::-1]), :2], atol=1e-6)
        np.testing.assert_allclose(hull[:, 0].min() + 0.1, pose[0], atol=1e-6)
        np.testing.assert_allclose(hull[:, 0].max() - 0.1, pose[0], atol=1e-6)
        arrows = np.asarray(s["/overlay/forces/arrows"]["points"]).reshape(-1, 2, 3)
        np.testing.assert_allclose(np.sort(arrows[:, 0, 0]), np.sort(pts[:, 0]), atol=1e-6)
        # the offline page's recording holds the same frame
        p = viewer.scene_at(page, page["frames"][k])
        assert p["/overlay/time"]["text"] == s["/overlay/time"]["text"]
        np.testing.assert_allclose(p[base]["position"], pose)
        np.testing.assert_array_equal(p["/overlay/support/polygon"]["points"],
                                      s["/overlay/support/polygon"]["points"])


def test_serve_recording_over_http(scene_run_file, tmp_path):
    rec = tmp_path / "r.viser"
    viewer.export(scene_run_file, rec)
    httpd = viewer.serve_recording(rec, host="127.0.0.1", port=free_port())
    try:
        base = f"http://127.0.0.1:{httpd.server_address[1]}"
        assert urllib.request.urlopen(base + "/").read().startswith(b"<!doctype html>")
        assert urllib.request.urlopen(base + "/recording.viser").read() == rec.read_bytes()
    finally:
        httpd.shutdown()
        httpd.server_close()


def _bad_run(tmp_path, scene_model, name, change):
    arrays = synthetic_run(scene_model.mjmodel, scene_model.xml)
    change(arrays)
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("name, change, expect", [
    ("missing.npz", lambda a: a.pop("com"), "missing key(s) com"),
    ("shape.npz", lambda a: a.update(qvel=a["qvel"][:-1]), "'qvel' has shape (29, 14)"),
    ("points.npz", lambda a: a.update(contact_pos=a["contact_pos"][:, :3]),
     "'contact_pos' has P=3"),
])
def test_bad_run_files_exit_2_with_one_clear_line(tmp_path, capsys, scene_model, name, change,
                                                  expect):
    path = _bad_run(tmp_path, scene_model, name, change)
    assert cli.main(["view", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxsim: error:") and expect in err and "\n" not in err, err


def test_cli_errors_missing_file_and_model_mismatch(tmp_path, capsys, scene_run_file):
    assert cli.main(["view", str(tmp_path / "nope.npz")]) == 2
    assert "run file not found" in capsys.readouterr().err
    assert cli.main(["view", str(scene_run_file), "--model", "humanoid"]) == 2
    err = capsys.readouterr().err
    assert "nq=" in err and "humanoid" in err
    assert cli.main(["view", str(scene_run_file), "--export", str(tmp_path / "x.mp4")]) == 2
    assert "expected a .viser file name" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing written


# ---------------------------------------------------------------------------------------------
# a real browser


def _chromium() -> str | None:
    path = os.environ.get("JAXSIM_CHROMIUM") or shutil.which("chromium") or \
        shutil.which("chromium-browser")
    return path if path and os.path.exists(path) else None


@pytest.fixture(scope="module")
def browser():
    exe = _chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        exe = None
    if exe is None:
        if os.environ.get("JAXSIM_REQUIRE_BROWSER") == "1":
            pytest.fail("chromium or playwright missing (apt-get install chromium; "
                        "pip install playwright)")
        pytest.skip("no chromium binary / playwright package: browser tests skipped")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=BROWSER_ARGS)
        yield b
        b.close()


def _robot_pixels(png: bytes) -> int:
    """Pixels of the humanoid's blue torso (0.16, 0.33, 0.6): blue well above red and green.
    The floor, grid, sky and the GUI are grey/white."""
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return int(np.sum((a[..., 2] - a[..., 0] > 50) & (a[..., 2] - a[..., 1] > 25)))


# Hide every DOM element but the WebGL canvas (GUI panel, notifications, labels, playback bar):
# the screenshot then holds rendered 3-D pixels only.
_CANVAS_ONLY = ("*:not(canvas) { visibility: hidden !important; } "
                "canvas { visibility: visible !important; }")
VIEWPORT = {"width": 480, "height": 360}  # software WebGL: cost grows with the pixel count


def _wait_for_robot(page, timeout=45.0) -> bytes:
    page.add_style_tag(content=_CANVAS_ONLY)
    start, png = time.time(), b""
    while time.time() - start < timeout:
        png = page.screenshot()
        if _robot_pixels(png) > 100:
            return png
        time.sleep(0.5)
    return png


def _assert_not_blank(png: bytes):
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("L")).astype(float)
    assert a.std() > 5.0, f"blank canvas (pixel std {a.std():.2f})"
    assert _robot_pixels(png) > 100, "robot not rendered"


def test_browser_live_viewer(browser, humanoid_run_file, humanoid):
    run, loaded = viewer.load_run(humanoid_run_file)
    # no HDRI lighting here: its prefiltering costs ~10 s of CPU in software WebGL (the offline
    # HTML test below keeps the default, so the default look is exercised in a browser too)
    v = viewer.Viewer(run, loaded, host="127.0.0.1", port=free_port(), environment_map=False)
    page = browser.new_page(viewport=VIEWPORT)
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    try:
        mjm = humanoid.mjmodel
        for b in range(1, mjm.nbody):  # the robot's nodes on the server
            assert node(v, f"/robot/{viewer.body_node_name(mjm, b)}") is not None
        page.goto(v.url)
        page.wait_for_selector("canvas", timeout=30_000)
        deadline = time.time() + 30
        while not v.server.get_clients() and time.time() < deadline:
            time.sleep(0.1)
        assert v.server.get_clients(), "the page did not connect"
        png = _wait_for_robot(page)
        _assert_not_blank(png)
        shank = v.bodies["l_shank"]
        before = shank.position.copy()
        v.gui.frame_slider.value = v.num_frames - 1
        assert np.linalg.norm(shank.position - before) > 0.1
        assert all(u.startswith((v.url, "data:", "blob:")) for u in requests), \
            [u for u in requests if not u.startswith(v.url)]
    finally:
        page.close()
        v.stop()


def test_browser_offline_html(browser, humanoid_run_file, tmp_path):
    html = tmp_path / "humanoid.html"
    viewer.export(humanoid_run_file, html_path=html)
    context = browser.new_context(viewport=VIEWPORT, offline=True)
    network = []

    def route(r):
        url = r.request.url
        if url.startswith(("http:", "https:", "ws:", "wss:")):
            network.append(url)
            return r.abort()
        return r.continue_()

    context.route("**/*", route)
    page = context.new_page()
    try:
        page.goto(html.as_uri())
        page.wait_for_selector("canvas", timeout=30_000)
        _assert_not_blank(_wait_for_robot(page))
        assert network == [], network
    finally:
        context.close()


def test_browser_plays_viser_recording(browser, humanoid_run_file, tmp_path):
    rec = tmp_path / "humanoid.viser"
    viewer.export(humanoid_run_file, rec, environment_map=False)
    httpd = viewer.serve_recording(rec, host="127.0.0.1", port=free_port())
    base = f"http://127.0.0.1:{httpd.server_address[1]}"
    page = browser.new_page(viewport=VIEWPORT)
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    try:
        page.goto(base + "/?playbackPath=/recording.viser")
        page.wait_for_selector("canvas", timeout=30_000)
        _assert_not_blank(_wait_for_robot(page))
        assert base + "/recording.viser" in requests
        assert all(u.startswith((base, "data:", "blob:")) for u in requests), requests
    finally:
        page.close()
        httpd.shutdown()
        httpd.server_close()
