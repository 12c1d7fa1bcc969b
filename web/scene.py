"""The viser 3D scene: the orthosis, the reaching game the patient sees, the learned map.

``ArmScene`` runs a viser server and one reader thread. The thread takes the runtime's
newest immutable snapshot (``RuntimeFacade.snapshot()``, a copy: it never waits on the
control loop) 30-60 times a second and moves the scene nodes:

- the orthosis links and joints from ``control.laws.kinematics.scene_points`` of
  ``snapshot.q`` with the patient's geometry (``set_geometry``);
- each cylinder as a barrel fixed at its base point and a rod that slides out of it to
  the rod point, so extension and retraction show;
- the forearm cuff and the hand grip;
- the reaching game (``snapshot.game``): the target, the hand's cursor, the score, the
  time left, and when a target is reached a green sphere on it, a message and the count;
- the impairment map as arrows at the RBF centres, the learned force ``Y(mu_n) a_hat``
  (eqs. 27-29) at each centre, refreshed when a new map arrives.

All coordinates are the shoulder frame of ``docs/architecture.md`` (x right, y forward,
z up), in metres; viser's scene is set to z up so the two agree.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import viser

from control.laws import kinematics
from control.laws.position import RBF_CENTRES_M
from control.params import geometry as geo
from control.runtime.api import RuntimeFacade, Snapshot

__all__ = [
    "CYLINDER_KEYS",
    "LINK_CHAIN",
    "ArmScene",
    "cylinder_pose",
    "diverging_rgb",
    "learned_force_field",
    "quat_z_to",
]

_log = logging.getLogger(__name__)

#: Points of ``scene_points`` joined by the drawn links, in order along the chain.
LINK_CHAIN: tuple[str, ...] = ("q1", "q2", "q3", "q4", "q5b", "q5", "hand")
#: (base, rod) point names of the four cylinders.
CYLINDER_KEYS: tuple[tuple[str, str], ...] = tuple(
    (f"cyl{k}_base", f"cyl{k}_rod") for k in range(1, 5)
)
#: Joint spheres drawn on the axes.
_JOINT_KEYS: tuple[str, ...] = ("q1", "q2", "q3", "q4", "q5", "q5b")

# Looks, in metres and RGB.
_LINK_RGB = (90, 100, 115)
_JOINT_RGB = (40, 45, 55)
_BARREL_RGB = (150, 160, 175)
_ROD_RGB = (215, 220, 228)
_CUFF_RGB = (60, 120, 200)
_HAND_RGB = (230, 160, 40)
_TARGET_RGB = (245, 130, 30)
_REACHED_RGB = (30, 170, 80)
_CURSOR_RGB = (20, 160, 210)
_BARREL_RADIUS_M = 0.016
_ROD_RADIUS_M = 0.006
#: Fraction of a cylinder's length at q = 0 taken by its barrel (drawing only).
_BARREL_FRACTION = 0.6
_TARGET_RADIUS_M = 0.03
_CURSOR_RADIUS_M = 0.015
#: How long a reached target stays green, s.
_REACHED_FLASH_S = 0.8
#: Longest arrow of the impairment map, m.
_MAP_ARROW_MAX_M = 0.08


def quat_z_to(direction: np.ndarray) -> np.ndarray:
    """Unit quaternion ``wxyz`` that turns the local +z axis onto ``direction``.

    Parameters
    ----------
    direction : numpy.ndarray
        Target direction, (3,), any length > 0.

    Returns
    -------
    numpy.ndarray
        ``[w, x, y, z]``; the identity when ``|direction| < 1e-12``.
    """
    d = np.asarray(direction, dtype=np.float64)
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    d = d / n
    # Half-way quaternion: q = [1 + z . d, z x d] normalised, z = (0, 0, 1).
    q = np.array([1.0 + d[2], -d[1], d[0], 0.0])
    m = float(np.linalg.norm(q))
    if m < 1e-15:  # d = -z exactly: any half turn about a horizontal axis will do
        return np.array([0.0, 1.0, 0.0, 0.0])
    return q / m


def cylinder_pose(p_from: np.ndarray, p_to: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre, orientation and length of a cylinder spanning two points.

    viser's cylinders are centred on their origin with their axis along local z.

    Returns
    -------
    centre_m : numpy.ndarray
        Midpoint, (3,), m.
    wxyz : numpy.ndarray
        Orientation, (4,).
    length_m : float
        Distance between the points, m.
    """
    a = np.asarray(p_from, dtype=np.float64)
    b = np.asarray(p_to, dtype=np.float64)
    return 0.5 * (a + b), quat_z_to(b - a), float(np.linalg.norm(b - a))


