"""Play, compare and export run files in the browser with viser.

Live viewer::

    jaxsim view RUN.npz [--model MODEL] [--port P]

prints ``http://localhost:P`` and serves until Ctrl-C. The model comes from the run file's
``model_xml`` (``--model`` overrides it; its ``nq`` must match the run's ``qpos``).

What is shown:

* every geom of the model (box, sphere, capsule, cylinder, ellipsoid, mesh; world planes as a
  grid floor, world boxes as steps, height fields as a triangle mesh) in its model colour
  (``geom_rgba``, or the material's colour when the geom keeps MuJoCo's default rgba).
  Geometry is added once; each frame only sends body poses (``mujoco.mj_kinematics`` on the
  compiled model: ``xpos``/``xquat`` per body, so geoms follow exactly as in MuJoCo). Free
  bodies that are not the robot (a pushed box) move the same way. Geoms of groups 3-5 are
  added hidden (a checkbox shows them), as in MuJoCo's viewer; fully transparent geoms are
  skipped.
* playback: frame slider, play/pause, speed, loop, step back/forward; a label above the robot
  gives the simulation time.
* overlays (each toggled in the GUI, present when the run has the keys): the CoM (a red
  sphere, a ``CoM`` label drawn over all geometry so it shows through the torso, its ground
  projection -- a red disc on the terrain under it joined to the CoM by a vertical line -- and
  a trail), ``com_ref`` (orange, translucent), ZMP (green disc + trail), ``zmp_ref`` (blue,
  translucent), the support polygon (convex hull of the xy of the contact points carrying
  force, cyan), contact-force arrows (length = force x scale, magenta) and the footstep plan
  (``footsteps``: x, y, z, yaw rectangles, yellow; walking runs' optional ``start_feet``
  (2, 4) are drawn too and their ``footprint`` (length, width) sizes the rectangles, else the
  model's largest foot/sole box).
* batched runs (a leading batch axis): pick a rollout by index, or the min/max of a metric
  (final base height, final CoM height, CoM travel, diverged, first bad step), and show up to
  16 others at once as translucent coloured ghosts spread over that metric's ranking
  (blue = low, red = high).

Export (no server is left running)::

    jaxsim view RUN.npz --export run.viser     # viser scene recording, one frame per saved step
    jaxsim view RUN.npz --html run.html        # self-contained page that plays it offline

* ``run.html``: open the file in a browser (double-click, or ``chromium run.html``). It is
  viser's own single-file client build (JavaScript, zstd decoder and the default environment
  map all inlined; ``StateSerializer.as_html``) with the recording embedded as base64, so it
  needs no server and no network. The recording plays in real time with viser's timeline
  (play/pause, scrub, speed, loop); the timeline reads recording time, the simulation time
  minus the first saved step's.
* ``run.viser``: a zstd-compressed msgpack recording (``server.get_scene_serializer()``). Play
  it with ``jaxsim view run.viser [--port P]`` (serves viser's client and the file locally and
  prints ``http://localhost:P/?playbackPath=/recording.viser``), or put the file next to viser's
  ``client/build/index.html`` behind any static HTTP server and open
  ``index.html?playbackPath=run.viser``. :func:`read_recording` decodes it in Python and
  :func:`scene_at` gives the scene at a recording time.

Every recorded frame holds one saved step's body poses, overlays and time label. viser's
client draws node poses (bodies, markers) in the rendered frame they arrive in and node
properties (label text, trails, support polygon, force arrows) one rendered frame later. At
60 rendered frames per second that is 1/60 s; in a browser rendering in software (headless
Chromium's SwiftShader: one to a few frames per second) the label and those overlays trail the
robot by one such frame during playback (up to about a second of simulation time), and agree
once paused or scrubbed.

Meshes are sent as plain vertex/face arrays (``add_mesh_simple``), never Draco-compressed GLB:
viser's client would fetch the Draco decoder from the internet.

Modules: :mod:`~jaxsim.viewer.rollout` (run files, kinematics, metrics),
:mod:`~jaxsim.viewer.scene` (geometry, body trees, terrain), :mod:`~jaxsim.viewer.overlays`,
:mod:`~jaxsim.viewer.ghosts`, :mod:`~jaxsim.viewer.playback`, :mod:`~jaxsim.viewer.gui`,
:mod:`~jaxsim.viewer.app` (:class:`Viewer`), :mod:`~jaxsim.viewer.export` and
:mod:`~jaxsim.viewer.command` (the CLI).

Python API: :func:`load_run`, :class:`Viewer` (``show_frame``, ``set_rollout``,
``set_ghosts``, ``play``/``pause``, ``stop``, ``rollout_data``), :func:`export`,
:func:`read_recording`, :func:`scene_at`, :func:`serve_recording`, :func:`view_command` (the
CLI); scene node names :func:`body_node_name` and :func:`geom_node_name`.
"""

from jaxsim.viewer.app import Viewer
from jaxsim.viewer.command import view_command
from jaxsim.viewer.export import export, read_recording, scene_at, serve_recording
from jaxsim.viewer.overlays import convex_hull_xy
from jaxsim.viewer.rollout import RolloutData, body_poses, load_run, rollout_metrics
from jaxsim.viewer.scene import body_node_name, geom_node_name

__all__ = [
    "RolloutData",
    "Viewer",
    "body_node_name",
    "body_poses",
    "convex_hull_xy",
    "export",
    "geom_node_name",
    "load_run",
    "read_recording",
    "rollout_metrics",
    "scene_at",
    "serve_recording",
    "view_command",
]
