"""The operator's console in the browser: a viser server around a :class:`~robustik.viz.teleop.TeleopLoop`.

What a browser shows (every tab sees the same arm, plots and figures):

- the arm (:mod:`robustik.viz.arm`), its joints coloured by how much the scheme holds them back
  (joint weight) or how near they are to a limit, and the commanded pose as a small frame;
- for the tab that has control, a transform gizmo at the tool: the master device. The arm follows
  it while it is held, or while the deadman toggle is on; released, the arm holds;
- live plots (uPlot) of the damping, the joint weights, the singularity distances, the position and
  rotation error of the task's rows (a rotation the task leaves free is marked so, not plotted as
  an error) and the speed use, and each joint's position against its limits;
- the control thread's period (p50, p99 against the nominal period), measured as it runs;
- controls: e-stop (any tab) and its release, hold, deadman, take or hand over control, scheme,
  rate, speed limits, refine, the task (full pose, position only, position and the tool's z axis)
  and the redundancy objective (where the arm has joints to spare for the task), reset to a
  posture, and the demo's scenarios to play.

Needs the ``view`` extra (viser); see ``robustik view --help``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robustik.errors import RobustikError
from robustik.spatial import FloatArray
from robustik.viz import require
from robustik.viz.arm import ArmVisual, pose_from_wxyz, wxyz_from_matrix
from robustik.viz.teleop import (
    REDUNDANCY,
    SCHEMES,
    TASKS,
    ControlRefused,
    LocalBackend,
    TeleopLoop,
    format_flags,
    limit_nearness,
    postures,
    scenario_script,
)

__all__ = ["Console"]

_FOV = math.radians(50.0)  # the camera's vertical field of view
_PLOT_WINDOW_S = 5.0  # seconds shown in the plots
_PLOT_POINTS = 200  # points per series sent to the browser
_UPDATE_HZ = 20.0  # the scene and the figures [Hz]
_PLOT_EVERY = 5  # plots every 5th update (4 Hz): each data update redraws a uPlot chart, and at 20 Hz
# the redraws stall a software-rendering browser (docs/benchmarks/recorded.md)
_TASK_BY_LABEL = {preset.label: name for name, preset in TASKS.items()}
_PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
)


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def _joint_colour(weight: float, near: float) -> tuple[int, int, int]:
    """Blue-grey for a free joint far from its limits, to red as it is held back or nears a limit."""
    held = 0.0 if not math.isfinite(weight) else min(1.0, max(0.0, 1.0 - weight))
    s = max(held, near)
    s = round(s * 8.0) / 8.0  # a few levels: the colour is resent only when it changes
    free, red = np.array((110, 150, 200)), np.array((230, 40, 30))
    c = (1.0 - s) * free + s * red
    return (int(c[0]), int(c[1]), int(c[2]))


class Console:
    """The viser server of the console.

    Args:
        loop: The control loop (started by :meth:`start` when not running).
        visual: What to draw of the arm.
        host: Address to serve on (loopback by default: the console commands an arm).
        port: Port; 0 picks a free one.
        scenarios: Names of the scenarios the player offers (the demo's by default).

    Raises:
        MissingExtra: viser is not installed (``pip install 'robustik[view]'``).
    """

    def __init__(
        self,
        loop: TeleopLoop,
        visual: ArmVisual,
        host: str = "127.0.0.1",
        port: int = 8080,
        scenarios: tuple[str, ...] | None = None,
    ) -> None:
        viser = require("viser", "view")
        self.loop = loop
        self.visual = visual
        self.robot = loop.robot
        if scenarios is None:
            from robustik.sim.scenarios import SCENARIOS

            scenarios = tuple(SCENARIOS)
        self._scenarios = scenarios
        self._postures = postures(self.robot)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="medium", dark_mode=False)
        self._gizmos: dict[int, Any] = {}
        self._client_gui: dict[int, list[Any]] = {}
        self._dragging: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._colours: list[tuple[int, int, int] | None] = [None] * self.robot.n
        self._frame_cache: FloatArray | None = None
        self._command_cache: FloatArray | None = None
        self._errors_task: str | None = None  # the task the error plot's labels were made for
        self.updates = 0  # scene updates sent (the page's figures read it)
        self._build_scene()
        self._build_gui()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    # --- the page -----------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The address to open in a browser."""
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def _view(self) -> tuple[FloatArray, FloatArray]:
        """Camera position and look-at point that frame the arm, its tool's gizmo and the base.

        The arm (at its current q) fills about two thirds of the view's height, seen from the front
        left and a little above, and sits left of the middle: the control panel covers the right.
        """
        frames = self.visual.frames(self.loop.q)
        T = self.robot.fk(self.loop.q)
        gizmo = 0.25 * self.robot.reach
        pts = np.concatenate([frames[:, :3, 3], [T[:3, 3] + gizmo, T[:3, 3] - gizmo, np.zeros(3)]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.3 * self.robot.reach)
        distance = 1.5 * radius / math.tan(_FOV / 2.0)
        azimuth, elevation = math.radians(-60.0), math.radians(20.0)
        c, s = math.cos(elevation), math.sin(elevation)
        direction = np.array([c * math.cos(azimuth), c * math.sin(azimuth), s])
        right = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])  # the view's right, horizontal
        look_at = centre + 0.7 * radius * right
        return look_at + distance * direction, look_at

    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        scene.configure_default_lights(cast_shadow=False)  # shadows cost most of a software renderer's frame
        scene.configure_environment_map(hdri=None)  # the default lights only: more contrast
        position, look_at = self._view()
        self.server.initial_camera.position = tuple(position)
        self.server.initial_camera.look_at = tuple(look_at)
        self.server.initial_camera.fov = _FOV
        reach = self.robot.reach
        scene.add_grid("/floor", width=3 * reach, height=3 * reach, cell_size=0.1, position=(0.0, 0.0, 0.0))
        self._frames: list[Any] = []
        frames = self.visual.frames(self.loop.q)
        for i in range(frames.shape[0]):
            self._frames.append(
                scene.add_frame(
                    f"/arm/f{i}", show_axes=False, wxyz=wxyz_from_matrix(frames[i]), position=frames[i][:3, 3]
                )
            )
        import trimesh

        handles: list[Any] = []
        for k, part in enumerate(self.visual.parts):
            name = f"/arm/f{part.frame}/p{k}"
            wxyz, pos = wxyz_from_matrix(part.pose), part.pose[:3, 3]
            if part.kind == "mesh":
                mesh = part.mesh
                if not isinstance(getattr(mesh, "visual", None), trimesh.visual.TextureVisuals):
                    mesh = mesh.copy()
                    mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=(*part.color, 255))
                handles.append(scene.add_mesh_trimesh(name, mesh, wxyz=wxyz, position=pos, cast_shadow=False))
            elif part.kind == "cylinder":
                r, length = part.size
                handles.append(
                    scene.add_cylinder(
                        name,
                        radius=r,
                        height=length,
                        color=part.color,
                        wxyz=wxyz,
                        position=pos,
                        cast_shadow=False,
                    )
                )
            else:
                handles.append(
                    scene.add_icosphere(
                        name,
                        radius=part.size[0],
                        color=part.color,
                        wxyz=wxyz,
                        position=pos,
                        cast_shadow=False,
                    )
                )
        # What shows each joint's weight and limit nearness: its housing, or a marker on the meshes.
        self._markers: list[Any] = [None] * self.robot.n
        for k, part in enumerate(self.visual.parts):
            if part.joint is not None:
                self._markers[part.joint] = handles[k]
        self._marker_at_joint = [m is None for m in self._markers]
        for i in range(self.robot.n):
            if self._markers[i] is None:
                self._markers[i] = scene.add_icosphere(
                    f"/joints/j{i}",
                    radius=0.03 * reach,
                    color=_joint_colour(1.0, 0.0),
                    opacity=0.85,
                    subdivisions=2,
                    cast_shadow=False,
                )
        T = self.loop.command_pose
        self._command = scene.add_frame(
            "/command",
            axes_length=0.1 * reach,
            axes_radius=0.006 * reach,
            wxyz=wxyz_from_matrix(T),
            position=T[:3, 3],
        )

    def _build_gui(self) -> None:
        gui = self.server.gui
        loop = self.loop
        backend = loop.backend
        where = getattr(backend, "address", None)
        title = f"robustik console: {self.robot.name} ({self.robot.n} joints)"
        gui.add_markdown(
            f"**{title}**, drawn with {self.visual.source}" + (f"; server {where}" if where else "")
        )
        self._status = gui.add_markdown("starting", order=1)
        with gui.add_folder("Operator"):
            self._estop = gui.add_button("E-STOP", color="red", icon=None)
            self._release = gui.add_button("Release e-stop", color="gray")
            self._hold = gui.add_button("Hold")
            self._deadman = gui.add_checkbox(
                "Deadman (follow the gizmo without holding it)", initial_value=False
            )
        self._estop.on_click(lambda e: self._do(e, lambda c: loop.estop()))
        self._release.on_click(lambda e: self._do(e, loop.release_estop))
        self._hold.on_click(lambda e: self._do(e, loop.hold))
        self._deadman_shown = False
        self._deadman.on_update(self._deadman_changed)
        with gui.add_folder("Controller"):
            if isinstance(backend, LocalBackend):
                self._scheme = gui.add_dropdown("Scheme", SCHEMES, initial_value=backend.scheme_name)
                self._rate = gui.add_number(
                    "Rate [Hz]", initial_value=backend.rate_hz, min=10.0, max=2000.0, step=10.0
                )
                self._speed = gui.add_slider(
                    "Speed limits (x the robot's)", 0.05, 1.0, 0.05, backend.speed_scale
                )
                self._refine = gui.add_slider("Refine (Newton steps)", 0, 5, 1, backend.refine)
                self._task = gui.add_dropdown(
                    "Task", tuple(p.label for p in TASKS.values()), initial_value=backend.task_preset.label
                )
                self._redundancy = gui.add_dropdown(
                    "Redundancy", REDUNDANCY, initial_value=backend.redundancy, disabled=not backend.redundant
                )
                # An arm with no more joints than any task's rows has no spare motion: no objective.
                self._redundancy.visible = self.robot.n > min(p.rows for p in TASKS.values())
                self._redundancy_note = gui.add_markdown(self._redundancy_text(backend.task))
                self._task.on_update(self._task_selected)
                apply = gui.add_button("Apply settings")
                apply.on_click(self._apply)
            else:
                gui.add_markdown(
                    "The server's scheme, rate, limits, task and redundancy objective are its own."
                )
            self._running = gui.add_markdown(self._running_text())
        with gui.add_folder("Posture and scenarios"):
            self._posture = gui.add_dropdown("Posture", tuple(self._postures), initial_value="nominal")
            reset = gui.add_button("Reset to posture")
            reset.on_click(self._reset)
            self._scenario = gui.add_dropdown("Scenario", self._scenarios, initial_value=self._scenarios[0])
            play = gui.add_button("Play scenario")
            play.on_click(self._play)
            self._progress = gui.add_markdown("no scenario playing")
        with gui.add_folder("Live plots"):
            self._plots = self._make_plots()
            self._limits = gui.add_html(self._limits_html(loop.q, np.zeros(self.robot.n)))
        self._timing = gui.add_markdown("period: measuring")

    def _make_plots(self) -> dict[str, Any]:
        gui = self.server.gui
        n = self.robot.n
        regions = self.loop.backend.region_names
        x = np.zeros(2)

        def plot(title: str, labels: list[str], height: int = 140, log: bool = False) -> Any:
            series = [{"label": "t [s]"}] + [
                {"label": label, "stroke": _hex(_PALETTE[k % len(_PALETTE)]), "width": 1.5}
                for k, label in enumerate(labels)
            ]
            scales = {"x": {"time": False}, "y": {"distr": 3} if log else {"auto": True}}
            return gui.add_uplot(
                data=(x, *([np.zeros(2)] * len(labels))),
                series=tuple(series),
                title=title,
                scales=scales,
                legend={"show": True},
                height=height,
                aspect=2.0,
            )

        return {
            "damping": plot("damping alpha", ["alpha"]),
            "weights": plot("joint weights", [f"w{i + 1}" for i in range(n)]),
            "distances": plot("singularity distances", list(regions) or ["none"]),
            "errors": plot("tracking error (the task's rows)", list(self._error_labels())),
            "speed": plot("speed use (of each limit)", [f"q{i + 1}" for i in range(n)]),
        }

    def _task_name(self) -> str:
        """The task being run (a server's: the full pose, as far as the console knows)."""
        return str(getattr(self.loop.backend, "task", "pose"))

    def _error_labels(self) -> tuple[str, str]:
        """The error plot's series: a rotation the task leaves free is marked, not plotted."""
        preset = TASKS[self._task_name()]
        if not preset.rotation:
            return ("position [mm]", "rotation: free (not in the task)")
        if preset.rows < 6:  # the tool's z axis: its direction's error, the roll about it free
            return ("position [mm]", "tool axis [deg] (roll free)")
        return ("position [mm]", "rotation [deg]")

    def _redundancy_text(self, task: str) -> str:
        """Whether the redundancy objective acts with ``task`` on this arm, in words."""
        n, rows = self.robot.n, TASKS[task].rows
        if n > rows:
            return f"Redundancy: {n} joints, {rows} task rows: {n - rows} to spare for the objective."
        return (
            f"Redundancy: no effect: {n} joints, {rows} task rows, no joint to spare (choose a smaller task)."
        )

    def _running_text(self) -> str:
        """The controller being run, in one line."""
        b = self.loop.backend
        if not isinstance(b, LocalBackend):
            return f"**running**: the server's controller at {b.rate_hz:g} Hz"
        preset = b.task_preset
        objective = b.redundancy if b.redundant else f"{b.redundancy} (no effect)"
        return (
            f"**running**: scheme {b.scheme_name} · {b.rate_hz:g} Hz · task: {preset.label} "
            f"({preset.rows} rows, {preset.frame} frame) · redundancy: {objective}"
        )

    def _limits_html(self, q: FloatArray, speed_use: FloatArray) -> str:
        robot = self.robot
        near = limit_nearness(robot, q)
        rows = []
        for i in range(robot.n):
            lo, hi = robot.lower[i], robot.upper[i]
            frac = 0.5 if not (math.isfinite(lo) and math.isfinite(hi)) else (q[i] - lo) / (hi - lo)
            colour = _hex(_joint_colour(1.0, float(near[i])))
            rows.append(
                f"<div style='display:flex;align-items:center;gap:6px;font:12px sans-serif'>"
                f"<span style='width:24px'>q{i + 1}</span>"
                f"<div style='flex:1;height:10px;background:#eee;position:relative;border:1px solid #ccc'>"
                f"<div data-joint='{i}' data-near='{near[i]:.3f}' "
                f"style='position:absolute;left:{100 * frac:.1f}%;"
                f"top:-2px;width:6px;height:14px;margin-left:-3px;background:{colour}'></div></div>"
                f"<span style='width:112px;text-align:right'>{math.degrees(q[i]):7.1f}&deg; "
                f"{100 * speed_use[i]:3.0f}% v</span></div>"
            )
        return "<div id='robustik-limits'><b>joint positions against limits</b>" + "".join(rows) + "</div>"

    # --- clients ------------------------------------------------------------------------------

    def _connect(self, client: Any) -> None:
        self.loop.take_control(client.client_id)
        self._refresh_clients()

    def _disconnect(self, client: Any) -> None:
        cid = client.client_id
        self.loop.disconnect(cid)
        self._gizmos.pop(cid, None)
        self._client_gui.pop(cid, None)
        if self._dragging == cid:
            self._dragging = None
        self._refresh_clients()

    def _refresh_clients(self) -> None:
        """Give the owner a gizmo and the hand-over button, the others a take-control button."""
        clients = self.server.get_clients()
        owner = self.loop.owner
        for cid, client in clients.items():
            has = cid in self._gizmos
            if cid == owner and not has:
                self._add_gizmo(client)
            elif cid != owner and has:
                self._gizmos.pop(cid).remove()
            for handle in self._client_gui.pop(cid, []):
                handle.remove()
            if cid == owner:
                text = client.gui.add_markdown("**You have control.** Drag the gizmo at the tool.", order=0.5)
                button = client.gui.add_button("Hand over control", order=0.6)
                button.on_click(lambda e: self._do(e, self._hand_over))
            else:
                who = "nobody" if owner is None else f"client {owner}"
                text = client.gui.add_markdown(f"**Watching**: {who} has control.", order=0.5)
                button = client.gui.add_button("Take control", order=0.6, disabled=owner is not None)
                button.on_click(lambda e: self._do(e, self._take))
            self._client_gui[cid] = [text, button]

    def _take(self, client: int | None) -> None:
        if client is None or not self.loop.take_control(client):
            raise ControlRefused(f"client {self.loop.owner} has control; it must hand it over first")
        self._refresh_clients()

    def _hand_over(self, client: int | None) -> None:
        self.loop.hand_over(client)  # type: ignore[arg-type]
        self._refresh_clients()

    def _add_gizmo(self, client: Any) -> None:
        T = self.loop.command_pose
        gizmo = client.scene.add_transform_controls(
            "/gizmo",
            scale=0.25 * self.robot.reach,
            wxyz=wxyz_from_matrix(T),
            position=T[:3, 3],
            depth_test=False,
            line_width=4.0,
        )
        cid = client.client_id

        def moved(event: Any) -> None:
            pose = pose_from_wxyz(event.target.wxyz, event.target.position)
            try:
                self.loop.set_device(cid, pose)
                if event.phase == "start":
                    self._dragging = cid
                    self.loop.grab(cid, True)
                elif event.phase == "end":
                    self._dragging = None
                    self.loop.grab(cid, False)
            except RobustikError as exc:
                self._dragging = None
                client.add_notification("Not commanded", str(exc), color="red", auto_close_seconds=4.0)

        gizmo.on_update(moved)
        self._gizmos[cid] = gizmo

    # --- controls -----------------------------------------------------------------------------

    def _do(self, event: Any, action: Callable[[int | None], None]) -> None:
        """Run an operator action for the event's client; a refusal is shown to that client."""
        try:
            action(event.client_id)
        except RobustikError as exc:
            if event.client is not None:
                event.client.add_notification("Refused", str(exc), color="red", auto_close_seconds=5.0)

    def _deadman_changed(self, event: Any) -> None:
        value = bool(event.target.value)
        if value == self.loop.deadman:
            return
        try:
            self.loop.set_deadman(event.client_id, value)
            self._deadman_shown = value
        except RobustikError as exc:
            self._deadman.value = self._deadman_shown = self.loop.deadman
            if event.client is not None:
                event.client.add_notification("Refused", str(exc), color="red", auto_close_seconds=5.0)

    def _show_settings(self) -> None:
        """The panel's settings as those of the controller being run (after a swap)."""
        b = self.loop.backend
        if not isinstance(b, LocalBackend):
            return
        shown = (
            (self._scheme, b.scheme_name),
            (self._rate, b.rate_hz),
            (self._speed, b.speed_scale),
            (self._refine, b.refine),
            (self._task, b.task_preset.label),
            (self._redundancy, b.redundancy),
        )
        for handle, value in shown:
            if handle.value != value:
                handle.value = value
        self._redundancy.disabled = not b.redundant
        self._redundancy_note.content = self._redundancy_text(b.task)

    def _task_selected(self, event: Any) -> None:
        """The task chosen (not yet applied): whether the redundancy objective would act."""
        task = _TASK_BY_LABEL[str(self._task.value)]
        self._redundancy.disabled = self.robot.n <= TASKS[task].rows
        self._redundancy_note.content = self._redundancy_text(task)

    def _apply(self, event: Any) -> None:
        settings = {
            "scheme": str(self._scheme.value),
            "rate_hz": float(self._rate.value),
            "speed_scale": float(self._speed.value),
            "refine": int(self._refine.value),
            "task": _TASK_BY_LABEL[str(self._task.value)],
            "redundancy": str(self._redundancy.value),
        }
        self._do(event, lambda c: self.loop.configure(c, **settings))

    def _reset(self, event: Any) -> None:
        q0 = self._postures[str(self._posture.value)]
        self._do(event, lambda c: self.loop.reset(c, q0))

    def _play(self, event: Any) -> None:
        name = str(self._scenario.value)

        def start(client: int | None) -> None:
            self.loop.require_owner(client, "play")
            script = scenario_script(self.robot, name, self.loop.q, self.loop.backend.rate_hz)
            self.loop.play(client, name, script)

        self._do(event, start)

    # --- the update thread --------------------------------------------------------------------

    def start(self) -> None:
        """Start the control loop (if needed) and the thread that updates the page."""
        if not self.loop.running:
            self.loop.start()
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="robustik-console", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop the threads and the server."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.loop.stop()
        self.server.stop()

    def _run(self) -> None:
        period = 1.0 / _UPDATE_HZ
        tick = 0
        while not self._stop.wait(period):
            try:
                self.update(plots=tick % _PLOT_EVERY == 0)
            except Exception as exc:  # pragma: no cover - a page that fails to update says why
                self._status.content = f"update failed: {exc}"
            tick += 1

    def update(self, plots: bool = True) -> None:
        """Send the arm's pose, the markers, the gizmo, the figures and (if ``plots``) the plots."""
        loop = self.loop
        q = loop.q
        h = loop.history.last(1)
        weights = h["joint_weights"][-1] if len(h["t"]) else np.ones(self.robot.n)
        speed = h["speed_use"][-1] if len(h["t"]) else np.zeros(self.robot.n)
        flags = int(h["flags"][-1]) if len(h["t"]) else 0
        frames = self.visual.frames(q)
        with self.server.atomic():
            moved = self._frame_cache is None or np.max(np.abs(frames - self._frame_cache)) > 1e-5
            if moved:
                for handle, F in zip(self._frames, frames, strict=True):
                    handle.wxyz = wxyz_from_matrix(F)
                    handle.position = F[:3, 3]
                self._frame_cache = frames
            origins, _ = self.robot.joint_axes(q)
            near = limit_nearness(self.robot, q)
            for i, marker in enumerate(self._markers):
                if self._marker_at_joint[i] and moved:
                    marker.position = origins[i]
                colour = _joint_colour(float(weights[i]), float(near[i]))
                if colour != self._colours[i]:
                    marker.color = colour
                    self._colours[i] = colour
            T = loop.command_pose
            if self._command_cache is None or np.max(np.abs(T - self._command_cache)) > 1e-7:
                self._command.wxyz = wxyz_from_matrix(T)
                self._command.position = T[:3, 3]
                self._command_cache = T
            for cid, gizmo in list(self._gizmos.items()):
                if self._dragging != cid and loop.mode != "follow":
                    if np.max(np.abs(pose_from_wxyz(gizmo.wxyz, gizmo.position) - T)) > 1e-6:
                        gizmo.wxyz = wxyz_from_matrix(T)
                        gizmo.position = T[:3, 3]
        mode = loop.mode
        owner = "nobody" if loop.owner is None else f"client {loop.owner}"
        name, k, total = loop.script
        status = (
            f"**mode: {mode.upper()}** · control: {owner} · deadman {'on' if loop.deadman else 'off'} · "
            f"damping {h['damping'][-1] if len(h['t']) else 0.0:.4g} · {format_flags(flags)}"
        )
        if status != self._status.content:  # each change is a message to every tab
            self._status.content = status
        if loop.deadman != self._deadman_shown:  # the loop switched it off (hold, e-stop, hand-over)
            self._deadman.value = self._deadman_shown = loop.deadman
        progress = f"playing **{name}**: step {k} of {total}" if total else "no scenario playing"
        if progress != self._progress.content:
            self._progress.content = progress
        running = self._running_text()
        if running != self._running.content:  # a new controller is in place
            self._running.content = running
            self._show_settings()
        self.updates += 1
        if plots:
            self._update_plots(q, speed)

    def _update_plots(self, q: FloatArray, speed: FloatArray) -> None:
        loop = self.loop
        rate = loop.backend.rate_hz
        h = loop.history.last(round(_PLOT_WINDOW_S * rate))
        count = len(h["t"])
        if count < 2:
            return
        idx = np.unique(np.linspace(0, count - 1, min(count, _PLOT_POINTS)).round().astype(int))
        t = h["t"][idx] - h["t"][-1]
        d = h["distances"][idx]
        columns = {
            "damping": [h["damping"][idx]],
            "weights": list(h["joint_weights"][idx].T),
            "distances": list(d.T) if d.shape[1] else [np.zeros(len(idx))],
            "errors": [1e3 * h["pos_error"][idx], np.degrees(h["rot_error"][idx])],
            "speed": list(h["speed_use"][idx].T),
        }
        task = self._task_name()
        if task != self._errors_task:  # the task changed: so do the error plot's labels
            series = [dict(one) for one in self._plots["errors"].series]
            for k, label in enumerate(self._error_labels()):
                series[k + 1]["label"] = label
            series[2]["show"] = TASKS[task].rotation  # a free rotation: struck out in the legend
            self._plots["errors"].series = tuple(series)
            self._errors_task = task
        for key, ys in columns.items():
            self._plots[key].data = (t, *[np.nan_to_num(y, nan=0.0) for y in ys])
        self._limits.content = self._limits_html(q, speed)
        timing = loop.timing()
        self._timing.content = f"**control thread** ({rate:g} Hz): {timing.text()}"
        self.last_timing = timing

    def serve_forever(self) -> None:  # pragma: no cover - interactive
        """Run until interrupted (Ctrl-C)."""
        self.start()
        try:
            while True:
                time.sleep(1.0)
        finally:
            self.close()