def diverging_rgb(v: np.ndarray) -> np.ndarray:
    """Blue-white-red colours for values in [-1, 1] (clipped), (n, 3) uint8.

    The same scale as the console's heat maps: negative (down) blue, positive red.
    """
    t = np.clip(np.asarray(v, dtype=np.float64), -1.0, 1.0)[:, None]
    mid = np.array([247.0, 247.0, 247.0])
    lo = np.array([33.0, 102.0, 172.0])
    hi = np.array([178.0, 24.0, 43.0])
    rgb = np.where(t < 0, mid + (lo - mid) * (-t), mid + (hi - mid) * t)
    return np.round(rgb).astype(np.uint8)


def learned_force_field(
    a_hat: np.ndarray,
    centres_m: np.ndarray = RBF_CENTRES_M,
    sigma_m: float = geo.RBF_SIGMA_M,
) -> np.ndarray:
    """Eqs. (27)-(29): the learned force ``Y(mu_n) a_hat`` at every RBF centre, (N, 3), N.

    ``a_hat`` has the layout of ``control.laws.position``: ``a_hat[k * N + n]`` is the
    weight of basis ``n`` for axis ``k``. Offline NumPy (a 120 x 120 Gaussian matrix),
    run only when a new map arrives.
    """
    mu = np.asarray(centres_m, dtype=np.float64)
    n = mu.shape[0]
    a = np.asarray(a_hat, dtype=np.float64).reshape(3, n)
    d2 = np.sum((mu[:, None, :] - mu[None, :, :]) ** 2, axis=-1)
    G = np.exp(-d2 / (2.0 * sigma_m * sigma_m))  # G[m, n] = g_n(mu_m), eq. (28)
    return G @ a.T


