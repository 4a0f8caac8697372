"""The console's 3D scene, plots and view panel, drawn from a :class:`~console.view.SceneFrame`.

One renderer serves the live console and ``ahg replay``: it creates every node
once (room, zones, city under its ``T_VP^-1`` frame, user, robot, ``r*``,
goal, arc, leash, dog, trails) and :meth:`SceneRenderer.draw` updates them
in place from a frame, whichever source made it. The caller owns the thread
that calls it (the console's render thread) and wraps calls in
``server.atomic()``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import trimesh
import viser
import viser.uplot

from console.assigned import Assigned, wxyz_mrad, xyz_mm
from console.geometry import (
    Trail,
    arc_points,
    city_frame_pose,
    offset_ring,
    polyline_segments,
    ring_segments,
    tension_color,
)
from console.view import SceneFrame
from controller.core.city import OBSTACLE_MIN_HEIGHT_M, City
from controller.core.frames import Pose2
from controller.core.room import Room

__all__ = ["CITY_SINK_M", "LAYERS", "TRAIL_EVERY", "SceneRenderer", "UserTrails"]

CITY_SINK_M = 0.16
"""The city is drawn this much below the room's floor so the room's markings
(drawn at z = 0.02 m) stay visible over the city's 0.15 m sidewalk slabs."""

COLOR_BOUNDARY = (235, 235, 235)
COLOR_RESET_BUFFER = (255, 140, 0)
COLOR_GUIDANCE = (40, 190, 230)
COLOR_USER = (70, 120, 240)
COLOR_USER_RESET = (255, 140, 0)
COLOR_ROBOT = (250, 250, 250)
COLOR_R_STAR = (220, 60, 220)
COLOR_GOAL = (60, 200, 90)
COLOR_ARC = (60, 200, 90)
COLOR_DOG = (170, 110, 50)
COLOR_DOG_GOAL = (255, 210, 0)
COLOR_TRAIL_P = (70, 120, 240)
COLOR_TRAIL_V = (255, 210, 0)
USER_COLORS = ((70, 120, 240), (40, 170, 90), (190, 70, 200), (230, 150, 30))
"""One colour per user of a shared room, in the controller's user order (the first is
the single user's blue); a user's robot and dog carry the same colour."""

OTHER_NODES = ("user", "robot", "dog", "leash")
"""The top nodes of another user (:meth:`SceneRenderer._other_nodes`)."""

TRAIL_EVERY = 8
"""Trails are sent every this many render frames (2.5 Hz at 20 Hz)."""

LAYERS = (
    "Room zones",
    "City floors",
    "City buildings",
    "City goals",
    "User",
    "Robot",
    "Leash",
    "Dog",
    "Physical trail",
    "Virtual trail",
    "Other users",
)


def _segment(a: tuple[float, float, float], b: tuple[float, float, float]) -> np.ndarray:
    """One line segment from ``a`` to ``b`` (m) as viser's (1, 2, 3) float32 points."""
    return np.array([[a, b]], np.float32)


def _leash_points(hand: Any, robot: Any) -> np.ndarray:
    """The leash from the hand (drawn at 0.95 m) to the robot's collar (0.1 m), to the mm."""
    return _segment(xyz_mm(hand.x_m, hand.y_m, 0.95), xyz_mm(robot.x_m, robot.y_m, 0.1))


class UserTrails:
    """One user's physical (P) and virtual (V) trails, started afresh on a new key
    (another session, another user followed)."""

    def __init__(self, capacity: int) -> None:
        self.p = Trail(capacity, min_step_m=0.05, z_m=0.03)
        self.v = Trail(capacity, min_step_m=0.05, z_m=CITY_SINK_M + 0.04)
        self.key: int | None = None

    def add(self, key: int, user_P: Pose2 | None, user_V: Pose2 | None) -> None:
        """The user's positions now (m; either may be missing)."""
        if key != self.key:
            self.key = key
            self.p.clear()
            self.v.clear()
        if user_P is not None:
            self.p.add(user_P.x_m, user_P.y_m)
        if user_V is not None:
            self.v.add(user_V.x_m, user_V.y_m)