class ArmScene:
    """The 3D scene of the arm and the reaching game, fed from runtime snapshots.

    Parameters
    ----------
    runtime : RuntimeFacade
        Source of snapshots (``snapshot()``) and of the learned state
        (``export_learned()``, polled every ``map_poll_s`` for a new ``a_hat``).
    host : str
        Address the viser server binds (loopback unless configured otherwise).
    port : int
        Port of the viser server; viser takes the next free one if it is busy, see
        :attr:`port`.
    rate_hz : float
        Scene updates per second, clamped to 30-60.
    geometry : control.params.geometry.ArmGeometry, optional
        The patient's arm (default: ``geo.DEFAULT_ARM``); see :meth:`set_geometry`.
    map_poll_s : float
        Period of the ``export_learned`` poll, s; 0 turns it off.
    points_fn : callable, optional
        ``(q, g) -> dict[str, ndarray]``; default ``kinematics.scene_points``.
    """

    def __init__(
        self,
        runtime: RuntimeFacade,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        rate_hz: float = 30,
        geometry: geo.ArmGeometry | None = None,
        map_poll_s: float = 2.0,
        points_fn: Callable[[np.ndarray, np.ndarray], Mapping[str, np.ndarray]] | None = None,
    ) -> None:
        self._runtime = runtime
        self._host = host
        self._port = int(port)
        self.rate_hz = float(min(max(rate_hz, 30.0), 60.0))
        self._map_poll_s = float(map_poll_s)
        self._points_fn = points_fn or kinematics.scene_points
        self._lock = threading.Lock()
        self._g = (geometry or geo.DEFAULT_ARM).packed().copy()
        self._g_changed = True
        self._pending_map: tuple[np.ndarray, np.ndarray] | None = None
        self._last_a_hat: np.ndarray | None = None
        self._next_map_poll = 0.0
        self._barrel_len_m = np.zeros(4)
        self._last_tick: int | None = None
        self._reached_seen = 0
        self._reached_until = -1.0
        self._reached_at: np.ndarray | None = None
        self._shown_target: np.ndarray | None = None
        self._server: viser.ViserServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        #: Scene node handles by name (for tests and for the composition root).
        self.handles: dict[str, Any] = {}
        #: Frames drawn and the time of the last one (perf_counter), for monitoring.
        self.frames = 0
        self.map_version = 0

    # ------------------------------------------------------------------ lifecycle

    @property
    def server(self) -> viser.ViserServer:
        """The running viser server (after :meth:`start`)."""
        if self._server is None:
            raise RuntimeError("ArmScene.start() has not been called")
        return self._server

    @property
    def port(self) -> int:
        """The port viser actually listens on (after :meth:`start`)."""
        return self._server.get_port() if self._server is not None else self._port

    def start(self, *, thread: bool = True) -> None:
        """Start the viser server, build the scene and (by default) the update thread.

        ``thread=False`` builds everything but leaves updates to :meth:`update_once`,
        which is how the tests drive the scene frame by frame.
        """
        if self._server is not None:
            return
        self._server = viser.ViserServer(host=self._host, port=self._port, verbose=False)
        self._build()
        self.update_once()
        if thread:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="arm-scene", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the update thread and the viser server."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    # ------------------------------------------------------------------ inputs

    def set_geometry(
        self,
        ua_m: float,
        v_m: float,
        hand_m: np.ndarray | tuple[float, float, float] | None = None,
    ) -> None:
        """Draw the arm for this patient (upper-arm length ua, shoulder offset v, m)."""
        g = geo.arm_geometry(ua_m, v_m, hand_m).packed().copy()
        with self._lock:
            self._g = g
            self._g_changed = True

    def set_impairment_map(self, centres_m: np.ndarray, force_n: np.ndarray) -> None:
        """Show a map: the force ``force_n`` (N, 3), N, at the centres ``centres_m`` (N, 3), m.

        The API's impairment-map record carries both; the scene also finds new maps
        itself through ``export_learned``.
        """
        c = np.asarray(centres_m, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(force_n, dtype=np.float64).reshape(-1, 3)
        if c.shape != f.shape:
            raise ValueError(f"centres {c.shape} and forces {f.shape} differ in shape")
        with self._lock:
            self._pending_map = (c, f)

    # ------------------------------------------------------------------ scene

    def _build(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        # The patient's view: from behind and above the shoulder, looking forward into
        # the workspace (the centre of the RBF grid), z up.
        centre = np.asarray(geo.RBF_GRID_CENTRE_M, dtype=np.float64)
        self.server.initial_camera.position = (0.15, -0.75, 0.55)
        self.server.initial_camera.look_at = tuple(centre)
        # The patient looks at the scene, not at viser's controls: keep them folded away.
        self.server.gui.configure_theme(show_share_button=False, show_logo=False)
        self.server.gui.main_panel.minimize()
        h = self.handles
        h["grid_floor"] = scene.add_grid(
            "/floor", width=1.5, height=1.5, cell_size=0.1, position=(0.0, 0.3, -0.6)
        )
        h["shoulder"] = scene.add_icosphere(
            "/patient/shoulder", radius=0.04, color=(200, 170, 150), opacity=0.7
        )
        h["links"] = scene.add_line_segments(
            "/arm/links",
            points=np.zeros((len(LINK_CHAIN) - 1, 2, 3), dtype=np.float32),
            colors=_LINK_RGB,
            thickness=0.018,
        )
        for key in _JOINT_KEYS:
            h[f"joint_{key}"] = scene.add_icosphere(
                f"/arm/joints/{key}", radius=0.014, color=_JOINT_RGB
            )
        for k in range(4):
            h[f"barrel_{k}"] = scene.add_cylinder(
                f"/arm/cylinders/{k}/barrel",
                radius=_BARREL_RADIUS_M,
                height=0.1,
                color=_BARREL_RGB,
            )
            h[f"rod_{k}"] = scene.add_cylinder(
                f"/arm/cylinders/{k}/rod", radius=_ROD_RADIUS_M, height=0.1, color=_ROD_RGB
            )
        h["cuff"] = scene.add_cylinder(
            "/arm/cuff", radius=0.045, height=0.09, color=_CUFF_RGB, opacity=0.55
        )
        h["hand"] = scene.add_icosphere("/arm/hand", radius=0.025, color=_HAND_RGB)
        h["target"] = scene.add_icosphere(
            "/game/target", radius=_TARGET_RADIUS_M, color=_TARGET_RGB, visible=False
        )
        h["reached"] = scene.add_icosphere(
            "/game/reached", radius=_TARGET_RADIUS_M * 1.15, color=_REACHED_RGB, visible=False
        )
        h["cursor"] = scene.add_icosphere(
            "/game/cursor", radius=_CURSOR_RADIUS_M, color=_CURSOR_RGB, visible=False
        )
        h["score"] = scene.add_label(
            "/game/score",
            "",
            position=geo.RBF_GRID_CENTRE_M + np.array([0.0, 0.0, 0.4]),
            font_screen_scale=1.6,
            visible=False,
        )
        h["feedback"] = scene.add_label(
            "/game/feedback",
            "Target reached!",
            position=geo.RBF_GRID_CENTRE_M + np.array([0.0, 0.0, 0.2]),
            font_screen_scale=2.0,
            visible=False,
        )
        h["map"] = scene.add_arrows(
            "/map/arrows",
            points=np.zeros((1, 2, 3), dtype=np.float32),
            colors=(200, 200, 200),
            shaft_radius=0.004,
            head_radius=0.01,
            head_length=0.015,
            visible=False,
        )

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            try:
                self.update_once()
            except Exception:  # a bad frame must not end the viewer; log it and go on
                _log.exception("scene update failed")
            next_t += period
            delay = next_t - time.perf_counter()
            if delay < 0:  # fell behind (e.g. GIL busy): skip, do not catch up in a burst
                next_t = time.perf_counter()
                delay = 0.0
            self._stop.wait(delay)

    def update_once(self, now_s: float | None = None) -> None:
        """Draw one frame from the newest snapshot (what the thread does each period).

        Parameters
        ----------
        now_s : float, optional
            Clock for the reached-target flash; default the snapshot's ``t_s``.
        """
        snap = self._runtime.snapshot()
        with self._lock:
            g = self._g
            g_changed = self._g_changed
            self._g_changed = False
            pending = self._pending_map
            self._pending_map = None
        if pending is None:
            pending = self._poll_learned_map(snap.t_s)
        t = snap.t_s if now_s is None else now_s
        with self.server.atomic():
            if g_changed or snap.tick != self._last_tick:
                self._draw_arm(snap, g, g_changed)
            self._draw_game(snap, t)
            if pending is not None:
                self._draw_map(*pending)
        self._last_tick = snap.tick
        self.frames += 1

    def _draw_arm(self, snap: Snapshot, g: np.ndarray, g_changed: bool) -> None:
        h = self.handles
        pts = self._points_fn(np.asarray(snap.q, dtype=np.float64), g)
        if g_changed:
            # Barrel lengths from the mechanism at q = 0 so that each rod visibly
            # slides in and out of a barrel of fixed length.
            home = self._points_fn(np.zeros(4), g)
            for k, (b, r) in enumerate(CYLINDER_KEYS):
                self._barrel_len_m[k] = _BARREL_FRACTION * float(np.linalg.norm(home[r] - home[b]))
        segs = np.array(
            [[pts[a], pts[b]] for a, b in itertools.pairwise(LINK_CHAIN)],
            dtype=np.float32,
        )
        h["links"].points = segs
        for key in _JOINT_KEYS:
            h[f"joint_{key}"].position = pts[key]
        for k, (b, r) in enumerate(CYLINDER_KEYS):
            base, rod_end = pts[b], pts[r]
            _, wxyz, length = cylinder_pose(base, rod_end)
            axis = (rod_end - base) / max(length, 1e-9)
            barrel = min(self._barrel_len_m[k], length)
            hb, hr = h[f"barrel_{k}"], h[f"rod_{k}"]
            hb.wxyz = wxyz
            hb.height = max(barrel, 1e-4)
            hb.position = base + 0.5 * barrel * axis
            # The rod runs from inside the barrel's mouth to the rod point.
            rod_start = base + 0.5 * barrel * axis
            hr.wxyz = wxyz
            hr.height = max(length - 0.5 * barrel, 1e-4)
            hr.position = 0.5 * (rod_start + rod_end)
        # The cuff wraps the forearm: centred on its swivel, axis along the forearm.
        _, wxyz, _ = cylinder_pose(pts["q4"], pts["cuff"])
        h["cuff"].wxyz = wxyz
        h["cuff"].position = pts["cuff"]
        h["hand"].position = pts["hand"]

    def _draw_game(self, snap: Snapshot, t_s: float) -> None:
        h = self.handles
        game = snap.game
        showing = bool(game)
        h["cursor"].visible = showing
        h["score"].visible = showing
        if not game:
            h["target"].visible = False
            h["reached"].visible = False
            h["feedback"].visible = False
            self._shown_target = None
            return
        h["cursor"].position = np.asarray(snap.x_hat, dtype=np.float64)[:3]
        raw = game.get("reached")
        reached = int(raw or 0)
        target = game.get("target_m")
        target = None if target is None else np.asarray(target, dtype=np.float64).reshape(3)
        if reached > self._reached_seen:
            # The runtime may already show the next target in the same snapshot: mark
            # the one just reached (the target drawn last frame) with a green sphere.
            where = self._shown_target if self._shown_target is not None else target
            if where is not None:
                h["reached"].position = where
                self._reached_at = where
            self._reached_until = t_s + _REACHED_FLASH_S
        self._reached_seen = reached
        # A count of reached targets flashes on each increase; a plain flag (if a task
        # reports one) flashes while it is set.
        flashing = t_s < self._reached_until or raw is True
        h["reached"].visible = flashing and self._reached_at is not None
        h["feedback"].visible = flashing
        if target is not None:
            h["target"].position = target
            h["target"].visible = True
            same = self._reached_at is not None and np.allclose(target, self._reached_at)
            h["target"].color = _REACHED_RGB if flashing and same else _TARGET_RGB
        else:
            h["target"].visible = False
        self._shown_target = target
        shown = int(game.get("shown") or 0)
        left = game.get("time_left_s")
        left_txt = f" · {float(left):.0f} s left" if left is not None else ""
        h["score"].text = f"Score {game.get('score', 0)} · reached {reached} of {shown}{left_txt}"

    def _poll_learned_map(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        if self._map_poll_s <= 0 or t_s < self._next_map_poll:
            return None
        self._next_map_poll = t_s + self._map_poll_s
        try:
            learned = self._runtime.export_learned()
        except Exception:  # the facade may refuse while it starts; try at the next poll
            return None
        a_hat = learned.get("a_hat") if isinstance(learned, Mapping) else None
        if a_hat is None:
            return None
        a_hat = np.asarray(a_hat, dtype=np.float64).ravel()
        if a_hat.size != 3 * RBF_CENTRES_M.shape[0]:
            return None
        if self._last_a_hat is not None and np.array_equal(a_hat, self._last_a_hat):
            return None
        self._last_a_hat = a_hat
        return RBF_CENTRES_M, learned_force_field(a_hat)

    def _draw_map(self, centres_m: np.ndarray, force_n: np.ndarray) -> None:
        h = self.handles["map"]
        peak = float(np.max(np.linalg.norm(force_n, axis=1))) if len(force_n) else 0.0
        scale = _MAP_ARROW_MAX_M / peak if peak > 0 else 0.0
        pts = np.stack([centres_m, centres_m + scale * force_n], axis=1).astype(np.float32)
        fz_max = float(np.max(np.abs(force_n[:, 2]))) if len(force_n) else 0.0
        colours = diverging_rgb(force_n[:, 2] / fz_max if fz_max > 0 else np.zeros(len(force_n)))
        h.points = pts
        h.colors = colours
        h.visible = True
        self.map_version += 1