class SceneRenderer:
    """The scene nodes of one viser server and the code that draws a frame into them.

    ``zones`` are the initial ``(reset_buffer_m, guidance_trigger_distance_m)``;
    the zones are redrawn when a frame brings other values. ``trail_points``
    is the capacity of each trail.

    ``overlay`` is another renderer's layer switches: this one then draws on one
    browser (``server`` is a ``viser.ClientHandle``) only the nodes that depend
    on who is followed (the city's frame, the user, robot, dog, leash, trails,
    the other users), under the same names, so for that browser they shadow the
    shared ones (viser 1.1's client-scoped nodes) while the room, the city's
    meshes and every other browser keep the shared scene.
    """

    def __init__(
        self,
        server: viser.ViserServer | viser.ClientHandle,
        room: Room,
        city: City | None,
        *,
        zones: tuple[float, float],
        trail_points: int = 1200,
        overlay: dict[str, bool] | None = None,
    ) -> None:
        self.server: Any = server
        self.overlay = overlay is not None
        self.room = room
        self.city = city
        self.trails = UserTrails(trail_points)
        """The trails drawn (:meth:`use_trails` may swap in another user's)."""
        self._trail_sent = (-1, -1)
        self._layer_nodes: dict[str, list[Any]] = {name: [] for name in LAYERS}
        self.layer_on: dict[str, bool] = (
            overlay if overlay is not None else dict.fromkeys(LAYERS, True)
        )
        self._present: dict[int, bool] = {}
        self._set = Assigned()
        """Every per-frame assignment to a node goes through this (console/assigned.py)."""
        self._layer_of: dict[int, str] = {}
        self._zones_for = zones
        self.frame: SceneFrame | None = None
        """The frame drawn last (tests and the replay read it)."""
        self.plots: dict[str, Any] = {}
        self._others: dict[str, dict[str, Any]] = {}
        self._user_label: tuple[str, Any] | None = None
        self._build(zones)

    # --- building ----------------------------------------------------------------------
    def _layer(self, name: str, handle: Any) -> Any:
        self._layer_nodes[name].append(handle)
        self._layer_of[id(handle)] = name
        return handle

    def _show(self, handle: Any, present: bool) -> None:
        """Visible when its data exists and its layer is on."""
        self._present[id(handle)] = present
        self._set.put(handle, "visible", present and self.layer_on[self._layer_of[id(handle)]])

    def _build(self, zones: tuple[float, float]) -> None:
        if not self.overlay:
            self._build_room(zones)
        self._build_bodies()

    def _build_room(self, zones: tuple[float, float]) -> None:
        """What no browser's choice of user changes: lights, the room (and, in
        :meth:`_build_bodies`, the city's meshes)."""
        scene = self.server.scene
        room = self.room
        scene.set_up_direction("+z")
        # Shadows and the image-based lighting of viser's default environment map cost
        # the browser a lot per pixel (in headless Chromium's software WebGL they took a
        # frame from ~0.15 s to ~1 s of CPU) and show nothing an experimenter needs;
        # a hemisphere light keeps the flat-shaded city readable.
        scene.configure_default_lights(cast_shadow=False)
        scene.configure_environment_map(hdri=None)
        scene.add_light_hemisphere(
            "/lights/sky", sky_color=(255, 255, 255), ground_color=(90, 90, 100), intensity=1.6
        )
        cx, cy = room.center_xy
        xmin, ymin, xmax, ymax = room.bounds
        self._room_extent_m = max(xmax - xmin, ymax - ymin)
        self._room_mid = ((xmin + xmax) / 2.0, (ymin + ymax) / 2.0)
        self.server.initial_camera.position = self._perspective_eye()
        self.server.initial_camera.look_at = (*self._room_mid, 0.0)

        walls = [ring_segments(room.boundary, 0.02)]
        walls += [ring_segments(o.polygon, 0.02) for o in room.obstacles]
        self._layer(
            "Room zones",
            scene.add_line_segments(
                "/room/boundary", np.concatenate(walls), COLOR_BOUNDARY, thickness=0.04
            ),
        )
        reset_buffer_m, guidance_m = zones
        self.h_reset_zone = self._layer(
            "Room zones",
            scene.add_line_segments(
                "/room/reset_buffer",
                self._zone(reset_buffer_m),
                COLOR_RESET_BUFFER,
                thickness=0.025,
            ),
        )
        self.h_guidance_zone = self._layer(
            "Room zones",
            scene.add_line_segments(
                "/room/guidance_zone", self._zone(guidance_m), COLOR_GUIDANCE, thickness=0.025
            ),
        )
        self._layer(
            "Room zones",
            scene.add_icosphere(
                "/room/center", radius=0.05, color=COLOR_BOUNDARY, position=(cx, cy, 0.02)
            ),
        )
        self._layer(
            "Room zones",
            scene.add_label("/room/label", f"room {room.name}", position=(xmin, ymax + 0.15, 0.0)),
        )

    def _build_bodies(self) -> None:
        """The nodes a frame moves (an overlay's shadow the shared ones of the same name)."""
        scene = self.server.scene
        self.h_city = scene.add_frame("/room/city", show_axes=False)
        if not self.overlay:
            self._add_city()
        self.h_trail_v = self._layer(
            "Virtual trail",
            scene.add_line_segments(
                "/room/city/trail", self.trail_v.segments(), COLOR_TRAIL_V, thickness=0.03
            ),
        )
        self.h_dog = self._layer(
            "Dog", scene.add_frame("/room/city/dog", show_axes=False, visible=False)
        )
        scene.add_box(
            "/room/city/dog/body",
            dimensions=(0.55, 0.22, 0.3),
            color=COLOR_DOG,
            position=(0.0, 0.0, CITY_SINK_M + 0.35),
        )
        scene.add_box(
            "/room/city/dog/head",
            dimensions=(0.18, 0.16, 0.16),
            color=COLOR_DOG,
            position=(0.33, 0.0, CITY_SINK_M + 0.55),
        )
        self.h_dog_goal = self._layer(
            "Dog",
            scene.add_icosphere(
                "/room/city/dog_goal", radius=0.12, color=COLOR_DOG_GOAL, visible=False
            ),
        )
        self.h_dog_line = self._layer(
            "Dog",
            scene.add_line_segments(
                "/room/city/dog_line",
                np.zeros((1, 2, 3)),
                COLOR_DOG_GOAL,
                thickness=0.015,
                visible=False,
            ),
        )

        self.h_trail_p = self._layer(
            "Physical trail",
            scene.add_line_segments(
                "/room/trail", self.trail_p.segments(), COLOR_TRAIL_P, thickness=0.03
            ),
        )
        self.h_user = self._layer(
            "User", scene.add_frame("/room/user", show_axes=False, visible=False)
        )
        self.h_user_body = scene.add_cylinder(
            "/room/user/body",
            radius=0.2,
            height=1.6,
            color=COLOR_USER,
            opacity=0.6,
            position=(0.0, 0.0, 0.8),
        )
        scene.add_box(
            "/room/user/hmd",
            dimensions=(0.22, 0.3, 0.14),
            color=COLOR_USER,
            position=(0.12, 0.0, 1.7),
        )
        scene.add_line_segments(
            "/room/user/heading",
            np.array([[[0, 0, 1.7], [0.7, 0, 1.7]]]),
            COLOR_USER,
            thickness=0.03,
        )
        self.h_robot = self._layer(
            "Robot", scene.add_frame("/room/robot", show_axes=False, visible=False)
        )
        scene.add_box(
            "/room/robot/body",
            dimensions=(0.26, 0.2, 0.1),
            color=COLOR_ROBOT,
            position=(0.0, 0.0, 0.07),
        )
        scene.add_box(
            "/room/robot/front",
            dimensions=(0.04, 0.16, 0.04),
            color=(230, 40, 40),
            position=(0.13, 0.0, 0.12),
        )
        self.h_r_star = self._layer(
            "Robot",
            scene.add_icosphere("/room/r_star", radius=0.07, color=COLOR_R_STAR, visible=False),
        )
        self.h_robot_goal = self._layer(
            "Robot",
            scene.add_cylinder(
                "/room/robot_goal", radius=0.09, height=0.02, color=COLOR_GOAL, visible=False
            ),
        )
        self.h_arc = self._layer(
            "Robot",
            scene.add_line_segments(
                "/room/robot_arc",
                polyline_segments(np.zeros((24, 3))),
                COLOR_ARC,
                thickness=0.02,
                visible=False,
            ),
        )
        self.h_leash = self._layer(
            "Leash",
            scene.add_line_segments(
                "/room/leash",
                np.zeros((1, 2, 3)),
                tension_color(0, 1, 2),
                thickness=0.02,
                visible=False,
            ),
        )

    def _zone(self, distance_m: float) -> np.ndarray:
        room = self.room
        rings = [offset_ring(room.boundary, distance_m)]
        rings += [offset_ring(o.polygon, -distance_m) for o in room.obstacles]
        return np.concatenate([ring_segments(r, 0.025) for r in rings])

    def _add_city(self) -> None:
        """The city's meshes under ``/room/city``, merged by layer and colour (a handful of
        nodes instead of one per object): floors opaque, buildings and props
        translucent so the room stays visible through them."""
        city = self.city
        if city is None:
            return
        goal_names = {g.name for g in city.goals}
        groups: dict[tuple[str, tuple[int, int, int]], list[trimesh.Trimesh]] = {}
        scene = city.scene
        for node in scene.graph.nodes_geometry:
            transform, geometry_name = scene.graph[node]
            mesh = scene.geometry[geometry_name]
            if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
                continue
            mesh = mesh.copy()
            mesh.apply_transform(transform)
            try:
                rgba = mesh.visual.main_color  # type: ignore[union-attr]
                color = (int(rgba[0]), int(rgba[1]), int(rgba[2]))
            except (AttributeError, IndexError):
                color = (150, 150, 150)
            if node in goal_names or geometry_name in goal_names:
                layer = "City goals"
            elif float(mesh.bounds[1, 2]) >= OBSTACLE_MIN_HEIGHT_M:
                layer = "City buildings"
            else:
                layer = "City floors"
            groups.setdefault((layer, color), []).append(mesh)
        for i, ((layer, color), meshes) in enumerate(sorted(groups.items())):
            merged: Any = trimesh.util.concatenate(meshes)
            opacity = {"City buildings": 0.45, "City goals": 0.9}.get(layer)
            self._layer(
                layer,
                self.server.scene.add_mesh_simple(
                    f"/room/city/{layer.split()[-1]}_{i}",
                    np.asarray(merged.vertices, np.float32),
                    np.asarray(merged.faces, np.uint32),
                    color=color,
                    opacity=opacity,
                    position=(0.0, 0.0, -CITY_SINK_M),
                    cast_shadow=False,
                    receive_shadow=False,
                    flat_shading=True,
                ),
            )

    def _perspective_eye(self) -> tuple[float, float, float]:
        mx, my = self._room_mid
        e = self._room_extent_m
        return (mx - 1.1 * e, my - 1.3 * e, 1.1 * e)

    def set_view(self, client: viser.ClientHandle | None, view: str) -> None:
        """Move one browser's camera to the ``"top"`` or ``"perspective"`` preset."""
        if client is None:
            return
        mx, my = self._room_mid
        e = self._room_extent_m
        with client.atomic():
            if view == "top":
                client.camera.look_at = (mx, my, 0.0)
                client.camera.position = (mx, my - 0.001 * e, 2.2 * e)
            else:
                client.camera.look_at = (mx, my, 0.0)
                client.camera.position = self._perspective_eye()

    def remove(self) -> None:
        """Remove an overlay's nodes (with their children): the browser sees the shared
        scene again."""
        handles = [
            self.h_city,
            self.h_trail_p,
            self.h_user,
            self.h_robot,
            self.h_r_star,
            self.h_robot_goal,
            self.h_arc,
            self.h_leash,
        ]
        handles += [nodes[key] for nodes in self._others.values() for key in OTHER_NODES]
        for handle in handles:
            handle.remove()
            self._set.forget(handle)
        self._others.clear()
        self._user_label = None

    # --- GUI parts both consoles share ---------------------------------------------------
    def add_plots_folder(self) -> None:
        """The "Plots" folder (call where it should appear in the panel)."""
        with self.server.gui.add_folder("Plots"):
            self.plots = {
                "boundary": self._add_plot("Distance to boundary (m)", (40, 190, 230)),
                "rc": self._add_plot("RC error (m)", (220, 60, 220)),
                "tension": self._add_plot("Leash tension (N)", (230, 90, 40)),
                "injected": self._add_plot("Injected rotation (deg/s)", (60, 160, 60)),
            }

    def _add_plot(self, title: str, color: tuple[int, int, int]) -> Any:
        # Two NaN points, not empty arrays: a viser 1.1 uPlot created with no points never
        # draws the data set later in a browser already showing it.
        return self.server.gui.add_uplot(
            (np.array([-30.0, 0.0]), np.full(2, np.nan)),
            (
                viser.uplot.Series(label="t (s)"),
                viser.uplot.Series(label=title, stroke=f"rgb{color}", width=2),
            ),
            title=title,
            height=120,
            scales={
                "x": viser.uplot.Scale(time=False, auto=True),
                "y": viser.uplot.Scale(auto=True),
            },
            legend=viser.uplot.Legend(show=False),
        )

    def set_plots(self, data: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """``data``: plot key -> (time relative to now (s), values); at least two points
        each, or that plot is left as it is."""
        for key, handle in self.plots.items():
            if key in data and len(data[key][0]) >= 2:
                handle.data = data[key]

    def add_view_folder(self) -> None:
        """The "View" folder: camera presets (per browser) and layer toggles (shared)."""
        gui = self.server.gui
        with gui.add_folder("View"):
            top = gui.add_button("Top-down view", icon=viser.Icon.ARROW_DOWN)
            persp = gui.add_button("Perspective view", icon=viser.Icon.CUBE)
            top.on_click(lambda e: self.set_view(e.client, "top"))
            persp.on_click(lambda e: self.set_view(e.client, "perspective"))
            self.layer_boxes = {}
            with gui.add_folder("Layers (all browsers)", expand_by_default=False):
                for name in LAYERS:
                    box = gui.add_checkbox(name, True)
                    box.on_update(self._layer_toggled(name, box))
                    self.layer_boxes[name] = box

    def _layer_toggled(self, name: str, box: Any) -> Callable[[Any], None]:
        def toggled(_: Any) -> None:
            self.layer_on[name] = bool(box.value)
            for handle in self._layer_nodes[name]:
                self._set.put(
                    handle, "visible", self.layer_on[name] and self._present.get(id(handle), True)
                )

        return toggled

    # --- drawing -----------------------------------------------------------------------
    @property
    def trail_p(self) -> Trail:
        """The physical trail drawn (frame P)."""
        return self.trails.p

    @property
    def trail_v(self) -> Trail:
        """The virtual trail drawn (frame V, under the city's frame)."""
        return self.trails.v

    def accumulate_trails(self, frame: SceneFrame) -> None:
        """Live: add the frame's user positions to the trails (cleared on a new
        ``trail_key``)."""
        self.trails.add(frame.trail_key, frame.user_P, frame.user_V)

    def use_trails(self, trails: UserTrails) -> None:
        """Draw ``trails`` (kept by someone else, e.g. the console's per-user trails)
        from now on; the next :meth:`send_trails` sends them whole."""
        if trails is not self.trails:
            self.trails = trails
            self._trail_sent = (-1, -1)

    def send_trails(self) -> None:
        """Send the trails that changed since the last call. Trails are long and change
        little per frame, and a browser rebuilds a line node's whole geometry on every
        update, so callers send them at a few Hz only."""
        if self.trail_p.version != self._trail_sent[0]:
            self.h_trail_p.points = self.trail_p.segments()
        if self.trail_v.version != self._trail_sent[1]:
            self.h_trail_v.points = self.trail_v.segments()
        self._trail_sent = (self.trail_p.version, self.trail_v.version)

    def _other_nodes(self, user_id: str, index: int) -> dict[str, Any]:
        """The nodes of another user (made on first sight: the users of a room are fixed)."""
        nodes = self._others.get(user_id)
        if nodes is not None:
            return nodes
        scene = self.server.scene
        color = USER_COLORS[index % len(USER_COLORS)]
        base = f"/room/others/{user_id}"
        layer = "Other users"
        user = self._layer(layer, scene.add_frame(f"{base}/user", show_axes=False))
        body = scene.add_cylinder(
            f"{base}/user/body",
            radius=0.2,
            height=1.6,
            color=color,
            opacity=0.6,
            position=(0.0, 0.0, 0.8),
        )
        scene.add_line_segments(
            f"{base}/user/heading",
            np.array([[[0, 0, 1.7], [0.7, 0, 1.7]]]),
            color,
            thickness=0.03,
        )
        scene.add_label(f"{base}/user/label", user_id, position=(0.0, 0.0, 1.95))
        robot = self._layer(layer, scene.add_frame(f"{base}/robot", show_axes=False))
        scene.add_box(
            f"{base}/robot/body", dimensions=(0.26, 0.2, 0.1), color=color, position=(0, 0, 0.07)
        )
        scene.add_label(f"{base}/robot/label", f"{user_id} robot", position=(0.0, 0.0, 0.3))
        dog = self._layer(layer, scene.add_frame(f"{base}/dog", show_axes=False))
        scene.add_box(
            f"{base}/dog/body", dimensions=(0.55, 0.22, 0.3), color=color, position=(0, 0, 0.2)
        )
        scene.add_label(f"{base}/dog/label", f"{user_id} dog", position=(0.0, 0.0, 0.5))
        leash = self._layer(
            layer,
            scene.add_line_segments(
                f"{base}/leash", np.zeros((1, 2, 3)), color, thickness=0.02, visible=False
            ),
        )
        nodes = {"user": user, "body": body, "robot": robot, "dog": dog, "leash": leash}
        self._others[user_id] = nodes
        return nodes

    def _draw_others(self, frame: SceneFrame) -> None:
        seen = set()
        for other in frame.others:
            seen.add(other.user_id)
            nodes = self._other_nodes(other.user_id, other.index)
            user, robot, dog = other.user_P, other.robot, other.dog_P
            self._show(nodes["user"], user is not None)
            if user is not None:
                self._set.put(nodes["user"], "position", xyz_mm(user.x_m, user.y_m, 0.0))
                self._set.put(nodes["user"], "wxyz", wxyz_mrad(user.yaw_rad))
                self._set.put(
                    nodes["body"],
                    "color",
                    COLOR_USER_RESET
                    if other.resetting
                    else USER_COLORS[other.index % len(USER_COLORS)],
                )
            self._show(nodes["robot"], robot is not None)
            if robot is not None:
                self._set.put(nodes["robot"], "position", xyz_mm(robot.x_m, robot.y_m, 0.0))
                self._set.put(nodes["robot"], "wxyz", wxyz_mrad(robot.yaw_rad))
            self._show(nodes["dog"], dog is not None)
            if dog is not None:
                self._set.put(nodes["dog"], "position", xyz_mm(dog.x_m, dog.y_m, 0.0))
                self._set.put(nodes["dog"], "wxyz", wxyz_mrad(dog.yaw_rad))
            hand = other.hand
            leash = other.leash_on and hand is not None and robot is not None
            self._show(nodes["leash"], leash)
            if leash and hand is not None and robot is not None:
                self._set.put(nodes["leash"], "points", _leash_points(hand, robot))
        for user_id, nodes in self._others.items():  # followed now, or gone
            if user_id not in seen:
                for key in OTHER_NODES:
                    self._show(nodes[key], False)
        # The followed user is labelled too once there are others.
        label = self._user_label
        wanted = frame.user_id if frame.others else None
        if label is not None and label[0] != wanted:
            label[1].remove()
            self._user_label = label = None
        if label is None and wanted is not None:
            self._user_label = (
                wanted,
                self.server.scene.add_label(
                    "/room/user/label", f"{wanted} (followed)", position=(0.0, 0.0, 1.95)
                ),
            )

    def draw(self, frame: SceneFrame) -> None:
        """Update every node from ``frame`` (trails excepted: see :meth:`send_trails`)."""
        self.frame = frame
        if self.overlay:
            # The shared scene draws this browser's user among the others: hide those
            # nodes here; without a user followed, the city has no frame to be drawn in.
            if frame.user_id:
                self._other_nodes(frame.user_id, frame.user_index)
            self._set.put(self.h_city, "visible", frame.T_VP is not None)
            # The layer switches are the shared renderer's (it applies them to its own
            # nodes): apply them here too (viser sends only what changed).
            for name, handles in self._layer_nodes.items():
                for handle in handles:
                    self._set.put(
                        handle,
                        "visible",
                        self.layer_on[name] and self._present.get(id(handle), True),
                    )
        if frame.others or self._others:
            self._draw_others(frame)
        zones = (frame.reset_buffer_m, frame.guidance_trigger_distance_m)
        if zones != self._zones_for and not self.overlay:
            self._zones_for = zones
            self.h_reset_zone.points = self._zone(frame.reset_buffer_m)
            self.h_guidance_zone.points = self._zone(frame.guidance_trigger_distance_m)
        if frame.T_VP is not None:
            wxyz, (x, y, _) = city_frame_pose(frame.T_VP)
            self._set.put(self.h_city, "wxyz", wxyz)
            self._set.put(self.h_city, "position", xyz_mm(x, y, 0.0))
        user = frame.user_P
        self._show(self.h_user, user is not None)
        if user is not None:
            self._set.put(self.h_user, "position", xyz_mm(user.x_m, user.y_m, 0.0))
            self._set.put(self.h_user, "wxyz", wxyz_mrad(user.yaw_rad))
            self._set.put(
                self.h_user_body,
                "color",
                COLOR_USER_RESET
                if frame.resetting
                else USER_COLORS[frame.user_index % len(USER_COLORS)],
            )

        robot = frame.robot
        self._show(self.h_robot, robot is not None)
        if robot is not None:
            self._set.put(self.h_robot, "position", xyz_mm(robot.x_m, robot.y_m, 0.0))
            self._set.put(self.h_robot, "wxyz", wxyz_mrad(robot.yaw_rad))
        r_star = frame.r_star_xy
        self._show(self.h_r_star, r_star is not None)
        if r_star is not None:
            self._set.put(self.h_r_star, "position", xyz_mm(r_star[0], r_star[1], 0.07))
        goal = frame.robot_goal_xy
        self._show(self.h_robot_goal, goal is not None)
        if goal is not None:
            self._set.put(self.h_robot_goal, "position", xyz_mm(goal[0], goal[1], 0.01))
        moving = frame.moving
        self._show(self.h_arc, moving)
        if moving and robot is not None and goal is not None:
            length = min(2.0, math.hypot(goal[0] - robot.x_m, goal[1] - robot.y_m))
            if frame.drive_left_mps + frame.drive_right_mps < 0.0:
                length = -length
            self._set.put(
                self.h_arc,
                "points",
                polyline_segments(arc_points(robot, frame.drive_curvature_per_m, length, z_m=0.03)),
            )

        hand = frame.hand
        leash_on = hand is not None and robot is not None and frame.leash_on
        self._show(self.h_leash, leash_on)
        if leash_on and hand is not None and robot is not None:
            self._set.put(self.h_leash, "points", _leash_points(hand, robot))
            color = tension_color(frame.tension_n, frame.tug_tension_n, frame.leash_max_tension_n)
            self._set.put(self.h_leash, "colors", np.array([[color, color]], np.uint8))

        dog = frame.dog
        target = dog.target_xy_V if dog is not None else None
        self._show(self.h_dog, dog is not None)
        self._show(self.h_dog_goal, target is not None)
        distracting = dog is not None and dog.mode != "follow"
        self._show(self.h_dog_line, distracting and target is not None)
        if dog is not None:
            self._set.put(self.h_dog, "position", xyz_mm(dog.x_m, dog.y_m, 0.0))
            self._set.put(self.h_dog, "wxyz", wxyz_mrad(dog.yaw_rad))
            if target is not None:
                self._set.put(
                    self.h_dog_goal, "position", xyz_mm(target[0], target[1], CITY_SINK_M + 0.12)
                )
                self._set.put(
                    self.h_dog_goal, "color", COLOR_DOG_GOAL if distracting else COLOR_DOG
                )
                if distracting:
                    z = CITY_SINK_M + 0.1
                    self._set.put(
                        self.h_dog_line,
                        "points",
                        _segment(xyz_mm(dog.x_m, dog.y_m, z), xyz_mm(target[0], target[1], z)),
                    )
